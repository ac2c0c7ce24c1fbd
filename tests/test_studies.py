"""The studies: configs/studies/STUDY/ (rows extending the study's base, a plan) and scripts/study.py, the one
runner of them; the flat experiment names as aliases; the recipes an installation ships."""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from typer.testing import CliRunner

import egoflow.base.presets as presets
from egoflow.base.errors import ConfigError
from egoflow.training.config import load_experiment, resolve_run_config
from egoflow.training.learning_check import check_run_config

REPO = Path(__file__).resolve().parents[1]
STUDIES = REPO / "configs" / "studies"
RUNNER = REPO / "scripts" / "study.py"


def _runner_module():
    spec = importlib.util.spec_from_file_location("study_runner", RUNNER)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _rows(study: Path) -> list[str]:
    return sorted(p.stem for p in study.glob("*.yaml") if p.name != "study.yaml")


def test_every_study_row_extends_its_study_base():
    # (every row's resolution: tests/test_config.py, test_every_shipped_experiment_and_model_preset_validates)
    studies = sorted(p for p in STUDIES.iterdir() if p.is_dir())
    assert [p.name for p in studies] == ["cpu_recipe", "flyingthings_table4", "gradient_path", "street_ablation"]
    for study in studies:
        assert (study / "study.yaml").is_file() and "base" in _rows(study), study
        for row in _rows(study):
            name = f"studies/{study.name}/{row}"
            assert name in presets.preset_names("experiments")
            sources = load_experiment(name)[1]
            assert sources[0] == f"configs/studies/{study.name}/base.yaml", (name, sources)
            assert all(s.startswith(f"configs/studies/{study.name}/") for s in sources), (name, sources)
    assert "studies/cpu_recipe/study" not in presets.preset_names("experiments")  # a plan is not a run config


def test_every_plan_names_rows_of_its_study_and_dry_runs():
    runner = _runner_module()
    for study in sorted(p for p in STUDIES.iterdir() if p.is_dir()):
        plan = runner.load_plan(study.name)
        runs = plan.get("default") or runner.check_runs(plan)
        assert runs, study
        for run in runs:
            row = runner.check_of(plan, run)[3] if plan.get("checks") else runner.row_of(plan, run)[0]
            assert row in _rows(study), (study, run)
        for name, extra in (plan.get("rows") or {}).items():
            for other in (extra.get(k) for k in ("row", "init", "continue")):
                assert other is None or other in _rows(study), (study, name, other)
        for spec in (plan.get("evaluations") or {}).values():
            assert set(spec.get("runs", [])) <= set(runs), study


def test_every_old_experiment_name_resolves_through_its_alias_to_the_same_config():
    aliases = presets.experiment_aliases()
    assert aliases["cpu-hybrid-k5"] == "studies/cpu_recipe/hybrid-k5"
    assert aliases["ablation-hybrid-decomposed-k5"] == "studies/street_ablation/hybrid-k5"
    assert aliases["ft-self-k5-lr1e-4"] == "studies/flyingthings_table4/self-k5-lr1e-4"
    # the 49 old flat experiment names: 46 aliases and 3 of the recipes, whose names are flat
    recipes = sorted(p.stem for p in (REPO / "configs" / "recipes").glob("*.yaml"))
    assert presets.preset_names("experiments")[:len(recipes)] == recipes
    assert {"cpu-hybrid-k5-moments-pose16", "cpu-hybrid-k5-moments-pose16-ft8192", "ft-hybrid-k5-conv"} <= set(recipes)
    assert len(aliases) == 46 and not set(aliases) & set(recipes)
    for old, new in aliases.items():
        assert new in presets.preset_names("experiments"), old
        assert presets.preset_source("experiments", old) == f"configs/{new}.yaml"
        assert load_experiment(old) == load_experiment(new)  # the same files merged: the same config
    for old in ("cpu-hybrid-k5", "ablation-self-total", "ft-full-k5-conv"):
        assert resolve_run_config(old) == resolve_run_config(aliases[old])
    assert check_run_config("cpu-hybrid-k5-moments") == check_run_config("studies/cpu_recipe/hybrid-k5-moments")


def test_the_recipes_equal_their_study_rows_and_the_shipped_card_names_them():
    pairs = {"ft-hybrid-k5-conv": "studies/flyingthings_table4/hybrid-k5-conv",
             "cpu-hybrid-k5-moments-pose16": "studies/cpu_recipe/hybrid-k5-moments-pose16",
             "cpu-hybrid-k5-moments-pose16-ft8192": "studies/cpu_recipe/hybrid-k5-moments-pose16-ft8192",
             "cpu-small-k5-moments-pose16-2048": "studies/cpu_recipe/small-k5-moments-pose16-2048",
             "cpu-small-k5-moments-pose16-2048-ft8192": "studies/cpu_recipe/small-k5-moments-pose16-2048-ft8192"}
    for recipe, row in pairs.items():
        assert load_experiment(recipe)[1] == [f"configs/recipes/{recipe}.yaml"]  # whole: no study file needed
        assert load_experiment(recipe)[0] == load_experiment(row)[0]
        assert resolve_run_config(recipe) == resolve_run_config(row)
    for card_file in sorted((REPO / "egoflow" / "pretrained").glob("*.json")):
        card = json.loads(card_file.read_text())
        names = [card["config_name"]] + [s["config_name"] for s in card["training"].get("earlier_stages", [])]
        assert names and all(presets.preset_source("experiments", n).startswith("configs/recipes/") for n in names)


def test_without_the_studies_folder_recipes_resolve_and_a_study_name_says_where_it_lives(tmp_path, monkeypatch):
    installed = tmp_path / "configs"
    shutil.copytree(REPO / "configs", installed, ignore=shutil.ignore_patterns("studies"))
    monkeypatch.setattr(presets, "configs_root", lambda: installed)
    assert resolve_run_config("cpu-hybrid-k5-moments-pose16-ft8192")["data"]["num_points"] == 8192
    assert presets.preset_names("experiments") == sorted(p.stem for p in (installed / "recipes").glob("*.yaml"))
    for name in ("ft-hybrid-k5", "studies/flyingthings_table4/hybrid-k5"):
        with pytest.raises(ConfigError, match=r"is the study config studies/flyingthings_table4/hybrid-k5, "
                                              r"which is read from a source checkout's configs/studies/"):
            resolve_run_config(name)


def test_the_command_line_takes_an_old_name_with_a_note_and_refuses_an_unknown_one(tmp_path):
    from egoflow.cli.app import app

    missing = str(tmp_path / "missing.h5")
    result = CliRunner().invoke(app, ["check-learning", "--config", "cpu-hybrid-k5", "--data", missing,
                                      "--out", str(tmp_path / "check")])
    assert "note: experiment 'cpu-hybrid-k5' is 'studies/cpu_recipe/hybrid-k5'" in result.output
    quiet = CliRunner().invoke(app, ["check-learning", "--config", "studies/cpu_recipe/hybrid-k5", "--data", missing,
                                     "--out", str(tmp_path / "check")])
    assert "note:" not in quiet.output and quiet.exit_code == result.exit_code != 0
    unknown = CliRunner().invoke(app, ["fit", "--config", "studies/cpu_recipe/nope", "--data", missing])
    assert unknown.exit_code == 2 and "unknown experiments preset 'studies/cpu_recipe/nope'" in unknown.output
    # a name never leaves its folder: with a ".." it is a path
    outside = CliRunner().invoke(app, ["fit", "--config", "studies/../model/tiny", "--data", missing])
    assert outside.exit_code == 2 and "studies/../model/tiny: no such file" in outside.output


# --- the runner, with a stand-in for egoflow that writes what each command would --------------------------------

STUB = textwrap.dedent('''
    import json, os, sys
    from pathlib import Path
    args = sys.argv[1:]
    with open(os.environ["STUB_CALLS"], "a") as calls:
        calls.write(" ".join(args) + "\\n")
    assert os.environ["OMP_NUM_THREADS"] == "1"
    def value(flag):
        return Path(args[args.index(flag) + 1])
    if args[:2] == ["prep", "synthetic"]:
        Path(args[2]).mkdir(parents=True, exist_ok=True)
        for split in ("train.h5", "val.h5"):
            (Path(args[2]) / split).write_text("")
    elif args[0] == "fit":
        out = value("--out")
        (out / "checkpoints").mkdir(parents=True, exist_ok=True)
        (out / "checkpoints" / "last.ckpt").write_text("")
        if out.name == os.environ.get("STUB_INTERRUPT"):
            sys.exit(1)
    elif args[0] == "test":
        out = value("--out")
        out.mkdir(parents=True, exist_ok=True)
        (out / "metrics.json").write_text("{}")
        if "--iters" in args:
            (out / "residual_vs_step.png").write_text("")
    elif args[0] == "check-learning":
        out = value("--out")
        out.mkdir(parents=True)
        summary = {"trained": {"EPE3D": 0.3, "ROE": 0.5, "RLE": 0.2}, "ratio": {"EPE3D": 0.4, "ROE": 0.3, "RLE": 0.6},
                   "passed": args[args.index("--mode") + 1] == "full"}
        (out / "learning_check.json").write_text(json.dumps(summary))
        sys.exit(0 if summary["passed"] else 1)  # a failed check is a result
''')


@pytest.fixture
def study(tmp_path):
    stub = tmp_path / "stub.py"
    stub.write_text(STUB)
    calls = tmp_path / "calls.txt"

    def run(*args, interrupt=""):
        calls.write_text("")
        env = {**os.environ, "EGOFLOW": f"{sys.executable} {stub}", "STUB_CALLS": str(calls),
               "STUB_INTERRUPT": interrupt}
        done = subprocess.run([sys.executable, str(RUNNER), *args, "--out", str(tmp_path / "out"), "--jobs", "1"],
                              capture_output=True, text=True, env=env)
        return done, calls.read_text().splitlines()
    run.out = tmp_path / "out"
    return run


def test_the_runner_trains_a_second_stage_after_its_first_scores_both_and_skips_what_is_done(study):
    out = study.out
    done, calls = study("cpu_recipe", "hybrid-k5-moments-ft8192-seed1", "self-total")
    assert done.returncode == 0, done.stderr
    fits = [c for c in calls if c.startswith("fit")]
    assert fits[0].startswith("fit --config studies/cpu_recipe/hybrid-k5-moments --seed 1 ")
    assert f"--max-minutes 120 --out {out}/hybrid-k5-moments-seed1" in fits[0] and "--init" not in fits[0]
    assert fits[1].startswith("fit --config studies/cpu_recipe/hybrid-k5-moments-ft8192 --seed 1 ")
    assert fits[1].endswith(f"--max-minutes 60 --out {out}/hybrid-k5-moments-ft8192-seed1 "
                            f"--init {out}/hybrid-k5-moments-seed1/checkpoints/last.ckpt")
    assert fits[2].startswith("fit --config studies/cpu_recipe/self-total --seed 0 ")
    tests = [c.split("--out ")[1] for c in calls if c.startswith("test ") and "--baseline" not in c]
    assert tests == [f"{out}/hybrid-k5-moments-ft8192-seed1/{e}" for e in ("test-8192", "test", "iters")] + \
        [f"{out}/self-total/{e}" for e in ("test-8192", "test")]  # total flow: no K_i sweep
    assert sorted(c.split("--out ")[1] for c in calls if "--baseline" in c) == \
        [f"{out}/{b}" for b in ("icp", "icp-8192", "zero", "zero-8192")]
    assert calls[0].startswith(f"prep synthetic {out}/data ")
    again, calls = study("cpu_recipe", "hybrid-k5-moments-ft8192-seed1", "self-total")
    assert again.returncode == 0 and calls == []  # everything was done


def test_the_runner_resumes_an_interrupted_fit_from_its_own_checkpoint(study):
    out = study.out
    done, calls = study("cpu_recipe", "hybrid-k5-moments-ft512", interrupt="hybrid-k5-moments-ft512")
    assert done.returncode == 1 and "hybrid-k5-moments-ft512" in done.stderr
    assert not (out / "hybrid-k5-moments-ft512" / "trained").exists()
    assert not (out / "hybrid-k5-moments-ft512" / "test").exists()  # nothing scored from an unfinished fit
    done, calls = study("cpu_recipe", "hybrid-k5-moments-ft512")
    assert done.returncode == 0, done.stderr
    fits = [c for c in calls if c.startswith("fit")]
    assert len(fits) == 1 and fits[0].endswith(f"--resume {out}/hybrid-k5-moments-ft512/checkpoints/last.ckpt")
    assert "--init" not in fits[0]


def test_the_runner_refuses_an_unknown_study_or_run_before_any_work(study):
    done, calls = study("cpu_recipe", "hybrid-k5", "hybrid-k9")
    assert done.returncode == 1 and calls == [] and not study.out.exists()
    assert done.stderr.startswith("error: configs/studies/cpu_recipe/study.yaml: hybrid-k9: no row 'hybrid-k9'")
    done, calls = study("no_such_study")
    assert done.returncode == 1 and calls == []
    assert "error: configs/studies/no_such_study: no such study (known: cpu_recipe, " in done.stderr


def test_the_runner_continues_a_run_past_its_budget_only_once_that_run_has_a_checkpoint(study):
    out = study.out
    done, _ = study("flyingthings_table4", "hybrid-k5-600steps", "--dry-run")
    assert done.returncode == 0 and "hybrid-k5-600steps: skipped" in done.stdout
    (out / "hybrid-k5" / "checkpoints").mkdir(parents=True)
    (out / "hybrid-k5" / "checkpoints" / "last.ckpt").write_text("")
    done, _ = study("flyingthings_table4", "hybrid-k5-600steps", "--dry-run")
    fit = next(line for line in done.stdout.splitlines() if line.startswith("egoflow fit"))
    assert fit.startswith("egoflow fit --config studies/flyingthings_table4/hybrid-k5 --seed 0 ")
    assert f"--max-steps 600 --out {out}/hybrid-k5-600steps --resume {out}/hybrid-k5/checkpoints/last.ckpt" in fit


def test_the_runner_keeps_failed_learning_checks_as_results_and_tables_them(study):
    done, calls = study("gradient_path", "full-k2-s0-constant", "self-k1-s0-lattice_gradient", "--steps", "7")
    assert done.returncode == 0, done.stderr
    checks = [c for c in calls if c.startswith("check-learning")]
    assert checks[0] == (f"check-learning --data {study.out}/data/train.h5 --steps 7 --config "
                         f"studies/gradient_path/constant --mode full --iters 2 --seed 0 --out {study.out}/full-k2-s0-constant")
    table = done.stdout.splitlines()
    assert "| full-k2-s0 | constant | 0.300 | 0.500 | 0.200 | 0.40 | 0.30 | 0.60 | True |" in table
    assert "| self-k1-s0 | lattice_gradient | 0.300 | 0.500 | 0.200 | 0.40 | 0.30 | 0.60 | False |" in table


def test_every_config_and_study_run_the_docs_name_resolves_and_every_study_config_is_run():
    import re

    runner = _runner_module()
    pages = [REPO / "README.md", *sorted((REPO / "docs").rglob("*.md"))]
    text = {p: re.sub(r"\\\n\s*", " ", p.read_text()) for p in pages}  # continued shell lines joined
    configs = [(p, m) for p, t in text.items() for m in re.findall(r"--config\s+([\w./-]+)", t)]
    names = [(p, m) for p, m in configs  # not a path, nor a placeholder (NAME, studies/STUDY/<mode>-<variant>)
             if m != "NAME" and not m.endswith((".yaml", ".yml", "/"))]
    assert len(names) >= 8
    unknown = [f"{p.relative_to(REPO)}: {m}" for p, m in names if not presets.has_preset("experiments", m)]
    assert not unknown, "configs named in the docs that do not resolve:\n" + "\n".join(unknown)
    commands = [(p, m) for p, t in text.items() for m in re.findall(r"scripts/study\.py ([^`#\n]*)", t)]
    assert len(commands) >= 20
    plans, ran = {}, set()
    for page, command in commands:
        words = [w for w in command.replace(",", " ").split() if w not in ("...", "[--out", "OUT]", "[--jobs", "JOBS]")]
        study, *rest = words
        if study not in plans:
            plans[study] = runner.load_plan(study)
        plan = plans[study]
        rest = [w for i, w in enumerate(rest) if not w.startswith("--") and not (i and rest[i - 1].startswith("--"))]
        for run in rest:
            row = runner.check_of(plan, run)[3] if plan.get("checks") else runner.row_of(plan, run)[0]
            ran.add(f"{study}/{row}")
    # no study config is run by nothing: each is a run a page names, a plan's, or the first stage of one
    for study in sorted(p for p in STUDIES.iterdir() if p.is_dir()):
        plan = plans.get(study.name) or runner.load_plan(study.name)
        runs = plan.get("default") or []
        ran |= {f"{study.name}/{runner.row_of(plan, r)[0]}" for r in runs}
        ran |= {f"{study.name}/{row}" for row in (plan.get("checks") or {}).get("rows", [])}
    ran |= {m.removeprefix("studies/") for _, m in names if m.startswith("studies/")}
    for study in sorted(p for p in STUDIES.iterdir() if p.is_dir()):
        plan = plans.get(study.name) or runner.load_plan(study.name)
        for name, extra in (plan.get("rows") or {}).items():
            if f"{study.name}/{name}" in ran and "init" in extra:
                ran.add(f"{study.name}/{extra['init']}")
    rows = {f"{s.name}/{r}" for s in STUDIES.iterdir() if s.is_dir() for r in _rows(s) if r != "base"}
    assert not rows - ran, f"study configs that no page's command and no plan runs: {sorted(rows - ran)}"


def test_the_runner_runs_this_checkouts_cli_and_refuses_another(monkeypatch, tmp_path):
    """Without EGOFLOW, the runner's ``python -m egoflow.cli.app`` must be this checkout's cli/ (installed, as
    ./dev installs it); one whose egoflow.cli is another folder's is refused before any work."""
    module = _runner_module()
    monkeypatch.delenv("EGOFLOW", raising=False)
    runner = module.Runner({}, tmp_path / "out", None, None, dry_run=False)
    runner.check_checkout()  # this environment's egoflow.cli is REPO/cli
    for elsewhere in (tmp_path / "other-checkout", tmp_path / "wheel"):
        monkeypatch.setattr(module, "REPO", elsewhere)
        with pytest.raises(module.StudyError, match=f"{elsewhere}: egoflow.cli here is .*cli/__init__.py, not this "):
            runner.check_checkout()
    assert not (tmp_path / "out").exists()

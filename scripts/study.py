#!/usr/bin/env python3
"""Run a study of configs/studies/STUDY/ from a source checkout: its data, its runs (fit, then each test), its
baselines and its report, each step skipped once done, so an interrupted study goes on where it stopped.

    scripts/study.py STUDY [RUN ...] [--out OUT] [--jobs N] [--minutes M] [--steps N] [--dry-run]

A study is a folder of run configs (``base.yaml`` and the rows that extend it, each named
``studies/STUDY/ROW`` by ``egoflow fit --config``) and ``study.yaml``, its plan: how the data is made, the
options of every fit and test, the runs that run when none is named, and which rows are second stages, pilots
or learning checks. A RUN is ``ROW`` or ``ROW-seedN`` (the row's config at seed N, in ``OUT/ROW-seedN``).

A fit that finished leaves ``OUT/RUN/trained``; one that did not goes on with ``--resume`` from its last
checkpoint. An evaluation is done once its folder holds its ``done`` file (``metrics.json`` unless the plan
says otherwise). Every egoflow command runs with one thread (``OMP_NUM_THREADS=1``), ``--jobs`` runs side by
side, its output appended to ``OUT/RUN.log``. The egoflow commands are this checkout's (``python -m egoflow.cli.app``
with the checkout first on the path, in an environment where the checkout is installed, ``pip install -e .`` as
./dev does, since cli/ is importable only as the installed egoflow.cli), or those of the command in the
environment variable EGOFLOW.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shlex
import subprocess
import sys
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
STUDIES = REPO / "configs" / "studies"
PLAN_KEYS = {"out", "jobs", "prepare", "fit", "minutes", "evaluations", "baselines", "report", "default", "rows",
             "checks"}
ROW_KEYS = {"init", "continue", "max_steps", "minutes", "evaluations", "row"}
SEED = re.compile(r"^(?P<row>.+?)-seed(?P<seed>\d+)$")


class StudyError(Exception):
    """A plan or a request that cannot run: one line, naming the file or the run."""


# --- the plan -------------------------------------------------------------------------------------------------

def load_plan(study: str, studies: Path = STUDIES) -> dict:
    folder = studies / study
    plan_file = folder / "study.yaml"
    where = plan_file.relative_to(REPO) if plan_file.is_relative_to(REPO) else plan_file
    if not plan_file.is_file():
        known = sorted(p.name for p in studies.iterdir() if (p / "study.yaml").is_file()) if studies.is_dir() else []
        raise StudyError(f"{where.parent}: no such study (known: {', '.join(known) or 'none'})")
    try:
        plan = yaml.safe_load(plan_file.read_text()) or {}
    except yaml.YAMLError as exc:
        raise StudyError(f"{where}: not valid YAML ({' '.join(str(exc).split())})") from exc
    unknown = sorted(set(plan) - PLAN_KEYS)
    if unknown:
        raise StudyError(f"{where}: unknown key {unknown[0]!r} (known: {', '.join(sorted(PLAN_KEYS))})")
    rows = sorted(p.stem for p in folder.glob("*.yaml") if p.name != "study.yaml")
    for name, extra in (plan.get("rows") or {}).items():
        bad = sorted(set(extra) - ROW_KEYS)
        if bad:
            raise StudyError(f"{where}: rows.{name}: unknown key {bad[0]!r} (known: {', '.join(sorted(ROW_KEYS))})")
    plan.update(name=study, folder=where.parent, file=where, row_files=rows)
    for run in plan.get("default") or []:
        row_of(plan, run)  # a plan naming a row that is not there fails before any work
    return plan


def row_of(plan: dict, run: str) -> tuple[str, int, dict]:
    """A run's row, seed and the plan's extra settings of it; a run of no row is refused."""
    extra = dict((plan.get("rows") or {}).get(run, {}))
    match = SEED.match(run)
    row, seed = (match["row"], int(match["seed"])) if match and run not in plan["row_files"] else (run, 0)
    if row != run:
        extra = {**(plan.get("rows") or {}).get(row, {}), **extra}
    row = extra.pop("row", row)
    if row not in plan["row_files"]:
        raise StudyError(f"{plan['file']}: {run}: no row {row!r} in {plan['folder']} "
                         f"(rows: {', '.join(r for r in plan['row_files'] if r != 'base')})")
    return row, seed, extra


def fill(values, **fields) -> list[str]:
    return [str(v).format(**fields) for v in values]


# --- running --------------------------------------------------------------------------------------------------

class Runner:
    def __init__(self, plan: dict, out: Path, minutes: float | None, steps: int | None, dry_run: bool):
        self.plan, self.out, self.dry_run = plan, out, dry_run
        self.minutes = minutes  # given: every fit's budget; else the row's, else the plan's
        self.steps = steps
        self.egoflow = shlex.split(os.environ["EGOFLOW"]) if os.environ.get("EGOFLOW") else \
            [sys.executable, "-m", "egoflow.cli.app"]
        self.env = {**os.environ, "OMP_NUM_THREADS": "1",
                    "PYTHONPATH": os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))}
        self.locks: dict[str, threading.Lock] = {}
        self.guard = threading.Lock()
        self.failed: list[str] = []

    def check_checkout(self) -> None:
        """Refuse to start where ``egoflow.cli`` is some other checkout's or an installed wheel's."""
        if os.environ.get("EGOFLOW") or self.dry_run:
            return
        found = subprocess.run([sys.executable, "-c", "import egoflow.cli; print(egoflow.cli.__file__)"],
                               env=self.env, capture_output=True, text=True).stdout.strip()
        if not found or Path(found).resolve() != REPO / "cli" / "__init__.py":
            raise StudyError(f"{REPO}: egoflow.cli here is {found or 'missing'}, not this checkout's cli/: install "
                             f"the checkout (pip install -e {REPO}, as ./dev does) or name the command in EGOFLOW")

    def fields(self, **more) -> dict:
        return {"out": self.out, "steps": self.steps, **more}

    def egoflow_run(self, args: list[str], log: Path | None, append: bool = True, ok=(0,)) -> int:
        line = " ".join(shlex.quote(a) for a in ["egoflow", *args])
        self.say(line + (f"  {'>>' if append else '>'} {log}" if log and self.dry_run else ""))
        if self.dry_run:
            return 0
        if log is None:
            code = subprocess.run([*self.egoflow, *args], env=self.env).returncode
        else:
            log.parent.mkdir(parents=True, exist_ok=True)
            with open(log, "a" if append else "w") as sink:
                code = subprocess.run([*self.egoflow, *args], env=self.env, stdout=sink, stderr=subprocess.STDOUT).returncode
        if code not in ok:
            raise StudyError(f"{line}: exit {code}" + (f" (see {log})" if log else ""))
        return code

    def say(self, line: str, stream=None) -> None:
        with self.guard:  # one line at a time from the runs side by side
            (stream or sys.stdout).write(line + "\n")
            (stream or sys.stdout).flush()

    def lock(self, run: str) -> threading.Lock:
        with self.guard:
            return self.locks.setdefault(run, threading.Lock())

    def prepare(self) -> None:
        prepare = self.plan.get("prepare")
        if not prepare or (self.out / prepare["done"]).is_file():
            return
        for command in prepare["commands"]:
            self.egoflow_run(fill(command, **self.fields()), None)

    def fit(self, run: str) -> None:
        """Train one run, or go on training it; a second stage trains its first stage first."""
        with self.lock(run):
            row, seed, extra = row_of(self.plan, run)
            folder = self.out / run
            if (folder / "trained").is_file():
                return
            config, minutes = f"studies/{self.plan['name']}/{row}", self.minutes if self.minutes is not None else extra.get("minutes", self.plan.get("minutes"))
            start, source, steps = None, None, []
            if "continue" in extra:  # a run trained on past its budget, from the other run's last checkpoint
                other = self.out / (extra["continue"] + ("" if seed == 0 else f"-seed{seed}"))
                if not (other / "checkpoints" / "last.ckpt").is_file():
                    self.say(f"{run}: skipped, {other} has no checkpoint yet")
                    return
                start, source, steps = "--resume", other / "checkpoints" / "last.ckpt", ["--max-steps", str(extra["max_steps"])]
            if "init" in extra:  # a second stage, from the first stage's last checkpoint
                first = extra["init"] + ("" if seed == 0 else f"-seed{seed}")
                self.fit(first)
                start, source = "--init", self.out / first / "checkpoints" / "last.ckpt"
            if (folder / "checkpoints" / "last.ckpt").is_file():  # an interrupted fit goes on where it stopped
                start, source = "--resume", folder / "checkpoints" / "last.ckpt"
            budget = [] if minutes is None else ["--max-minutes", f"{minutes:g}"]
            self.egoflow_run(["fit", "--config", config, "--seed", str(seed), *fill(self.plan.get("fit") or [], **self.fields()),
                              *budget, *steps, "--out", str(folder), *([start, str(source)] if start else [])],
                             self.out / f"{run}.log")
            if not self.dry_run:
                (folder / "trained").touch()

    def evaluate(self, run: str) -> None:
        row, _, extra = row_of(self.plan, run)
        folder = self.out / run
        for name in extra.get("evaluations", list(self.plan.get("evaluations") or {})):
            spec = self.plan["evaluations"][name]
            if any(word in row for word in spec.get("unless", [])) or run not in spec.get("runs", [run]):
                continue
            if (folder / name / spec.get("done", "metrics.json")).is_file():
                continue
            self.egoflow_run(["test", str(folder / "checkpoints" / "last.ckpt"), *fill(spec["options"], **self.fields()),
                              "--out", str(folder / name)], self.out / f"{run}.log")

    def run(self, run: str) -> None:
        try:
            self.fit(run)
            if (self.out / run / "trained").is_file() or self.dry_run:
                self.evaluate(run)
        except StudyError as err:
            self.failed.append(run)
            self.say(f"error: {err}", sys.stderr)

    def baselines(self) -> None:
        for name, options in (self.plan.get("baselines") or {}).items():
            baseline = name.split("-", 1)[0]
            if not (self.out / name / "metrics.json").is_file():
                self.egoflow_run(["test", "--baseline", baseline, *fill(options, **self.fields()),
                                  "--out", str(self.out / name)], self.out / f"{name}.log", append=False)

    def check(self, run: str) -> None:
        """One learning check; exit 1 is a failed check, which is a result here (only a crash leaves no summary)."""
        checks = self.plan["checks"]
        mode, iters, seed, row = check_of(self.plan, run)
        folder = self.out / run
        if (folder / "learning_check.json").is_file():
            return
        if not self.dry_run and folder.exists():
            for path in sorted(folder.rglob("*"), reverse=True):
                path.rmdir() if path.is_dir() else path.unlink()
            folder.rmdir()
        try:
            code = self.egoflow_run(["check-learning", *fill(checks["options"], **self.fields()), "--config",
                                     f"studies/{self.plan['name']}/{row}", "--mode", mode, "--iters", str(iters),
                                     "--seed", str(seed), "--out", str(folder)], self.out / f"{run}.log",
                                    append=False, ok=(0, 1))
            if code == 1 and not (folder / "learning_check.json").is_file():
                raise StudyError(f"{run}: check-learning failed without a summary (see {self.out / run}.log)")
        except StudyError as err:
            self.failed.append(run)
            self.say(f"error: {err}", sys.stderr)


CHECK = re.compile(r"^(?P<mode>full|hybrid|self)-k(?P<iters>\d+)-s(?P<seed>\d+)-(?P<row>.+)$")


def check_runs(plan: dict) -> list[str]:
    """The learning checks that run when none is named: each setting with each row."""
    checks = plan.get("checks")
    return [f"{m}-k{k}-s{s}-{row}" for m, k, s in checks["settings"] for row in checks["rows"]] if checks else []


def check_of(plan: dict, run: str) -> tuple[str, int, int, str]:
    """A learning check's mode, K, seed and row, from its name ``MODE-kK-sSEED-ROW``."""
    match = CHECK.match(run)
    if not match or match["row"] not in plan["checks"]["rows"]:
        raise StudyError(f"{plan['file']}: {run}: not a learning check MODE-kK-sSEED-ROW with ROW one of "
                         f"{', '.join(plan['checks']['rows'])}")
    return match["mode"], int(match["iters"]), int(match["seed"]), match["row"]


def learning_check_table(out: Path) -> str:
    """The learning checks of ``out``: trained metrics and their ratio to zero motion's, one row per check."""
    lines = ["| run | path | EPE3D | ROE | RLE | EPE3D / zero | ROE / zero | RLE / zero | passed |",
             "|---|---|---|---|---|---|---|---|---|"]
    for summary in sorted(out.glob("*/learning_check.json")):
        s = json.loads(summary.read_text())
        run, path = summary.parent.name.rsplit("-", 1)
        if summary.parent.name.endswith("lattice_gradient"):
            run, path = summary.parent.name[:-len("-lattice_gradient")], "lattice_gradient"
        t, r = s["trained"], s["ratio"]
        lines.append(f"| {run} | {path} | {t['EPE3D']:.3f} | {t['ROE']:.3f} | {t['RLE']:.3f} | {r['EPE3D']:.2f} | "
                     f"{r['ROE']:.2f} | {r['RLE']:.2f} | {s['passed']} |")
    return "\n".join(lines) + "\n"


def study(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="scripts/study.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("study", help="a folder of configs/studies/")
    parser.add_argument("runs", nargs="*", metavar="RUN", help="ROW or ROW-seedN (default: the plan's)")
    parser.add_argument("--out", type=Path, help="the study's folder (default: the plan's)")
    parser.add_argument("--jobs", type=int, help="runs side by side (default: the plan's)")
    parser.add_argument("--minutes", type=float, help="each fit's time budget (default: the plan's)")
    parser.add_argument("--steps", type=int, help="learning checks: optimiser steps (default: the plan's)")
    parser.add_argument("--dry-run", action="store_true", help="print the commands that would run, run none")
    parser.add_argument("--studies", type=Path, default=STUDIES, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    try:
        plan = load_plan(args.study, args.studies)
        checks = check_runs(plan)
        runs = args.runs or plan.get("default") or checks
        for run in runs:  # a run that names nothing is refused before any work
            check_of(plan, run) if checks else row_of(plan, run)
        jobs = args.jobs or plan.get("jobs", 2)
        if jobs < 1:
            raise StudyError(f"--jobs: expected at least 1, got {jobs}")
        steps = args.steps if args.steps is not None else (plan.get("checks") or {}).get("steps")
        runner = Runner(plan, args.out or Path(plan.get("out", f"runs/{args.study}")), args.minutes, steps, args.dry_run)
        runner.check_checkout()
        if not args.dry_run:
            runner.out.mkdir(parents=True, exist_ok=True)
        runner.prepare()
    except StudyError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    scored = [] if checks else [r for r in runs if row_of(plan, r)[2].get("evaluations", True) != []]
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        if scored and plan.get("baselines"):
            pool.submit(lambda: _guard(runner, "baselines", runner.baselines))
        for run in runs:
            pool.submit(runner.check if checks else runner.run, run)
    if runner.failed:
        print(f"error: {len(runner.failed)} run(s) failed: {', '.join(runner.failed)}", file=sys.stderr)
        return 1
    if args.dry_run:
        return 0
    if checks:
        print(learning_check_table(runner.out), end="")
    if scored and plan.get("report"):
        code = subprocess.run([sys.executable, "-m", *fill(plan["report"], **runner.fields())], env=runner.env).returncode
        if code:
            print(f"error: the report of {runner.out} failed (exit {code})", file=sys.stderr)
            return 1
    return 0


def _guard(runner: Runner, name: str, work) -> None:
    try:
        work()
    except StudyError as err:
        runner.failed.append(name)
        runner.say(f"error: {err}", sys.stderr)


if __name__ == "__main__":
    sys.exit(study())

"""The typed configuration: strict keys with suggestions, one-line errors, defaults, presets, plain data."""

from __future__ import annotations

import ast
import dataclasses
import re
import shutil
import typing
from pathlib import Path

import pytest
import torch
import yaml
from typer.testing import CliRunner

from egoflow.base.errors import ConfigError, EgoflowError
from egoflow.base.presets import configs_root, load_preset, preset_names
from egoflow.base.protocol import MAX_DEPTH_M
from egoflow.base.schema import closest_key
from egoflow.lattice.build import MODES as LATTICE_MODES
from egoflow.models.config import ModelConfig, load_model_config
from egoflow.data.config import AugmentSchema, DataConfig
from egoflow.training.config import (LossWeightOverrides, RunConfig, resolve_run_config, stored_run_config,
                                     validate_run_config)

REPO = Path(__file__).resolve().parents[1]


def _error(raw: dict) -> str:
    with pytest.raises(ConfigError) as info:
        validate_run_config(raw, "my.yaml")
    message = str(info.value)
    assert "\n" not in message and message.startswith("my.yaml: ")
    return message.removeprefix("my.yaml: ")


def _write(path, document: dict):
    path.write_text(yaml.safe_dump(document))
    return path


# --- unknown keys and bad values ---------------------------------------------------------------------

def test_misspelt_keys_name_their_path_and_the_closest_valid_key(tmp_path):
    assert _error({"trian": {"mode": "full"}}) == "trian: unknown key (did you mean train?)"
    assert _error({"train": {"learning_rate": 5e-3}}) == "train.learning_rate: unknown key (did you mean train.lr?)"
    assert _error({"data": {"num_point": 256}}) == "data.num_point: unknown key (did you mean data.num_points?)"
    assert _error({"data": {"augment": {"jitter_sigm": 0.1}}}) == \
        "data.augment.jitter_sigm: unknown key (did you mean data.augment.jitter_sigma?)"
    assert _error({"train": {"refine": {"gama": 0.5}}}) == \
        "train.refine.gama: unknown key (did you mean train.refine.gamma?)"
    assert _error({"train": {"loss_weights": {"rotaton": 2}}}) == \
        "train.loss_weights.rotaton: unknown key (did you mean train.loss_weights.rotation?)"
    assert _error({"model": {"preset": "tiny", "iter_train": 3}}) == \
        "model.iter_train: unknown key (did you mean model.iters_train?)"
    nothing_close = _error({"train": {"xyzzy": 1}})
    assert nothing_close.startswith("train.xyzzy: unknown key (valid: mode, loss_weights, lr,")
    # The same from a file: the message names the file first.
    path = _write(tmp_path / "typo.yaml", {"train": {"learning_rate": 5e-3}})
    with pytest.raises(ConfigError, match=r"^.*typo\.yaml: train\.learning_rate: unknown key \(did you mean train\.lr\?\)$"):
        resolve_run_config(str(path))


def test_the_suggestion_prefers_spelling_then_abbreviations():
    fields = list(RunConfig.model_fields["train"].annotation.model_fields)
    assert closest_key("batchsize", fields) == "batch_size"
    assert closest_key("bs", fields) == "batch_size"
    assert closest_key("learning_rate", fields) == "lr"
    assert closest_key("qqq", fields) == ""


def test_wrong_types_and_values_give_one_line_naming_the_path():
    assert _error({"train": {"lr": "fast"}}).startswith("train.lr: Input should be a valid number")
    assert _error({"train": {"mode": "semi"}}) == \
        "train.mode: Input should be 'full', 'hybrid' or 'self' (got 'semi')"
    assert _error({"data": {"num_points": 0}}).startswith("data.num_points: Input should be greater than 0")
    assert _error({"train": {"max_steps": 0}}).startswith("train.max_steps: expected -1 (no limit)")
    assert _error({"data": {"augment": {"scale_low": 2.0}}}).startswith("data.augment.scale_low: must not exceed")
    assert _error({"model": 5}).startswith("model: expected a preset name")
    # Two problems, one line.
    both = _error({"train": {"lr": -1.0, "batch_size": 0}})
    assert both.startswith("train.lr: ") and "; train.batch_size: " in both


@pytest.mark.parametrize("raw, path", [
    ({"train": {"epochs": True}}, "train.epochs"), ({"train": {"lr": False}}, "train.lr"),
    ({"data": {"num_points": True}}, "data.num_points"), ({"data": {"augment": {"shift": True}}}, "data.augment.shift"),
    ({"train": {"gradient_clip": True}}, "train.gradient_clip"), ({"train": {"mode": True}}, "train.mode"),
    ({"train": {"refine": {"gamma": False}}}, "train.refine.gamma"),
])
def test_true_or_false_where_a_number_or_name_is_due_is_refused(raw, path):
    # pydantic alone reads `epochs: true` as 1 epoch
    assert _error(raw).startswith(f"{path}: expected a ")
    assert "not true/false" in _error(raw)


def test_true_or_false_is_refused_in_a_model_table_and_kept_where_it_is_due(tmp_path):
    table = load_preset("model", "tiny")
    table["iters_eval"] = True
    with pytest.raises(ConfigError, match=r"^t\.yaml: iters_eval: expected a number, not true/false"):
        load_model_config(table, where="t.yaml")
    flags = validate_run_config({"train": {"refine": {"detach_between_steps": True, "lattice_gradient": True}}})
    assert flags["train"]["refine"]["detach_between_steps"] is True
    assert flags["train"]["refine"]["lattice_gradient"] is True


def test_yaml_1_1_exponents_without_a_dot_are_still_numbers():
    # PyYAML reads `lr: 5e-3` as the string "5e-3"; the schema turns it into the number it means.
    raw = yaml.safe_load("train: {lr: 5e-3}")
    assert raw["train"]["lr"] == "5e-3"
    assert validate_run_config(raw)["train"]["lr"] == 5e-3


def test_model_tables_are_validated_with_their_paths():
    raw = load_preset("model", "tiny")
    raw["flow"]["scales"][3]["down"] = [8, -1]
    with pytest.raises(ConfigError, match=r"^model config: flow\.scales\[3\]\.down\[1\]: Input should be greater"):
        load_model_config(raw)
    raw = load_preset("model", "tiny")
    raw["flow"]["scales"][2]["factor"] = 9.0
    assert _error({"model": raw}).startswith("model.flow.scales: factors must decrease")
    raw = load_preset("model", "tiny")
    raw["pose"]["scales"][0]["up"] = [8]
    assert _error({"model": raw}) == "model.pose.scales[0].up: the pose network has no UpBCL"
    raw = load_preset("model", "tiny")
    del raw["pose"]
    assert _error({"model": raw}) == "model.pose: variant 'decomposed' needs a 'pose' section"
    assert _error({"model": {"preset": "tiny", "lattice_mode": "fast"}}).startswith("model.lattice_mode: Input should be")


# --- the new refinement and initialisation keys --------------------------------------------------------

def test_refinement_keys_have_their_defaults_and_are_validated():
    train = validate_run_config({})["train"]
    assert train["refine"] == {"supervise": "final", "step_weights": "uniform", "gamma": 0.8,
                               "detach_between_steps": False, "lattice_gradient": False, "random_iters": None}
    assert train["pose_init"] == "zero" and train["divergence_factor"] == 10.0
    assert _error({"train": {"divergence_factor": 1.0}}).startswith("train.divergence_factor:")
    ok = validate_run_config({"train": {"refine": {"random_iters": [2, 4], "supervise": "every_step",
                                                   "step_weights": "increasing", "gamma": 1.0}}})
    assert ok["train"]["refine"]["random_iters"] == [2, 4]
    for bad in ([3, 1], [0, 2], [1, 2, 3], [2]):
        assert _error({"train": {"refine": {"random_iters": bad}}}).startswith(
            "train.refine.random_iters: expected null or [lo, hi] with 1 <= lo <= hi")
    assert _error({"train": {"refine": {"supervise": "all"}}}) == \
        "train.refine.supervise: Input should be 'final' or 'every_step' (got 'all')"
    assert _error({"train": {"refine": {"step_weights": "decreasing"}}}).startswith("train.refine.step_weights: ")
    for gamma in (0, 1.5):
        assert _error({"train": {"refine": {"gamma": gamma}}}).startswith("train.refine.gamma: ")
    assert _error({"train": {"pose_init": "random"}}).startswith("train.pose_init: Input should be 'zero' or 'xavier'")
    assert _error({"train": {"zero_init_pose": True}}).startswith("train.zero_init_pose: unknown key")


def test_data_evaluation_keys():
    data = validate_run_config({})["data"]
    assert (data["eval_num_points"], data["eval_seed"]) == (8192, 0)
    assert validate_run_config({"data": {"eval_num_points": None}})["data"]["eval_num_points"] is None
    assert _error({"data": {"eval_seed": "x"}}).startswith("data.eval_seed: ")
    assert validate_run_config({"data": {"augment": None}})["data"]["augment"] is None


# --- defaults, merging, presets --------------------------------------------------------------------------

def _defaults_outside_the_schema(path: Path) -> list[str]:
    """Class fields and function parameters of ``path`` named as a ``data`` key of the schema and given a default."""
    names = set(DataConfig.model_fields) | set(AugmentSchema.model_fields)
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ClassDef):
            found += [f"{node.name}.{s.target.id}" for s in node.body if isinstance(s, ast.AnnAssign)
                      and s.value is not None and isinstance(s.target, ast.Name) and s.target.id in names]
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            args = node.args.posonlyargs + node.args.args
            given = list(zip(args[len(args) - len(node.args.defaults):], node.args.defaults))
            given += [(a, d) for a, d in zip(node.args.kwonlyargs, node.args.kw_defaults) if d is not None]
            found += [f"{node.name}({a.arg}=)" for a, _ in given if a.arg in names]
    return [f"{path.relative_to(REPO)}: {where}" for where in found]


def test_the_run_defaults_exist_once_in_the_schema():
    from egoflow.data.dataset import SamplingConfig

    # The sampling the data section feeds is built from it field by field: no default of its own.
    assert all(f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
               for f in dataclasses.fields(SamplingConfig))
    assert [f.name for f in dataclasses.fields(SamplingConfig) if f.name in DataConfig.model_fields] == \
        ["num_points", "max_depth", "stride", "augment"]
    # Nothing in egoflow/ repeats a data-section default (augmentation, points, depth, stride, seeds).
    schema = REPO / "egoflow" / "data" / "config.py"   # the data section of the run schema
    assert _defaults_outside_the_schema(schema)  # the scan sees the schema's own
    repeated = [line for path in sorted((REPO / "egoflow").rglob("*.py")) if path != schema
                for line in _defaults_outside_the_schema(path)]
    assert not repeated, "defaults repeated outside egoflow/data/config.py:\n" + "\n".join(repeated)


def test_the_depth_cut_is_written_once():
    # egoflow.base.protocol is the one place (prep, below egoflow, shares it); the schema's default is it.
    assert DataConfig().max_depth == MAX_DEPTH_M
    literals = sorted({str(path.relative_to(REPO)) for package in ("egoflow", "data_prep", "cli")
                       for path in (REPO / package).rglob("*.py")
                       for node in ast.walk(ast.parse(path.read_text(), str(path)))
                       if isinstance(node, ast.Constant) and type(node.value) is float and node.value == MAX_DEPTH_M})
    assert literals == ["egoflow/base/protocol.py"]
    in_configs = [str(p.relative_to(REPO)) for p in sorted((REPO / "configs").rglob("*.yaml"))
                  if re.search(r"^\s*max_depth:", p.read_text(), re.M)]
    assert not in_configs, f"the depth cut repeated in {in_configs}: leave it to the schema's default"


def test_schema_field_sets_match_the_dataclasses_they_feed():
    from egoflow.losses import LossWeights

    assert {f.name for f in dataclasses.fields(LossWeights)} == set(LossWeightOverrides.model_fields)
    assert typing.get_args(ModelConfig.model_fields["lattice_mode"].annotation) == LATTICE_MODES


def test_overrides_merge_key_by_key_over_the_defaults():
    config = resolve_run_config(train={"lr": 1e-3, "lr_decay": None}, data={"stride": 1},
                                model="tiny", model_overrides={"iters_train": 3})
    assert config["train"]["lr"] == 1e-3 and config["train"]["epochs"] == 85
    assert config["train"]["lr_decay"] == {"start_epoch": 85, "every_epochs": 35, "factor": 0.7}
    assert config["data"]["stride"] == 1 and config["data"]["num_points"] == 8192
    assert config["model"]["name"] == "tiny" and config["model"]["iters_train"] == 3
    partial = validate_run_config({"train": {"lr_decay": {"factor": 0.5}, "loss_weights": {"rigid": 2.0}}})
    assert partial["train"]["lr_decay"] == {"start_epoch": 85, "every_epochs": 35, "factor": 0.5}
    assert partial["train"]["loss_weights"] == {"rigid": 2.0}


def test_experiment_configs_by_name_and_by_path(tmp_path):
    name = "studies/street_ablation/hybrid-k5"
    assert name in preset_names("experiments")
    by_name = resolve_run_config(name)
    copy = tmp_path / "mine.yaml"
    shutil.copyfile(str(configs_root().joinpath(f"{name}.yaml")), copy)
    assert resolve_run_config(str(copy)) == by_name
    assert by_name["train"]["mode"] == "hybrid" and by_name["data"]["num_points"] == 512
    assert by_name["model"]["name"] == "tiny" and by_name["model"]["iters_train"] == 5
    # Options still win over the experiment.
    assert resolve_run_config(name, train={"mode": "self"})["train"]["mode"] == "self"
    with pytest.raises(ConfigError, match="unknown experiments preset 'ablation-nope'.*studies/street_ablation/full-total"):
        resolve_run_config("ablation-nope")
    with pytest.raises(ConfigError, match="unknown experiments preset 'studies/street_ablation/nope'"):
        resolve_run_config("studies/street_ablation/nope")
    with pytest.raises(ConfigError, match="missing.yaml: no such file"):
        resolve_run_config(str(tmp_path / "missing.yaml"))


def test_an_experiment_extends_another_and_gives_only_what_it_changes(tmp_path):
    base = resolve_run_config("studies/cpu_recipe/hybrid-k5")
    mine = _write(tmp_path / "mine.yaml", {"extends": "studies/cpu_recipe/hybrid-k5", "train": {"lr": 5e-4},
                                           "model": {"pose": {"pooling": "moments"}}})
    resolved = resolve_run_config(str(mine))
    assert resolved["train"] == {**base["train"], "lr": 5e-4}
    assert resolved["data"] == base["data"]
    assert resolved["model"]["pose"]["pooling"] == "moments"
    assert resolved["model"]["pose"]["dropout"] == base["model"]["pose"]["dropout"] == 0.0  # merged key by key
    assert resolved["model"] == resolve_run_config("studies/cpu_recipe/hybrid-k5-moments")["model"]
    # A path is read beside the file that names it, and chains go on: mine -> child -> hybrid-k5 -> its base.
    (tmp_path / "sub").mkdir()
    child = _write(tmp_path / "sub" / "child.yaml", {"extends": "../mine.yaml", "train": {"mode": "self"}})
    assert resolve_run_config(str(child))["train"] == {**base["train"], "lr": 5e-4, "mode": "self"}
    # A model named whole replaces the base's model.
    whole = _write(tmp_path / "whole.yaml", {"extends": "studies/cpu_recipe/hybrid-k5", "model": "small"})
    assert resolve_run_config(str(whole))["model"] == resolve_run_config(model="small")["model"]


def test_extends_errors_name_the_files(tmp_path):
    a, b = tmp_path / "a.yaml", tmp_path / "b.yaml"
    _write(a, {"extends": "b.yaml"})
    _write(b, {"extends": "a.yaml"})
    with pytest.raises(ConfigError, match=r"a\.yaml: extends: a cycle \(.*a\.yaml -> .*b\.yaml -> .*a\.yaml\)"):
        resolve_run_config(str(a))
    _write(a, {"extends": 3})
    with pytest.raises(ConfigError, match=r"a\.yaml: extends: expected an experiment name or a YAML path, got 3"):
        resolve_run_config(str(a))
    _write(a, {"extends": "no-such-experiment"})
    with pytest.raises(ConfigError, match="unknown experiments preset 'no-such-experiment'"):
        resolve_run_config(str(a))
    # A bad key in the base is reported with every file of the chain.
    _write(b, {"train": {"learning_rate": 1e-3}})
    _write(a, {"extends": "b.yaml"})
    with pytest.raises(ConfigError) as info:
        resolve_run_config(str(a))
    assert str(info.value).startswith(f"{b} + {a}: train.learning_rate: unknown key")


def test_every_shipped_experiment_and_model_preset_validates():
    for name in preset_names("experiments"):
        assert resolve_run_config(name)["model"]["flow"]["scales"]
    assert {"paper", "w8", "tiny"} <= set(preset_names("model"))
    for name in preset_names("model"):
        assert load_model_config(name).name == name


def test_model_presets_take_their_scale_factors_from_the_lattice_once(tmp_path):
    lattice = [row["scale_factor"] for row in load_preset("lattice", "paper")["scales"]]
    for name in preset_names("model"):
        raw = load_preset("model", name)
        assert raw["lattice"] == "paper"
        assert not any("factor" in row for section in ("flow", "pose") for row in raw[section]["scales"])
        model = load_model_config(name)
        assert list(model.scale_factors) == lattice
        assert [r.factor for r in model.pose.scales] == lattice[:len(model.pose.scales)]
    # A row's own factor stays; a pose row follows its flow row; a lattice of another length is refused.
    raw = load_preset("model", "tiny")
    raw["flow"]["scales"][0]["factor"] = 4.0
    assert load_model_config(raw).scale_factors[:2] == (4.0, 2.0)
    assert load_model_config(raw).pose.scales[0].factor == 4.0
    short = _write(tmp_path / "short.yaml", {"scales": [{"scale_factor": 1.0, "blur_radius": 1}]})
    with pytest.raises(ConfigError, match=r"^model config: flow\.scales: 7 scales, but .*short\.yaml lists 1"):
        load_model_config({**load_preset("model", "tiny"), "lattice": str(short)})


def test_model_presets_by_name_and_by_path(tmp_path):
    copy = tmp_path / "mine.yaml"
    shutil.copyfile(str(configs_root().joinpath("model", "w8.yaml")), copy)
    assert load_model_config(str(copy)) == load_model_config("w8")
    assert resolve_run_config(model=str(copy))["model"] == resolve_run_config(model="w8")["model"]
    # A saved config (model = the full width table) resolves to itself.
    config = resolve_run_config(model="tiny")
    assert validate_run_config(config) == config
    bad = _write(tmp_path / "bad.yaml", {**load_preset("model", "tiny"), "widht": 2})
    with pytest.raises(ConfigError, match=r"bad\.yaml: widht: unknown key"):
        resolve_run_config(model=str(bad))


def test_errors_share_the_base_error_type():
    assert issubclass(ConfigError, EgoflowError) and issubclass(ConfigError, ValueError)


# --- plain data --------------------------------------------------------------------------------------------

def _builtin_only(value) -> bool:
    if isinstance(value, dict):
        return all(isinstance(k, str) and _builtin_only(v) for k, v in value.items())
    if isinstance(value, list):
        return all(_builtin_only(v) for v in value)
    return value is None or type(value) in (bool, int, float, str)


def test_resolved_config_is_plain_data_that_survives_weights_only_loading(tmp_path):
    config = resolve_run_config("studies/street_ablation/self-k5",
                                train={"refine": {"random_iters": [1, 3]}, "loss_weights": {"rigid": 2.0}})
    assert _builtin_only(config)
    torch.save({"hyper_parameters": {"config": config}}, tmp_path / "c.ckpt")
    loaded = torch.load(tmp_path / "c.ckpt", weights_only=True)["hyper_parameters"]["config"]
    assert loaded == config
    assert yaml.safe_load(yaml.safe_dump(config)) == config
    assert load_model_config(loaded["model"]) == load_model_config("tiny", iters_train=5, iters_eval=5)


def test_configs_stored_before_pose_init_are_mapped():
    config = resolve_run_config(model="tiny")
    old = {**config, "train": {k: v for k, v in config["train"].items() if k not in ("pose_init", "refine")}}
    old["train"]["zero_init_pose"] = False
    old["data"] = {k: v for k, v in config["data"].items() if k != "eval_seed"}
    upgraded = stored_run_config(old, "old.ckpt")
    assert upgraded["train"]["pose_init"] == "xavier"
    assert upgraded["train"]["refine"] == config["train"]["refine"] and upgraded["data"] == config["data"]


# --- packaging and the command line --------------------------------------------------------------------------

def test_presets_are_egoflow_package_data_not_a_configs_package():
    # The wheel installs configs/ as egoflow/configs (see setup.py); a package there would reintroduce
    # a top-level `configs` import package in source checkouts.
    root = configs_root()
    assert root.joinpath("model", "paper.yaml").is_file()
    assert not [p.name for p in _walk(root) if p.name.endswith(".py")]


def _walk(folder):
    for entry in folder.iterdir():
        yield entry
        if entry.is_dir():
            yield from _walk(entry)


def test_fit_refuses_a_misspelt_experiment_key_in_one_line(tmp_path, write_pairs):
    from egoflow.cli.app import app

    data = write_pairs(tmp_path / "train.h5", pairs=1, points=50)
    path = _write(tmp_path / "exp.yaml", {"data": {"num_point": 256}})
    result = CliRunner().invoke(app, ["fit", "--data", str(data), "--config", str(path), "--out", str(tmp_path / "run")])
    assert result.exit_code != 0
    assert "exp.yaml: data.num_point: unknown key (did you mean data.num_points?)" in result.output
    assert not (tmp_path / "run").exists()


def test_a_model_override_merges_into_its_section_key_by_key(tmp_path):
    import yaml

    path = tmp_path / "exp.yaml"
    path.write_text(yaml.safe_dump({"model": {"preset": "tiny", "iters_train": 5, "pose": {"dropout": 0.0}}}))
    model = resolve_run_config(path)["model"]
    tiny = resolve_run_config(model="tiny")["model"]
    assert model["pose"]["dropout"] == 0.0 and tiny["pose"]["dropout"] == 0.5
    assert {k: v for k, v in model["pose"].items() if k != "dropout"} == \
        {k: v for k, v in tiny["pose"].items() if k != "dropout"}  # the rest of the section is tiny's
    assert model["iters_train"] == 5 and model["flow"] == tiny["flow"]


# --- non-finite numbers, bounds, unreadable files ------------------------------------------------------

@pytest.mark.parametrize("value", [float("inf"), float("-inf"), float("nan")])
@pytest.mark.parametrize("section", [
    {"train": {"lr": None}}, {"train": {"gradient_clip": None}}, {"train": {"divergence_factor": None}},
    {"train": {"loss_weights": {"rigid": None}}}, {"train": {"lr_decay": {"factor": None}}},
    {"data": {"max_depth": None}}, {"data": {"augment": {"rotation_deg": None}}},
    {"train": {"refine": {"gamma": None}}},
])
def test_every_non_finite_float_is_refused_with_its_path(section, value):
    # `.inf` passed every field whose only bound is a lower one (lr > 0); the schema itself refuses it now
    raw, path = {}, []
    node, source = raw, section
    while True:
        (key, inner), = source.items()
        path.append(key)
        if inner is None:
            node[key] = value
            break
        node = node.setdefault(key, {})
        source = inner
    message = _error(raw)
    assert message.startswith(".".join(path) + ": Input should be a finite number")


def test_non_finite_yaml_numbers_in_a_model_table_are_refused(tmp_path):
    table = load_preset("model", "tiny")
    table["pose"]["dropout"] = float("nan")
    with pytest.raises(ConfigError, match=r"pose\.dropout: Input should be a finite number"):
        load_model_config(table, where="t.yaml")


def test_training_point_counts_are_bounded():
    # training repeats points of a smaller cloud up to num_points: 10**9 would fill memory before a step
    from egoflow.data.config import MAX_TRAIN_POINTS

    assert _error({"data": {"num_points": MAX_TRAIN_POINTS + 1}}).startswith(
        f"data.num_points: Input should be less than or equal to {MAX_TRAIN_POINTS}")
    assert _error({"data": {"num_points": 10 ** 9}}).startswith("data.num_points: ")
    assert validate_run_config({"data": {"num_points": MAX_TRAIN_POINTS}})["data"]["num_points"] == MAX_TRAIN_POINTS


@pytest.mark.parametrize("raw, path", [({"train": {"seed": -1}}, "train.seed"),
                                       ({"data": {"eval_seed": 2 ** 32}}, "data.eval_seed")])
def test_seeds_are_held_to_the_range_numpy_and_lightning_take(raw, path):
    # Lightning's seed_everything raises a bare ValueError for them once the run has started
    assert _error(raw).startswith(f"{path}: Input should be ")
    assert validate_run_config({"train": {"seed": 2 ** 32 - 1}})["train"]["seed"] == 2 ** 32 - 1


def test_refinement_counts_are_bounded():
    from egoflow.models.config import MAX_ITERS

    for overrides in ({"iters_eval": MAX_ITERS + 1}, {"iters_train": 10 ** 8}):
        with pytest.raises(ConfigError, match=f"iters_.*less than or equal to {MAX_ITERS}"):
            resolve_run_config(model="tiny", model_overrides=overrides)
    assert resolve_run_config(model="tiny", model_overrides={"iters_eval": MAX_ITERS})["model"]["iters_eval"] \
        == MAX_ITERS
    assert _error({"train": {"refine": {"random_iters": [1, MAX_ITERS + 1]}}}).startswith(
        f"train.refine.random_iters: expected null or [lo, hi] with 1 <= lo <= hi <= {MAX_ITERS}")


def test_a_config_file_that_is_not_utf8_or_no_file_is_one_line(tmp_path):
    latin = tmp_path / "latin.yaml"
    latin.write_bytes("train:\n  lr: 0.001  # café\n".encode("latin-1"))
    with pytest.raises(ConfigError, match=r"latin\.yaml: not UTF-8 text \(byte 25 "):
        resolve_run_config(str(latin))
    binary = tmp_path / "blob.yaml"
    binary.write_bytes(b"\xff\xfe\x00\x01")
    with pytest.raises(ConfigError, match=r"blob\.yaml: not UTF-8 text \(byte 0"):
        load_preset("experiments", str(binary))
    (tmp_path / "sub").mkdir()
    with pytest.raises(ConfigError, match=r"sub: is a folder, not a file"):
        load_preset("experiments", f"{tmp_path}/sub/")
    with pytest.raises(ConfigError, match="/dev/null: not a regular file"):
        load_preset("experiments", "/dev/null")


def test_a_folder_named_like_a_preset_is_named_as_a_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "myexp").mkdir()
    (tmp_path / "notes").write_text("train: {}\n")
    with pytest.raises(ConfigError, match="myexp: is a folder, not a YAML file"):
        resolve_run_config("myexp")
    with pytest.raises(ConfigError, match=r"notes: not a \.yaml / \.yml file name"):
        load_preset("experiments", "notes")
    with pytest.raises(ConfigError, match="unknown experiments preset 'nothing-here'"):
        load_preset("experiments", "nothing-here")


def test_extends_errors_name_the_file_that_holds_the_extends(tmp_path):
    a, b, c = tmp_path / "a.yaml", tmp_path / "b.yaml", tmp_path / "c.yaml"
    _write(a, {"extends": "b.yaml"})
    _write(b, {"extends": "missing.yaml"})
    with pytest.raises(ConfigError) as info:
        resolve_run_config(str(a))
    assert str(info.value) == f"{a}: extends: {b}: extends: {tmp_path / 'missing.yaml'}: no such file"
    _write(b, {"extends": "c.yaml"})
    c.write_text("train: [unclosed\n")
    with pytest.raises(ConfigError, match=rf"^{b}: extends: {c}: not valid YAML"):
        resolve_run_config(str(b))
    c.write_bytes(b"train:\n  lr: \xe9\n")
    with pytest.raises(ConfigError, match=rf"^{a}: extends: {b}: extends: {c}: not UTF-8 text"):
        resolve_run_config(str(a))


@pytest.mark.parametrize("document, words", [
    ({"train": {"lr": float("inf")}}, "train.lr: Input should be a finite number"),
    ({"train": {"refine": {"random_iters": [3, 1]}}}, "expected null or [lo, hi] with 1 <= lo <= hi"),
])
def test_fit_prints_a_config_error_whole(tmp_path, write_pairs, document, words):
    # "[lo, hi]" is rich markup syntax: the error line must show it as it is
    from egoflow.cli.app import app

    data = write_pairs(tmp_path / "train.h5", pairs=1, points=50)
    path = _write(tmp_path / "exp.yaml", document)
    result = CliRunner().invoke(app, ["fit", "--data", str(data), "--config", str(path), "--out", str(tmp_path / "run")])
    assert result.exit_code == 1 and "Traceback" not in result.output
    assert words in result.output and str(path) in result.output
    assert not (tmp_path / "run").exists()


def test_fit_config_that_is_a_folder_exits_2(tmp_path, write_pairs, monkeypatch):
    from egoflow.cli.app import app

    monkeypatch.chdir(tmp_path)
    data = write_pairs(tmp_path / "train.h5", pairs=1, points=50)
    (tmp_path / "exps").mkdir()
    for value in ("exps", "exps/"):
        result = CliRunner().invoke(app, ["fit", "--data", str(data), "--config", value, "--out", "run"])
        assert result.exit_code == 2 and "Invalid value for '--config'" in result.output
        assert "is a folder" in result.output and "unknown" not in result.output
    assert not (tmp_path / "run").exists()

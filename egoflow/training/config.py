"""The run configuration: its typed schema (with the model table of egoflow.models.config, the one place of
the defaults) and its resolution.

``egoflow fit`` resolves, in order: the defaults below, an experiment config (a recipe's or a study
row's name, see egoflow.base.presets, or a YAML path), then the command-line options; nested mappings merge key by
key. The result is a plain nested dict of builtin types with every default filled (``model`` resolved
into the full width table), so it is written to ``RUN/config.yaml``, stored in checkpoints and read back
with ``torch.load(weights_only=True)``. The code reads it back as the frozen objects below
(:func:`run_settings`); the types it feeds (egoflow.data's sampling and augmentation) hold no defaults of
their own, and tests/test_config.py keeps it that way. The ``data`` section's schema is
egoflow.data.config (below training, so evaluation and the API read it without training).
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Annotated, Any, Literal, Optional

from pydantic import Field, NonNegativeFloat, NonNegativeInt, PositiveFloat, PositiveInt, model_serializer, \
    model_validator

from egoflow.base.errors import ConfigError
from egoflow.base.presets import deep_merge, load_preset, preset_source
from egoflow.base.schema import Seed, StrictModel, problem, validate
from egoflow.data.config import DataConfig

Fraction = Annotated[float, Field(gt=0, le=1)]

# Lightning's names of the precisions the model trains in (egoflow.precision.PRECISIONS: the ``-true`` half
# types and Transformer Engine would cast the clouds themselves); which device runs which: egoflow.precision.
Precision = Literal["64-true", "32-true", "bf16-mixed", "16-mixed"]


class LossWeightOverrides(StrictModel):
    """Per-term overrides of the mode's loss weights (egoflow.losses.LossWeights); unset = the mode's."""

    epe3d: Optional[NonNegativeFloat] = None
    nonrigid: Optional[NonNegativeFloat] = None
    rigid: Optional[NonNegativeFloat] = None
    forward_backward: Optional[NonNegativeFloat] = None
    nearest_neighbour: Optional[NonNegativeFloat] = None
    rotation: Optional[NonNegativeFloat] = None     # w_rot inside the rigid loss

    @model_serializer(mode="wrap")
    def _only_set(self, handler) -> dict[str, float]:
        # Only the overridden terms, so the consumer can splat them over the mode's weights.
        return {k: v for k, v in handler(self).items() if v is not None}


class LrDecay(StrictModel):
    """The paper's schedule: constant for ``start_epoch`` epochs, then x``factor`` every ``every_epochs``."""

    start_epoch: NonNegativeInt = 85
    every_epochs: PositiveInt = 35
    factor: Fraction = 0.7


class RefineConfig(StrictModel):
    """How the K pose-refinement steps are trained."""

    supervise: Literal["final", "every_step"] = "final"   # the rigid loss on the last step's pose, or on each's
    step_weights: Literal["uniform", "increasing"] = "uniform"   # every_step only
    gamma: Fraction = 0.8                    # increasing: step i of K weighs gamma**(K - i)
    detach_between_steps: bool = False       # no gradient from one step's pose into the next step
    lattice_gradient: bool = False            # the moved cloud's lattice keeps the graph of its positions
    random_iters: Optional[list[int]] = None  # [lo, hi]: K drawn per training step from lo..hi

    @model_validator(mode="after")
    def _check(self) -> "RefineConfig":
        r = self.random_iters
        if r is not None:
            from egoflow.models.config import MAX_ITERS  # late: the models package pulls in torch

            if not (len(r) == 2 and 1 <= r[0] <= r[1] <= MAX_ITERS):
                raise problem("random_iters", f"expected null or [lo, hi] with 1 <= lo <= hi <= {MAX_ITERS}, "
                                              f"got {r}")
        return self


class TrainConfig(StrictModel):
    """The paper's training (§4 "Implementation details", appendix A)."""

    mode: Literal["full", "hybrid", "self"] = "hybrid"   # the loss weights of docs/DESIGN.md's table
    loss_weights: LossWeightOverrides = LossWeightOverrides()   # e.g. {forward_backward: 0.5}
    lr: PositiveFloat = 1.0e-4                # Adam
    lr_decay: LrDecay = LrDecay()
    epochs: PositiveInt = 85
    max_steps: int = -1                       # > 0: stop after that many optimiser steps instead
    batch_size: PositiveInt = 1               # the paper trained at batch size 1
    seed: Seed = 0
    precision: Precision = "32-true"
    gradient_clip: Optional[PositiveFloat] = None   # e.g. 10.0 to clip the gradient norm
    # stop when the running mean of the loss exceeds this multiple of its lowest; null: never
    divergence_factor: Optional[Annotated[float, Field(gt=1)]] = 10.0
    pose_init: Literal["zero", "xavier"] = "zero"   # zero: the pose regressor's last layer starts at zero
    refine: RefineConfig = RefineConfig()
    val_every_epochs: PositiveInt = 1
    log_every_steps: PositiveInt = 10
    # The checkpoint a run's weights start from (a file or pretrained:NAME, as `fit --init` takes it) and
    # its SHA-256. `fit` records both, and keeps the first run's across --resume; a config that sets them
    # starts its run from that checkpoint, and a digest the file does not have is refused.
    init: Optional[str] = None
    init_sha256: Optional[Annotated[str, Field(pattern=r"^[0-9a-f]{64}$")]] = None

    @model_validator(mode="after")
    def _check(self) -> "TrainConfig":
        if self.max_steps == 0 or self.max_steps < -1:
            raise problem("max_steps", f"expected -1 (no limit) or a positive number, got {self.max_steps}")
        if self.init_sha256 is not None and self.init is None:
            raise problem("init_sha256", "names the digest of an init checkpoint, but train.init is not set")
        return self


class RunConfig(StrictModel):
    """The whole run; its plain form (:func:`validate_run_config`) is what run folders and checkpoints store."""

    train: TrainConfig = TrainConfig()
    data: DataConfig = DataConfig()
    # A model preset name or YAML path, {preset: NAME, <top-level overrides>}, or a full width table.
    model: Any = "paper"


def _resolve_model(source: Any, overrides: dict, where: str) -> dict[str, Any]:
    from egoflow.models.config import load_model_config  # late: the models package pulls in torch

    if isinstance(source, dict) and "flow" not in source:
        # {preset: tiny, variant: total, iters_train: 5}: a preset with top-level overrides
        if "preset" not in source:
            raise ConfigError(f"{where}: model: give a preset name, a YAML path, a full width table "
                              "or {preset: NAME, ...}")
        overrides = {k: v for k, v in source.items() if k != "preset"} | overrides
        source = source["preset"]
    if isinstance(source, dict):
        return load_model_config(source, where=where, root="model", **overrides).to_dict()
    if not isinstance(source, str):
        raise ConfigError(f"{where}: model: expected a preset name, a YAML path or a mapping, got {source!r}")
    # A user's model file names itself in errors; a shipped preset is valid, so a problem is an override's.
    is_file = preset_source("model", source) == source
    return load_model_config(source, where=None if is_file else where, root="" if is_file else "model",
                             **overrides).to_dict()


def validate_run_config(raw: dict, where: str = "config", model_overrides: Optional[dict] = None) -> dict[str, Any]:
    """A whole configuration (partial sections allowed) validated, with every default filled, as plain data."""
    run = validate(RunConfig, raw, where)
    clean = {k: v for k, v in (model_overrides or {}).items() if v is not None}
    return {"train": run.train.model_dump(), "data": run.data.model_dump(),
            "model": _resolve_model(run.model, clean, where)}


def run_settings(config: dict) -> RunConfig:
    """A resolved configuration (the plain data that run folders and checkpoints store) as the frozen schema
    objects the code reads: typed values, so no consumer re-casts or re-defaults them."""
    return RunConfig.model_validate(config)


def resolve_run_config(config_file: Optional[str | Path] = None, *, train: Optional[dict] = None,
                       data: Optional[dict] = None, model: Optional[str] = None,
                       model_overrides: Optional[dict] = None, base: Optional[dict] = None) -> dict[str, Any]:
    """The defaults, then ``base`` (a command's own defaults), then ``config_file`` (an experiment name or a
    YAML path), then the options (None = unset).

    The model section is resolved into the full width table, so the result alone rebuilds the network.
    """
    clean = lambda d: {k: v for k, v in (d or {}).items() if v is not None}  # noqa: E731
    options = {section: clean(values) for section, values in (("train", train), ("data", data)) if clean(values)}
    if model is not None:
        options["model"] = model
    has_options = bool(options) or bool(clean(model_overrides))
    raw: dict = copy.deepcopy(base or {})
    where = "command line"
    if config_file is not None:
        loaded, sources = load_experiment(config_file)
        raw = _merge_config(raw, loaded)
        # A bad value may come from any of them, so a message names every source.
        where = " + ".join(sources) + (" + command line" if has_options else "")
    return validate_run_config(deep_merge(raw, options), where, model_overrides)


def load_experiment(config_file: str | Path, _chain: tuple[str, ...] = ()) -> tuple[dict, list[str]]:
    """An experiment config merged over the one it names in ``extends:`` (an experiment name or a YAML path,
    relative to the file), recursively; not validated. Returns it and its sources, the base first."""
    source = preset_source("experiments", config_file)
    if source in _chain:
        raise ConfigError(f"{source}: extends: a cycle ({' -> '.join(_chain + (source,))})")
    loaded = load_preset("experiments", config_file)
    parent = loaded.pop("extends", None)
    if parent is None:
        return loaded, [source]
    if not isinstance(parent, str) or not parent:
        raise ConfigError(f"{source}: extends: expected an experiment name or a YAML path, got {parent!r}")
    if preset_source("experiments", parent) == parent and source == str(config_file):  # a path beside a file
        parent = str(Path(config_file).parent / parent)
    try:
        base, sources = load_experiment(parent, _chain + (source,))
    except ConfigError as err:
        if "extends: a cycle" in str(err):  # already names the whole chain
            raise
        # the parent's own message names the parent; the user has to know which file pointed there
        raise ConfigError(f"{source}: extends: {err}") from None
    return _merge_config(base, loaded), sources + [source]


def _merge_config(base: dict, override: dict) -> dict:
    given = override.get("model")
    if given is not None and not (isinstance(given, dict) and "flow" not in given):
        base = {k: v for k, v in base.items() if k != "model"}  # a name, a path or a width table replaces it whole
    return deep_merge(base, override)  # ({preset: NAME, ...} and top-level overrides merge key by key)


def stored_run_config(config: dict, where: str) -> dict[str, Any]:
    """The configuration stored in a checkpoint, validated; older checkpoints' keys are mapped to today's."""
    config = copy.deepcopy(config)
    train = config.get("train")
    if isinstance(train, dict) and "zero_init_pose" in train:
        # Before train.pose_init, a bool chose between the zeroed and the default (xavier) initialisation.
        train["pose_init"] = "zero" if train.pop("zero_init_pose") else "xavier"
    return validate_run_config(config, where)

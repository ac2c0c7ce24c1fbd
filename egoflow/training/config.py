"""The run configuration: its typed schema (the one place of the defaults) and its resolution.

``egoflow fit`` resolves, in order: the defaults below, an experiment config (a recipe's or a study
row's name, see egoflow_base.presets, or a YAML path), then the command-line options; nested mappings merge key by
key. The result is a plain nested dict of builtin types with every default filled (``model`` resolved
into the full width table), so it is written to ``RUN/config.yaml``, stored in checkpoints and read back
with ``torch.load(weights_only=True)``. ``configs/train/default.yaml`` mirrors the defaults for reading;
a test keeps it equal to :class:`RunConfig`.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Annotated, Any, Literal, Optional

from pydantic import Field, NonNegativeFloat, NonNegativeInt, PositiveFloat, PositiveInt, model_serializer, \
    model_validator

from egoflow_base.errors import ConfigError
from egoflow_base.presets import deep_merge, load_preset, preset_source
from egoflow_base.schema import Seed, StrictModel, problem, validate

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
    start_epoch: NonNegativeInt = 85
    every_epochs: PositiveInt = 35
    factor: Fraction = 0.7


class RefineConfig(StrictModel):
    """How the K pose-refinement steps are trained."""

    supervise: Literal["final", "every_step"] = "final"
    step_weights: Literal["uniform", "increasing"] = "uniform"
    gamma: Fraction = 0.8                    # increasing: step i of K weighs gamma**(K - i)
    detach_between_steps: bool = False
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
    mode: Literal["full", "hybrid", "self"] = "hybrid"
    loss_weights: LossWeightOverrides = LossWeightOverrides()
    lr: PositiveFloat = 1.0e-4
    lr_decay: LrDecay = LrDecay()
    epochs: PositiveInt = 85
    max_steps: int = -1
    batch_size: PositiveInt = 1
    seed: Seed = 0
    precision: Precision = "32-true"
    gradient_clip: Optional[PositiveFloat] = None
    divergence_factor: Optional[Annotated[float, Field(gt=1)]] = 10.0   # null: no divergence guard
    pose_init: Literal["zero", "xavier"] = "zero"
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


class AugmentSchema(StrictModel):
    """HPLFlowNet's augmentation (egoflow.data.augment.AugmentConfig)."""

    rotation_deg: NonNegativeFloat = 10.0
    shift: NonNegativeFloat = 1.0
    scale_low: PositiveFloat = 0.95
    scale_high: PositiveFloat = 1.05
    pc2_shift: NonNegativeFloat = 0.3
    jitter_sigma: NonNegativeFloat = 0.01
    jitter_clip: NonNegativeFloat = 0.0

    @model_validator(mode="after")
    def _check(self) -> "AugmentSchema":
        if self.scale_low > self.scale_high:
            raise problem("scale_low", f"must not exceed scale_high ({self.scale_low} > {self.scale_high})")
        return self


# Training draws num_points per cloud, repeating points of a smaller cloud so that batches stack: a typo such
# as 1000000000 would fill memory before the first step. The paper trains on 8192; a whole frame holds ~300k.
MAX_TRAIN_POINTS = 2 ** 20


class DataConfig(StrictModel):
    num_points: Annotated[int, Field(gt=0, le=MAX_TRAIN_POINTS)] = 8192
    eval_num_points: Optional[PositiveInt] = 8192
    eval_seed: Seed = 0
    max_depth: PositiveFloat = 35.0
    stride: PositiveInt = 4
    num_workers: NonNegativeInt = 2
    augment: Optional[AugmentSchema] = AugmentSchema()   # null: no augmentation


class RunConfig(StrictModel):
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

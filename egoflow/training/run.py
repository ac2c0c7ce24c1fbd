"""Run folders: `fit` trains into RUN_DIR (resolved config, checkpoints, CSV logs); `test` evaluates into OUT."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional, Sequence

import lightning as L
import yaml
from lightning.pytorch.plugins.io import TorchCheckpointIO

from egoflow.checkpoints import CheckpointError, load_checkpoint
from egoflow.data import PairDataModule, PairDataset
from egoflow.data.augment import AugmentConfig
from egoflow.data.dataset import SamplingConfig
from egoflow.training.config import stored_run_config
from egoflow.training.module import EgoFlowModule


@dataclass
class TrainerOptions:
    """The engineering side (Lightning Trainer flags); never part of the science config."""

    accelerator: str = "auto"
    devices: Any = "auto"
    strategy: str = "auto"
    num_nodes: int = 1
    extra: dict = field(default_factory=dict)   # any other Trainer keyword (tests use limit_val_batches, ...)


def sampling_configs(config: dict) -> tuple[SamplingConfig, SamplingConfig]:
    data, train = config["data"], config["train"]
    # The paper omits non-rigid augmentation (scaling) for the decomposed model in every mode: its
    # ego-motion must stay a rigid motion; total-flow models keep HPLFlowNet's scaling.
    decomposed = config["model"]["variant"] == "decomposed"
    augment = AugmentConfig(**data["augment"]) if data["augment"] is not None else None
    max_depth = float(data["max_depth"])
    train_cfg = SamplingConfig(num_points=data["num_points"], stride=int(data["stride"]), augment=augment,
                               keep_rigid=decomposed, max_depth=max_depth, seed=int(train["seed"]))
    eval_cfg = SamplingConfig(num_points=data["eval_num_points"], max_depth=max_depth,
                              seed=int(data["eval_seed"]))
    return train_cfg, eval_cfg


def fit(config: dict, train: Sequence[Path], val: Sequence[Path], out_dir: Path, trainer: TrainerOptions,
        resume: Optional[Path] = None, init: Optional[Path] = None, trust_checkpoint: bool = False) -> Path:
    """Train; returns the path of the best checkpoint (the last one without validation data).

    ``trust_checkpoint`` lets ``resume`` / ``init`` unpickle arbitrary objects (see :func:`load_checkpoint`)."""
    from lightning.pytorch.callbacks import LearningRateMonitor, ModelCheckpoint, RichProgressBar

    t = config["train"]
    L.seed_everything(int(t["seed"]), workers=True, verbose=False)

    train_sampling, eval_sampling = sampling_configs(config)
    eval_bs = 1  # the published protocol keeps every point of a cloud with fewer than num_points
    datamodule = PairDataModule(train=train, val=val, train_sampling=train_sampling, eval_sampling=eval_sampling,
                                batch_size=int(t["batch_size"]), eval_batch_size=eval_bs,
                                num_workers=int(config["data"]["num_workers"]))
    module = EgoFlowModule(config)
    if init is not None:
        load_weights(module, init, trust=trust_checkpoint)
    if resume is not None:  # refused here, before the run folder is touched (Lightning then reads it again)
        load_checkpoint(resume, trust=trust_checkpoint)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "config.yaml").write_text(yaml.safe_dump(config, sort_keys=False))

    checkpoints = out_dir / "checkpoints"
    callbacks = [LearningRateMonitor(logging_interval="epoch")]
    best = ModelCheckpoint(dirpath=checkpoints, filename="best-{epoch:03d}-{step:06d}", monitor="val/EPE3D",
                           mode="min", save_last=True, save_top_k=1) if val else \
        ModelCheckpoint(dirpath=checkpoints, filename="epoch-{epoch:03d}-{step:06d}", save_top_k=1, every_n_epochs=1,
                        save_last=True)  # the newest epoch and last.ckpt after every epoch: --resume has a point
    callbacks.append(best)
    extra = dict(trainer.extra)
    if not val:  # nothing to validate on: Lightning must not ask the datamodule for a val loader
        extra.update(limit_val_batches=0, num_sanity_val_steps=0)
    if extra.get("enable_progress_bar", True):
        callbacks.append(RichProgressBar())
    pl_trainer = L.Trainer(
        accelerator=trainer.accelerator, devices=trainer.devices, strategy=trainer.strategy,
        num_nodes=trainer.num_nodes, precision=t["precision"], max_epochs=int(t["epochs"]),
        max_steps=int(t["max_steps"]), gradient_clip_val=t["gradient_clip"],
        check_val_every_n_epoch=int(t["val_every_epochs"]), log_every_n_steps=int(t["log_every_steps"]),
        logger=_loggers(out_dir), callbacks=callbacks, default_root_dir=out_dir,
        plugins=[_SafeCheckpointIO(trust_checkpoint)], **extra)
    pl_trainer.fit(module, datamodule=datamodule, ckpt_path=str(resume) if resume else None)
    return Path(best.best_model_path or best.last_model_path or checkpoints / "last.ckpt")


def _loggers(out_dir: Path) -> list:
    from lightning.pytorch.loggers import CSVLogger

    loggers = [CSVLogger(out_dir, name="logs", version="")]
    try:
        from lightning.pytorch.loggers import TensorBoardLogger

        import tensorboard  # noqa: F401  (optional: only when installed)
        loggers.append(TensorBoardLogger(out_dir, name="tensorboard", version=""))
    except ImportError:
        pass
    return loggers


class _SafeCheckpointIO(TorchCheckpointIO):
    """Lightning's own checkpoint reader (``--resume``) routed through :func:`load_checkpoint`."""

    def __init__(self, trust: bool):
        super().__init__()
        self.trust = trust

    def load_checkpoint(self, path, map_location=None, weights_only=None) -> dict:
        return load_checkpoint(path, map_location=map_location or "cpu", trust=self.trust)


def load_weights(module: EgoFlowModule, path: Path, trust: bool = False) -> None:
    """``--init``: weights only, from one of our checkpoints or an imported published one."""
    ckpt = load_checkpoint(path, trust=trust)
    if "state_dict" not in ckpt:
        raise CheckpointError(f"{path}: not an egoflow checkpoint (no state_dict)")
    state = ckpt["state_dict"]
    if not any(k.startswith("model.") for k in state):
        state = {f"model.{k}": v for k, v in state.items()}
    result = module.load_state_dict(state, strict=False)
    problems = [f"missing {k}" for k in result.missing_keys] + [f"unexpected {k}" for k in result.unexpected_keys]
    if problems:
        raise CheckpointError(f"{path}: weights do not fit this model: " + "; ".join(problems[:8])
                         + (f" (+{len(problems) - 8} more)" if len(problems) > 8 else ""))


def load_module(path: Path, map_location: str = "cpu", trust: bool = False) -> EgoFlowModule:
    """A trained module from one of our checkpoints, in eval mode."""
    return trained_module(load_checkpoint(path, map_location=map_location, trust=trust), path, map_location)


def trained_module(ckpt: dict, path: str | Path, map_location: str = "cpu") -> EgoFlowModule:
    """The module of an already read training checkpoint ``path``, in eval mode on ``map_location``."""
    config = (ckpt.get("hyper_parameters") or {}).get("config")
    if config is None:
        raise CheckpointError(f"{path}: not an egoflow training checkpoint (no config in hyper_parameters)")
    module = EgoFlowModule(stored_run_config(config, f"{path}: stored config"))
    module.load_state_dict(ckpt["state_dict"])
    return module.eval().to(map_location)


def eval_dataset(paths: Sequence[Path], num_points: Optional[int], max_depth: float = 35.0, seed: int = 0,
                 limit: Optional[int] = None) -> PairDataset:
    ds = PairDataset(paths, SamplingConfig(num_points=num_points, max_depth=max_depth, seed=seed), train=False)
    if limit is not None:
        ds.index = ds.index[:limit]
    return ds


"""Run folders: `fit` trains into RUN_DIR (resolved config, checkpoints, CSV logs); `test` evaluates into OUT."""

from __future__ import annotations

import csv
import hashlib
import os
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Optional, Sequence

import lightning as L
import torch
import yaml
from lightning.pytorch.loggers import CSVLogger
from lightning.pytorch.loggers.csv_logs import ExperimentWriter
from lightning.pytorch.loggers.logger import rank_zero_experiment
from lightning.pytorch.plugins.io import TorchCheckpointIO

from egoflow.base.errors import EgoflowError
from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.io.files import write_atomic
from egoflow.pretrained import catalogue
from egoflow.checkpoint_io import CheckpointError, check_weights_fit, load_checkpoint, save_checkpoint
from egoflow.data.datamodule import PairDataModule
from egoflow.data.dataset import PairDataset, SamplingConfig, UnlabelledDataError, evaluation_sampling
from egoflow.precision import accelerator_device_type, check_precision
from egoflow.training.config import run_settings, stored_run_config
from egoflow.training.module import EgoFlowModule
from egoflow.training.run_folder import RunFolder


@dataclass
class TrainerOptions:
    """The engineering side (Lightning Trainer flags); never part of the science config."""

    accelerator: str = "auto"
    devices: Any = "auto"
    strategy: str = "auto"
    num_nodes: int = 1
    extra: dict = field(default_factory=dict)   # any other Trainer keyword (tests use limit_val_batches, ...)


def sampling_configs(config: dict) -> tuple[SamplingConfig, SamplingConfig]:
    run = run_settings(config)
    data = run.data
    # The paper omits non-rigid augmentation (scaling) for the decomposed model in every mode: its
    # ego-motion must stay a rigid motion; total-flow models keep HPLFlowNet's scaling.
    decomposed = run.model["variant"] == "decomposed"
    train_cfg = SamplingConfig(num_points=data.num_points, max_depth=data.max_depth, stride=data.stride,
                               augment=data.augment, keep_rigid=decomposed, seed=run.train.seed)
    return train_cfg, evaluation_sampling(data.eval_num_points, data.max_depth, data.eval_seed)


def fit(config: dict, train: Sequence[Path], val: Sequence[Path], out_dir: Path, trainer: TrainerOptions,
        resume: Optional[Path] = None, init: Optional[Path] = None, trust_checkpoint: bool = False,
        overwrite: bool = False, notice: Optional[Callable[[str], None]] = None, resumable: bool = True) -> Path:
    """Train; returns the path of the best checkpoint (the last one without validation data).

    Everything that can be checked is checked before ``out_dir`` is touched: the folder itself (a run
    there is replaced only with ``overwrite``, continued only with ``resume``; see
    :mod:`egoflow.training.run_folder`), the data, ``init`` / ``resume`` and the Trainer flags. A run
    that trains no step is an error. ``trust_checkpoint`` lets ``resume`` / ``init`` unpickle arbitrary
    objects (see :func:`load_checkpoint`). ``notice(line)`` is told of what the run leaves alone but a
    user should know about (set-aside folders of runs that were killed). ``resumable``: whether the command
    offers ``--resume``, so that a refusal names only the options it has."""
    from lightning.pytorch.callbacks import LearningRateMonitor, ModelCheckpoint, RichProgressBar

    run = run_settings(config)  # (record_init below writes train.init into the stored form only)
    t = run.train
    check_precision(t.precision, accelerator_device_type(trainer.accelerator))
    # DDP starts the other ranks by running this command again: only the first process owns the folder
    folder = RunFolder(out_dir, resume=resume, overwrite=overwrite, resumable=resumable) if _launching_process() \
        else None
    if folder is not None:
        folder.check()
        for stale in folder.stale if notice is not None else ():
            notice(f"{stale}: left by an earlier run that was killed while replacing its run (its old "
                   "entries); kept: delete it once you do not need it")
    L.seed_everything(t.seed, workers=True, verbose=False)

    train_sampling, eval_sampling = sampling_configs(config)
    eval_bs = 1  # the published protocol keeps every point of a cloud with fewer than num_points
    datamodule = PairDataModule(train=train, val=val, train_sampling=train_sampling, eval_sampling=eval_sampling,
                                batch_size=t.batch_size, eval_batch_size=eval_bs,
                                num_workers=run.data.num_workers)
    datamodule.setup("fit")  # opens every file now, so a bad one is named before anything is written
    resumed = load_checkpoint(resume, trust=trust_checkpoint) if resume is not None else None
    if resumed is not None:  # a resumed run's weights are its own; it keeps the record of where they started
        init = None
        carry_init_record(config, resumed)
    else:
        init = record_init(config, init)
    module = EgoFlowModule(config)
    if module.weights.supervised:
        refuse_unlabelled(datamodule.datasets["train"], t.mode)
    start_step = 0
    if init is not None:
        load_weights(module, init, trust=trust_checkpoint)
    if resumed is not None:  # refused here, before the run folder is touched (Lightning then reads it again)
        start_step = check_resumable(module, resumed, resume, t.max_steps)

    checkpoints = out_dir / "checkpoints"
    callbacks = [LearningRateMonitor(logging_interval="epoch")]
    # unlabelled validation pairs log the self-supervised losses only (EgoFlowModule.validation_step)
    monitor = "val/EPE3D" if val and any_labelled(datamodule.datasets["val"]) else "val/loss_total"
    # RunFolder leaves only this run's files in checkpoints/, so a name there is overwritten, never versioned
    # (last-v1.ckpt beside last.ckpt, as Lightning does when it resumes a run folder that was moved or copied)
    if val:
        best = ModelCheckpoint(dirpath=checkpoints, filename="best-{epoch:03d}-{step:06d}", monitor=monitor,
                               mode="min", save_top_k=1, enable_version_counter=False)
        # A monitored checkpoint writes its last.ckpt only when the monitored value improves, so a run whose
        # validation stopped improving would resume from its best step: the latest state has its own.
        latest = ModelCheckpoint(dirpath=checkpoints, filename="last", every_n_epochs=1, save_on_train_epoch_end=True,
                                 enable_version_counter=False)
        callbacks += [best, latest]
    else:
        best = ModelCheckpoint(dirpath=checkpoints, filename="{epoch:03d}-{step:06d}", save_top_k=1,
                               every_n_epochs=1, save_last=True, enable_version_counter=False)
        callbacks.append(best)  # after every epoch: --resume has a point
    extra = dict(trainer.extra)
    if not val:  # nothing to validate on: Lightning must not ask the datamodule for a val loader
        extra.update(limit_val_batches=0, num_sanity_val_steps=0)
    if extra.get("enable_progress_bar", True):
        callbacks.append(RichProgressBar())
    pl_trainer = _trainer(
        trainer, precision=t.precision, max_epochs=t.epochs, max_steps=t.max_steps,
        gradient_clip_val=t.gradient_clip, check_val_every_n_epoch=t.val_every_epochs,
        log_every_n_steps=t.log_every_steps,
        logger=_loggers(out_dir), callbacks=callbacks, default_root_dir=out_dir,
        plugins=[_SafeCheckpointIO(trust_checkpoint)], **extra)
    refuse_no_batches(datamodule.datasets["train"], train, train_sampling.stride, t.batch_size,
                      pl_trainer.world_size)

    with folder if folder is not None else nullcontext():
        if folder is not None:
            write_atomic(out_dir / "config.yaml", yaml.safe_dump(config, sort_keys=False).encode())
        try:
            pl_trainer.fit(module, datamodule=datamodule, ckpt_path=str(resume) if resume else None)
        except SystemExit:
            if pl_trainer.interrupted:  # Lightning ends a Ctrl-C with sys.exit(1) after its own shutdown
                raise KeyboardInterrupt from None
            raise
        if pl_trainer.global_step <= start_step:
            raise TrainingError(f"{out_dir}: no training step ran (stopped at step {pl_trainer.global_step}"
                                + (f", --max-minutes {extra['max_time'].total_seconds() / 60:g} ran out"
                                   if "max_time" in extra else "") + "); nothing was saved")
        last = checkpoints / "last.ckpt"
        if pl_trainer.global_step > _saved_step(last):
            # stopped between two validations (--max-minutes, --max-steps): the last steps are kept as well
            pl_trainer.save_checkpoint(last)
        path = Path(best.best_model_path or best.last_model_path or last)
        if not path.is_file():
            raise TrainingError(f"{out_dir}: training ended without saving a checkpoint ({path} is missing)")
    return path


def _saved_step(path: Path) -> int:
    """The optimiser step a checkpoint of this run was saved at (-1 if there is none)."""
    if not path.is_file():
        return -1
    return int(torch.load(path, map_location="cpu", weights_only=True, mmap=True).get("global_step", -1))


class TrainingError(EgoflowError, RuntimeError):
    """A run that ended without anything to show for it (no step trained, no checkpoint saved)."""


def _launching_process() -> bool:
    """True in the process the user started (not in a DDP rank Lightning or a launcher started)."""
    from lightning.fabric.utilities.rank_zero import _get_rank

    return (_get_rank() or 0) == 0 and os.environ.get("NODE_RANK", "0") == "0"


def _trainer(options: TrainerOptions, **kwargs) -> L.Trainer:
    """The Trainer of ``options``; a flag Lightning refuses (an unknown strategy, more devices than the
    machine has, a GPU that is not there) is one line naming the flags."""
    from lightning.fabric.utilities.exceptions import MisconfigurationException

    try:
        return L.Trainer(accelerator=options.accelerator, devices=options.devices, strategy=options.strategy,
                         num_nodes=options.num_nodes, **kwargs)
    except (MisconfigurationException, ValueError) as exc:  # Lightning's two kinds for a refused flag
        flags = f"--accelerator {options.accelerator} --devices {options.devices} --strategy {options.strategy}"
        raise TrainingError(f"{flags}: {' '.join(str(exc).split())}") from None


def refuse_unlabelled(dataset: PairDataset, mode: str) -> None:
    """A supervised mode needs flow in every training pair: name the first file whose pairs lack it."""
    missing: dict[int, list[str]] = {}
    for store_i, pair_id in dataset.index:
        if not dataset.stores[store_i].has_flow(pair_id):
            missing.setdefault(store_i, []).append(pair_id)
    for store_i, ids in missing.items():
        shown = ", ".join(ids[:5]) + (f" and {len(ids) - 5} more" if len(ids) > 5 else "")
        raise UnlabelledDataError(f"{dataset.stores[store_i].path}: mode {mode!r} needs ground-truth flow, but "
                                  f"{len(ids)} pair(s) have none ({shown}): train unlabelled data with --mode self")


def any_labelled(dataset: PairDataset) -> bool:
    return any(dataset.stores[store_i].has_flow(pair_id) for store_i, pair_id in dataset.index)


def refuse_no_batches(dataset: PairDataset, paths: Sequence[Path], stride: int, batch_size: int,
                      world_size: int) -> None:
    """Training drops an incomplete last batch: a set smaller than one batch (per device) trains nothing."""
    per_device = -(-len(dataset) // world_size)  # the distributed sampler pads every rank to this
    if per_device >= batch_size:
        return
    pairs = sum(len(store) for store in dataset.stores)
    kept = f"{len(dataset)} with --stride {stride}" if stride > 1 else f"{len(dataset)}"
    devices = f" on each of {world_size} devices" if world_size > 1 else ""
    raise DataFormatError(", ".join(map(str, paths)), f"{pairs} pair(s), {kept} to train on: fewer than one "
                          f"batch of {batch_size}{devices}, so no training batch (lower --stride or --batch-size)")


def check_resumable(module: EgoFlowModule, ckpt: dict, path: Path, max_steps: int) -> int:
    """Refuse a ``--resume`` checkpoint Lightning could not continue with this model; its step."""
    if "state_dict" not in ckpt or "loops" not in ckpt:
        raise CheckpointError(f"{path}: not a checkpoint of `egoflow fit` (no trainer state to resume; "
                              "--init loads weights only)")
    check_weights_fit(module, ckpt["state_dict"], path, "the model of this run (--model / --config)")
    step = int(ckpt.get("global_step", 0))
    if max_steps != -1 and step >= max_steps:
        raise CheckpointError(f"{path}: already at step {step}, so --max-steps {max_steps} leaves nothing to "
                              "train (raise --max-steps)")
    return step


def _loggers(out_dir: Path) -> list:
    loggers = [_ContinuedCSVLogger(out_dir, name="logs", version="")]
    try:
        from lightning.pytorch.loggers import TensorBoardLogger

        import tensorboard  # noqa: F401  (optional: only when installed)
        loggers.append(TensorBoardLogger(out_dir, name="tensorboard", version=""))
    except ImportError:
        pass
    return loggers


class _ContinuedWriter(ExperimentWriter):
    """Lightning's writer deletes an existing metrics.csv; a resumed run continues it instead (RunFolder
    has made sure that a metrics.csv in the run folder is this run's)."""

    def _check_log_dir_exists(self) -> None:
        if os.path.isfile(self.metrics_file_path):
            with open(self.metrics_file_path, newline="") as file:
                # the columns already there, so that appended rows keep them
                self.metrics_keys = sorted(next(csv.reader(file), []))


class _ContinuedCSVLogger(CSVLogger):
    @property
    @rank_zero_experiment
    def experiment(self) -> ExperimentWriter:
        if self._experiment is None:
            self._fs.makedirs(self.root_dir, exist_ok=True)
            self._experiment = _ContinuedWriter(log_dir=self.log_dir)
        return self._experiment


class _SafeCheckpointIO(TorchCheckpointIO):
    """Lightning's own checkpoint reader (``--resume``) routed through :func:`load_checkpoint`, and its
    writer through :func:`save_checkpoint` (Lightning's own writes via a temporary file that fsspec puts in
    the system's temporary folder: on another file system it is copied over ``last.ckpt`` in place)."""

    def __init__(self, trust: bool):
        super().__init__()
        self.trust = trust

    def load_checkpoint(self, path, map_location=None, weights_only=None) -> dict:
        return load_checkpoint(path, map_location=map_location or "cpu", trust=self.trust)

    def save_checkpoint(self, checkpoint: dict, path, storage_options=None) -> None:
        if storage_options is not None:
            return super().save_checkpoint(checkpoint, path, storage_options)  # (which refuses them)
        save_checkpoint(checkpoint, path)


def record_init(config: dict, init: Optional[str | Path]) -> Optional[str | Path]:
    """The checkpoint a new run starts from: ``init`` (``fit --init``) or else the config's ``train.init``.
    Writes it and its SHA-256 into ``config["train"]``; a digest the config names must be the file's."""
    t = config["train"]
    if init is None:
        init = t["init"]
    elif str(init) != t["init"]:
        t["init_sha256"] = None  # the config's digest, if any, is of the checkpoint it named
    if init is None:
        return None
    path = catalogue.resolve(init)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file (train.init)")
    digest = file_sha256(path)
    if t["init_sha256"] is not None and t["init_sha256"] != digest:
        raise CheckpointError(f"{path}: its SHA-256 is {digest}, not the {t['init_sha256']} that "
                              "train.init_sha256 of the config names")
    t["init"], t["init_sha256"] = str(init), digest
    return init


def carry_init_record(config: dict, resumed: dict) -> None:
    """On ``--resume``: the record of the run's first start, from its checkpoint's stored config."""
    stored = ((resumed.get("hyper_parameters") or {}).get("config") or {}).get("train") or {}
    if "init" in stored:  # (checkpoints written before the record have no such key)
        config["train"]["init"], config["train"]["init_sha256"] = stored["init"], stored.get("init_sha256")


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as file:
        for block in iter(lambda: file.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def load_weights(module: EgoFlowModule, path: Path, trust: bool = False) -> None:
    """``--init``: weights only, from one of our checkpoints or an imported published one."""
    ckpt = load_checkpoint(path, trust=trust)
    if "state_dict" not in ckpt:
        raise CheckpointError(f"{path}: not an egoflow checkpoint (no state_dict)")
    state = ckpt["state_dict"]
    if not any(k.startswith("model.") for k in state):
        state = {f"model.{k}": v for k, v in state.items()}
    check_weights_fit(module, state, path, "this model")
    module.load_state_dict(state)


def load_module(path: Path, map_location: str = "cpu", trust: bool = False) -> EgoFlowModule:
    """A trained module from one of our checkpoints, in eval mode."""
    return trained_module(load_checkpoint(path, map_location=map_location, trust=trust), path, map_location)


def trained_module(ckpt: dict, path: str | Path, map_location: str = "cpu") -> EgoFlowModule:
    """The module of an already read training checkpoint ``path``, in eval mode on ``map_location``."""
    config = (ckpt.get("hyper_parameters") or {}).get("config")
    if config is None:
        raise CheckpointError(f"{path}: not an egoflow training checkpoint (no config in hyper_parameters)")
    module = EgoFlowModule(stored_run_config(config, f"{path}: stored config"))
    if not isinstance(ckpt.get("state_dict"), dict):
        raise CheckpointError(f"{path}: not an egoflow training checkpoint (no state_dict)")
    check_weights_fit(module, ckpt["state_dict"], path, "the model its stored config describes")
    module.load_state_dict(ckpt["state_dict"])
    return module.eval().to(map_location)

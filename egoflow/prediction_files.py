"""Prediction files: one pair's flow as .npz, .ply or .h5, and many pairs' as the .h5 of ``egoflow test``.

``egoflow predict`` writes every kind, ``egoflow test --save-predictions`` the .h5; each file is written
under a temporary name and renamed, so a failed run leaves no partial file.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Iterable, Optional

import numpy as np

SUFFIXES = (".npz", ".ply", ".h5")


def write_predictions(result, path: Path) -> None:
    """The kept predictions of an :class:`~egoflow.evaluation.harness.EvaluationResult` as an .h5 file:
    ``/pairs/<id>/{pc1, flow_pred[, pose_pred]}`` (the evaluated points, HPL frame), written atomically."""
    write_prediction_pairs(result.name, ((pair_id, p.pc1, p.flow, p.pose) for pair_id, p in result.predictions.items()),
                           path)


def write_prediction_pairs(name: str, pairs: Iterable[tuple[str, np.ndarray, np.ndarray, Optional[np.ndarray]]],
                           path: Path, frame: str = "hpl") -> None:
    """The predictions file of ``egoflow test --save-predictions`` (and ``egoflow predict``) from
    (pair_id, pc1, flow, pose or None) tuples; ``frame`` names the axes they are given in."""
    import h5py

    partial = path.with_suffix(path.suffix + ".partial")
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        with h5py.File(partial, "w") as f:
            f.attrs["egoflow_predictions"] = name
            f.attrs["frame"] = frame
            for pair_id, pc1, flow, pose in pairs:
                group = f.create_group(f"pairs/{pair_id}")
                group.create_dataset("pc1", data=pc1.astype(np.float32), compression="gzip", shuffle=True)
                group.create_dataset("flow_pred", data=flow.astype(np.float32), compression="gzip", shuffle=True)
                if pose is not None:
                    group.create_dataset("pose_pred", data=pose)
    except BaseException:
        partial.unlink(missing_ok=True)  # an interrupted or failed run leaves no partial file
        raise
    partial.replace(path)


def write_prediction(out: Path, cloud: np.ndarray, result, *, name: str, pair_id: str) -> None:
    """One pair's prediction as .npz, .ply or .h5 (chosen by the suffix), written atomically."""
    suffix = out.suffix.lower()
    out.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".h5":
        write_prediction_pairs(name, [(pair_id, cloud, result.flow, result.pose if result.decomposed else None)],
                               out, frame=result.frame)
    elif suffix == ".ply":
        from egoflow.data_prep.io.point_files import write_ply

        properties = {f"{kind}_{axis}": values[:, i] for kind, values in
                      (("flow", result.flow), ("ego_flow", result.ego_flow), ("nonrigid_flow", result.nonrigid_flow))
                      for i, axis in enumerate("xyz")}
        write_ply(out, cloud, properties, colours=magnitude_colours(result.flow))
    else:
        from egoflow.data_prep.io.files import write_atomic

        buffer = io.BytesIO()
        np.savez(buffer, flow=result.flow, ego_flow=result.ego_flow, nonrigid_flow=result.nonrigid_flow,
                 pose=result.pose, iters=result.iters, indices=result.indices, frame=result.frame,
                 decomposed=result.decomposed)
        write_atomic(out, buffer.getvalue())


def magnitude_colours(flow: np.ndarray) -> np.ndarray:
    """uint8 RGB per point: viridis of |flow| scaled to its 99th percentile (a few fast outliers do
    not wash out the rest)."""
    from matplotlib import colormaps

    speed = np.linalg.norm(flow, axis=1)
    top = float(np.percentile(speed, 99)) or 1.0
    return (colormaps["viridis"](np.clip(speed / top, 0.0, 1.0))[:, :3] * 255).round().astype(np.uint8)

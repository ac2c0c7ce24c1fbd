"""`egoflow view`: one interactive page per pair, a self-contained HTML file (plotly, its script inlined:
it opens without a network).

Each page draws pc1, pc2 and pc1 + predicted flow in 3D with the renders' colours (pc1 blue; pc1 +
predicted flow green where Acc3D relax holds, red where it fails; pc1 + true flow on demand), beside the
pair's metrics and the predicted and true ego-motion. The pairs are evaluated as `egoflow test` evaluates
them (the same sampling, seed and metrics), so a page shows the numbers of that pair's row of
``per_pair.csv``.
"""

from __future__ import annotations

import html
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np
import torch

from egoflow.data_prep.io.files import write_atomic
from egoflow import metrics
from egoflow.geometry import matrix_to_euler
from egoflow.metric_labels import METRIC_LABELS
from egoflow.evaluation.harness import Prediction, evaluate, robust_limits
from egoflow.evaluation.loading import eval_dataset, load_network
from egoflow.evaluation.predictors import baseline_predictor, network_predictor
from egoflow.data.config import evaluation_max_depth

# matplotlib's tab colours, as in the renders
BLUE, GREEN, RED, GREY, PURPLE = "#1f77b4", "#2ca02c", "#d62728", "#7f7f7f", "#9467bd"


@dataclass
class ViewOptions:
    data: Path
    out: Path
    points: Optional[int]               # per cloud, as `egoflow test` samples them; None: every point
    seed: int                           # of the sampling; the depth cut is `egoflow test`'s
    pairs: int = 2                      # the first pairs of the file
    device: str = "cpu"
    iters: Optional[int] = None         # K; None: the model's own
    trust_checkpoint: bool = False


def write_views(opts: ViewOptions, checkpoint: Optional[str | Path] = None,
                baseline: Optional[str] = None) -> list[Path]:
    """Evaluate the first ``opts.pairs`` pairs and write ``view_<pair_id>.html`` for each; return the pages."""
    if baseline is not None:
        name, predictor, source = baseline, baseline_predictor(baseline, opts.seed), f"baseline {baseline}"
        max_depth = evaluation_max_depth(None)
    else:
        loaded = load_network(checkpoint, map_location=opts.device, trust=opts.trust_checkpoint)
        max_depth = evaluation_max_depth(loaded.stored, f"{checkpoint}: stored config")
        k = opts.iters if opts.iters is not None else loaded.iters_eval
        name = f"K={k}" if loaded.decomposed else "total"
        predictor, source = network_predictor(loaded, opts.iters), f"{checkpoint} ({name})"
    dataset = eval_dataset([opts.data], opts.points, max_depth, seed=opts.seed, limit=opts.pairs)
    result = evaluate(name, predictor, dataset, device=opts.device, total=len(dataset), keep=None)
    sampling = "every point" if opts.points is None else f"{opts.points} points per cloud"
    protocol = f"{opts.data}, {sampling}, seed {opts.seed}, depth below {max_depth:g} m"
    pages = []
    opts.out.mkdir(parents=True, exist_ok=True)
    for row in result.per_pair:
        path = opts.out / f"view_{row['pair_id']}.html"
        write_atomic(path, pair_page(result.predictions[row["pair_id"]], row, source, protocol).encode())
        pages.append(path)
    return pages


def _shown(points: np.ndarray) -> dict:
    """Plot axes: x right, z forward, y up (HPL frame: x left, y up, z forward), so the first camera
    looks along the second axis with the third one up."""
    return {"x": -points[:, 0], "y": points[:, 2], "z": points[:, 1]}


def _pose_rows(pose: Optional[np.ndarray]) -> list[str]:
    if pose is None:
        return ["-"] * 6
    euler = np.degrees(matrix_to_euler(torch.from_numpy(np.asarray(pose)[:3, :3])).numpy())
    return [f"{v:+.3f}" for v in (*euler, *np.asarray(pose)[:3, 3])]


def _tables(p: Prediction, row: dict) -> str:
    cells = "".join(f"<tr><th>{html.escape(label)}</th><td>{row[key]:.4f}</td></tr>"
                    for key, label in METRIC_LABELS.items() if key in row)
    names = ("rotation x [deg]", "rotation y [deg]", "rotation z [deg]", "translation x [m]", "translation y [m]",
             "translation z [m]")
    if p.pose is None:
        ego = "<p>This method predicts no ego-motion (a total-flow model, or a baseline of flow alone).</p>"
    else:
        predicted, true = _pose_rows(p.pose), _pose_rows(p.pose_gt)
        ego = ("<table><tr><th>ego-motion (sxyz Euler, HPL frame)</th><th>predicted</th><th>true</th></tr>"
               + "".join(f"<tr><th>{n}</th><td>{a}</td><td>{b}</td></tr>" for n, a, b in zip(names, predicted, true))
               + "</table>")
    return f"<table><tr><th>metric</th><th>this pair</th></tr>{cells}</table>{ego}"


def pair_page(p: Prediction, row: dict, source: str, protocol: str) -> str:
    """The HTML page of one evaluated pair (``p`` with its pc2, ``row`` its metrics)."""
    import plotly.graph_objects as go

    good = metrics.accurate_relax(torch.from_numpy(p.flow), torch.from_numpy(p.flow_gt)).numpy()
    warped, target = p.pc1 + p.flow, p.pc1 + p.flow_gt
    marker = {"size": 2}
    traces = [
        go.Scatter3d(**_shown(p.pc1), name="pc1", marker={**marker, "color": BLUE}),
        go.Scatter3d(**_shown(p.pc2 if p.pc2 is not None else np.zeros((0, 3))), name="pc2",
                     marker={**marker, "color": GREY}, visible="legendonly"),
        go.Scatter3d(**_shown(warped[good]), name=f"pc1 + predicted flow, accurate ({good.mean():.1%})",
                     marker={**marker, "color": GREEN}),
        go.Scatter3d(**_shown(warped[~good]), name=f"pc1 + predicted flow, missed ({(~good).mean():.1%})",
                     marker={**marker, "color": RED}),
        go.Scatter3d(**_shown(target), name="pc1 + true flow", marker={**marker, "color": PURPLE},
                     visible="legendonly"),
    ]
    for trace in traces:
        trace.mode = "markers"
    # Framed like the renders by the bulk of the points (a far wall would shrink the scene to a dot);
    # a button frames every point.
    shown = np.concatenate([p.pc1, warped, target] + ([p.pc2] if p.pc2 is not None else []))
    xyz = np.stack(list(_shown(shown).values()), axis=1)
    frames = {}
    for label, limits in (("bulk of the points", robust_limits(xyz, share=0.9)),
                          ("every point", robust_limits(xyz, share=1.0, margin=0.02))):
        ratio = (limits[:, 1] - limits[:, 0]) / (limits[:, 1] - limits[:, 0]).max()
        frames[label] = {**{f"scene.{axis}axis.range": list(limit) for axis, limit in zip("xyz", limits.tolist())},
                         "scene.aspectmode": "manual", "scene.aspectratio": dict(zip("xyz", ratio.tolist()))}
    bulk = frames["bulk of the points"]
    axes = {f"{axis}axis": {"title": {"text": title}, "range": bulk[f"scene.{axis}axis.range"]}
            for axis, title in zip("xyz", ("x right [m]", "z forward [m]", "y up [m]"))}
    buttons = [{"label": f"frame: {label}", "method": "relayout", "args": [frame]} for label, frame in frames.items()]
    figure = go.Figure(traces, layout={
        "scene": {**axes, "aspectmode": "manual", "aspectratio": bulk["scene.aspectratio"],
                  "camera": {"eye": {"x": 0.0, "y": -1.6, "z": 0.8}, "up": {"x": 0, "y": 0, "z": 1}}},
        "updatemenus": [{"type": "buttons", "direction": "right", "buttons": buttons, "x": 0, "xanchor": "left",
                         "y": 1.0, "yanchor": "bottom"}],
        "legend": {"orientation": "h", "y": 1.08, "itemsizing": "constant"}, "height": 760, "margin": {"l": 0, "r": 0, "t": 60, "b": 0}})
    scene = figure.to_html(full_html=False, include_plotlyjs=True, div_id="scene",
                           config={"displaylogo": False, "responsive": True})
    title = f"pair {row['pair_id']}: {source}"
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>body {{ font-family: sans-serif; margin: 1em; }} table {{ border-collapse: collapse; display: inline-table;
margin: 0 2em 1em 0; vertical-align: top; }} th, td {{ padding: 2px 8px; text-align: left; }}
td {{ font-family: monospace; text-align: right; }} tr:nth-child(even) {{ background: #f2f2f2; }}</style>
</head><body>
<h2>{html.escape(title)}</h2>
<p>{html.escape(protocol)}. Drag to turn, scroll to zoom, click a legend entry to show or hide it.</p>
{_tables(p, row)}
{scene}
</body></html>
"""

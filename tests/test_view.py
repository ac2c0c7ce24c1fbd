"""`egoflow view`: one self-contained interactive page per pair, the numbers of `egoflow test`, drawn by a
real browser."""

from __future__ import annotations

import base64
import csv
import json
import re
import shutil
import subprocess

import numpy as np
import pytest
from typer.testing import CliRunner

from egoflow.cli.app import app
from egoflow.evaluation.harness import Prediction
from egoflow.evaluation.pair_view import BLUE, GREEN, RED, pair_page

runner = CliRunner()
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def _figure(page: str) -> tuple[list[dict], dict]:
    """The traces and layout handed to Plotly.newPlot in the page."""
    start = page.index("Plotly.newPlot(")
    rest = page[page.index('"scene",', start) + len('"scene",'):].lstrip()
    decoder = json.JSONDecoder()
    traces, end = decoder.raw_decode(rest)
    layout, _ = decoder.raw_decode(rest[end:].lstrip().lstrip(",").lstrip())
    return traces, layout


def _values(array) -> np.ndarray:
    """A trace's coordinates: a list, or plotly's typed-array form {"dtype", "bdata"}."""
    if isinstance(array, dict):
        return np.frombuffer(base64.b64decode(array["bdata"]), dtype=array["dtype"])
    return np.asarray(array, dtype=float)


def _prediction(rng, n=400):
    pc1 = rng.uniform([-3, -1, 2], [3, 1, 8], size=(n, 3))
    flow_gt = np.tile([0.1, 0.0, -0.3], (n, 1))
    flow = flow_gt.copy()
    flow[: n // 4] += [0.0, 1.0, 0.0]  # a quarter missed by a metre
    pose = np.eye(4)
    pose[:3, 3] = [0.1, 0.0, -0.3]
    return Prediction(pc1.astype(np.float32), flow.astype(np.float32), flow_gt.astype(np.float32), pose,
                      pc1.astype(np.float32) + flow_gt.astype(np.float32), pose)


def test_the_page_draws_the_clouds_in_the_accuracy_colours():
    p = _prediction(np.random.default_rng(0))
    page = pair_page(p, {"pair_id": "0000007", "EPE3D": 0.25, "ROE": 0.0}, "a model", "pairs.h5, 400 points")
    assert '<script src="' not in page and "<link" not in page  # plotly.js is inlined: no network
    traces, layout = _figure(page)
    by_colour = {t["marker"]["color"]: t for t in traces}
    green, red = by_colour[GREEN], by_colour[RED]
    assert len(_values(green["x"])) == 300 and len(_values(red["x"])) == 100
    warped = p.pc1 + p.flow
    np.testing.assert_allclose(_values(red["x"]), -warped[:100, 0], rtol=1e-6)  # x right = -x (HPL: x left)
    np.testing.assert_allclose(_values(red["y"]), warped[:100, 2], rtol=1e-6)   # forward
    np.testing.assert_allclose(_values(green["z"]), warped[100:, 1], rtol=1e-6)  # up
    assert len(_values(by_colour[BLUE]["x"])) == 400
    assert {t["name"] for t in traces} >= {"pc1", "pc2", "pc1 + true flow"}
    assert "0.2500" in page and "pair 0000007: a model" in page
    assert "+0.100" in page and "-0.300" in page  # the ego-motion's translation, predicted and true
    assert len(layout["updatemenus"][0]["buttons"]) == 2


def test_view_shows_the_numbers_test_reports(tmp_path, write_pairs, tiny_checkpoint):
    pairs = write_pairs(tmp_path / "pairs.h5", pairs=3, points=300)
    ckpt = tiny_checkpoint(tmp_path / "tiny.ckpt")
    viewed = runner.invoke(app, ["view", str(ckpt), "--data", str(pairs), "--pairs", "2", "--points", "128",
                                 "--out", str(tmp_path / "view")])
    assert viewed.exit_code == 0, viewed.output
    pages = sorted((tmp_path / "view").iterdir())
    assert [p.name for p in pages] == ["view_0000000.html", "view_0000001.html"]
    tested = runner.invoke(app, ["test", str(ckpt), "--data", str(pairs), "--limit", "2", "--points", "128",
                                 "--out", str(tmp_path / "test")])
    assert tested.exit_code == 0, tested.output
    rows = list(csv.DictReader((tmp_path / "test" / "per_pair.csv").open()))
    for page, row, yaw in zip(pages, rows, (2.0, 3.0)):
        text = page.read_text(encoding="utf-8")
        assert f"{float(row['EPE3D']):.4f}" in text and f"{float(row['ROE']):.4f}" in text
        assert f"+{yaw:.3f}" in text  # the pair's true yaw (rotation about y), beside the predicted one
        traces, _ = _figure(text)
        assert sum(len(_values(t["x"])) for t in traces if t["marker"]["color"] in (GREEN, RED)) == 128


def test_view_of_a_total_model_a_baseline_and_refusals(tmp_path, write_pairs, tiny_checkpoint):
    pairs = write_pairs(tmp_path / "pairs.h5", pairs=2, points=200)
    total = tiny_checkpoint(tmp_path / "total.ckpt", variant="total")
    result = runner.invoke(app, ["view", str(total), "--data", str(pairs), "--pairs", "1", "--points", "64",
                                 "--out", str(tmp_path / "t")])
    assert result.exit_code == 0, result.output
    assert "predicts no ego-motion" in (tmp_path / "t" / "view_0000000.html").read_text(encoding="utf-8")
    result = runner.invoke(app, ["view", "--baseline", "zero", "--data", str(pairs), "--points", "64",
                                 "--out", str(tmp_path / "z")])
    assert result.exit_code == 0 and len(list((tmp_path / "z").glob("view_*.html"))) == 2
    neither = runner.invoke(app, ["view", "--data", str(pairs), "--out", str(tmp_path / "n")])
    assert neither.exit_code == 2 and "either a CHECKPOINT or --baseline" in neither.output
    assert not (tmp_path / "n").exists()
    file_as_folder = runner.invoke(app, ["view", "--baseline", "zero", "--data", str(pairs), "--out", str(pairs)])
    assert file_as_folder.exit_code == 2 and "is a file, not a folder" in file_as_folder.output


@pytest.mark.slow
@pytest.mark.skipif(CHROMIUM is None, reason="needs a headless Chromium (Debian: apt-get install chromium); "
                                             ".ci/run installs it")
def test_a_headless_browser_draws_the_scene(tmp_path):
    """The page opens offline in Chromium and WebGL (SwiftShader, on the CPU) draws the points."""
    from matplotlib.image import imread

    page = tmp_path / "view.html"
    page.write_text(pair_page(_prediction(np.random.default_rng(1), 3000), {"pair_id": "0", "EPE3D": 0.25},
                              "a model", "pairs.h5"), encoding="utf-8")
    shot = tmp_path / "shot.png"
    done = subprocess.run([CHROMIUM, "--headless", "--no-sandbox", f"--user-data-dir={tmp_path / 'profile'}",
                           "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--hide-scrollbars",
                           "--proxy-server=http://127.0.0.1:9", "--window-size=1200,1100",
                           "--virtual-time-budget=20000", f"--screenshot={shot}", page.as_uri()],
                          capture_output=True, text=True, timeout=240)
    assert shot.is_file(), done.stderr[-2000:]
    image = imread(shot)[..., :3]

    def pixels(colour: str) -> int:
        rgb = np.array([int(colour[i:i + 2], 16) for i in (1, 3, 5)]) / 255
        return int((np.abs(image - rgb).max(axis=-1) < 0.12).sum())

    # Without WebGL the page shows no green or red and about 2600 blue pixels (text, buttons); the scene:
    # about 10000 green, 2500 red, 14000 blue.
    assert pixels(GREEN) > 4000 and pixels(RED) > 1000 and pixels(BLUE) > 6000, (pixels(GREEN), pixels(RED),
                                                                                 pixels(BLUE))
    assert re.search(r"Acc3D|EPE3D", page.read_text(encoding="utf-8"))

"""`egoflow import-checkpoint`: golden w8 state dicts saved in the reference's .pth.tar layout."""

from __future__ import annotations

import pytest
import torch
from typer.testing import CliRunner

from egoflow.cli.app import app
from egoflow.published_import import load_imported
from egoflow.lattice.build import build_lattice
from egoflow.models.egoflow_net import lattice_scales

pytestmark = pytest.mark.usefixtures("one_thread")
runner = CliRunner()


def _reference_checkpoint(path, g: dict, *, prefix: str = "module.", edit=None):
    sd = {prefix + k[3:]: torch.from_numpy(v) for k, v in g.items() if k.startswith("sd/")}
    if edit is not None:
        edit(sd)
    # The reference saves more than the weights next to them.
    torch.save({"epoch": 3, "state_dict": sd, "min_loss": 0.25}, path)
    return path


def _cloud(a) -> torch.Tensor:
    return torch.from_numpy(a).transpose(1, 2).contiguous()


@pytest.mark.parametrize("prefix", ["module.", ""])
def test_imported_hplflownet_reproduces_the_reference_flow(tmp_path, prefix, load_golden):
    g = load_golden("hplflownet_w8.npz")
    src = _reference_checkpoint(tmp_path / "hpl.pth.tar", g, prefix=prefix)
    out = tmp_path / "ours.ckpt"
    result = runner.invoke(app, ["import-checkpoint", str(src), str(out), "--model", "w8"])
    assert result.exit_code == 0, result.output
    assert "variant total" in result.output
    payload = torch.load(out, weights_only=True)
    assert set(payload) >= {"state_dict", "egoflow_config"}
    model = load_imported(out).eval()
    assert model.pose_net is None and model.config.variant == "total"
    pc1, pc2 = _cloud(g["pc1"]), _cloud(g["pc2"])
    pyramid = build_lattice(pc1, pc2, lattice_scales(model.config), mode="reference")
    with torch.no_grad():
        flow = model(pc1, pc2, pyramid=pyramid).flow
    ref = torch.from_numpy(g["flow"]).transpose(1, 2)
    assert (flow - ref).abs().max() <= 1e-5 * ref.abs().max()


def test_imported_paper_model_reproduces_the_first_pose_iteration(tmp_path, load_golden):
    g = load_golden("egoflow_w8_k2.npz")
    src = _reference_checkpoint(tmp_path / "ego.pth.tar", g)
    out = tmp_path / "ego.ckpt"
    result = runner.invoke(app, ["import-checkpoint", str(src), str(out), "--model", "w8", "--iters-eval", "1"])
    assert result.exit_code == 0, result.output
    model = load_imported(out).eval()
    assert model.config.variant == "decomposed" and model.config.iters_eval == 1
    pc1, pc2 = _cloud(g["pc1"]), _cloud(g["pc2"])
    pyramid = build_lattice(pc1, pc2, lattice_scales(model.config), mode="reference", num_scales=3)
    with torch.no_grad():
        translation, euler, _ = model.pose_net(pc1[0], pc2[0], pyramid)
    for ours, key in ((translation, "iter0/pose_translation"), (euler, "iter0/pose_euler")):
        ref = torch.from_numpy(g[key])
        assert (ours - ref).abs().max() <= 1e-5 * ref.abs().max(), key


def test_missing_unexpected_and_misshaped_keys_are_all_listed(tmp_path, load_golden):
    g = load_golden("hplflownet_w8.npz")

    def damage(sd):
        del sd["module.bcn2.blur_conv.1.bias"]
        sd["module.bcn9.weight"] = torch.zeros(2)
        w = sd["module.bcn3_.blur_conv.1.weight"]
        sd["module.bcn3_.blur_conv.1.weight"] = w[:-1]

    src = _reference_checkpoint(tmp_path / "bad.pth.tar", g, edit=damage)
    out = tmp_path / "never.ckpt"
    result = runner.invoke(app, ["import-checkpoint", str(src), str(out), "--model", "w8"])
    assert result.exit_code == 1
    text = " ".join(result.output.split())
    assert "bad.pth.tar" in text
    assert "1 missing: bcn2.blur_conv.1.bias" in text
    assert "1 unexpected: bcn9.weight" in text
    assert "bcn3_.blur_conv.1.weight (31, 32, 1, 1) != (32, 32, 1, 1)" in text
    assert not out.exists() and list(tmp_path.iterdir()) == [src]


def test_wrong_widths_and_wrong_variant_are_refused(tmp_path, load_golden):
    g = load_golden("hplflownet_w8.npz")
    src = _reference_checkpoint(tmp_path / "hpl.pth.tar", g)
    out = tmp_path / "x.ckpt"
    result = runner.invoke(app, ["import-checkpoint", str(src), str(out), "--model", "paper"])
    assert result.exit_code == 1 and "mis-shaped" in result.output and "conv1.0.composed_module.0.weight" in result.output
    result = runner.invoke(app, ["import-checkpoint", str(src), str(out), "--model", "w8", "--variant", "decomposed"])
    assert result.exit_code == 1 and "holds a 'total' model" in result.output
    assert not out.exists()


def test_unreadable_sources_get_one_clear_error(tmp_path):
    out = tmp_path / "x.ckpt"
    result = runner.invoke(app, ["import-checkpoint", str(tmp_path / "absent.pth.tar"), str(out)])
    assert result.exit_code == 2 and "absent.pth.tar" in result.output and "does not exist" in result.output
    junk = tmp_path / "junk.pth.tar"
    junk.write_bytes(b"not a checkpoint")
    result = runner.invoke(app, ["import-checkpoint", str(junk), str(out)])
    assert result.exit_code == 1 and "junk.pth.tar: not a readable torch checkpoint" in result.output
    torch.save({"state_dict": {"a": 1}}, junk)
    result = runner.invoke(app, ["import-checkpoint", str(junk), str(out)])
    assert result.exit_code == 1 and "expected a dict with a 'state_dict' of tensors" in result.output
    assert not out.exists()

"""Training and evaluation: every mode learns on a fixed batch, resume restores the state, reports are right."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from egoflow.cli.app import app
from egoflow.data_prep.store.reader import PairStore
from egoflow.checkpoint_io import load_checkpoint
from egoflow.data.dataset import PairDataset, collate_pairs, UnlabelledDataError
from egoflow.training.config import resolve_run_config
from egoflow.evaluation.harness import evaluate
from egoflow.training.module import DivergenceError, DivergenceGuard, EgoFlowModule, NonFiniteLossError, \
    step_decay_factor

from sampling import sampling

runner = CliRunner()
POINTS = 128


def _config(mode: str, variant: str = "decomposed", iters: int = 1) -> dict:
    return resolve_run_config(model="tiny", train={"mode": mode, "batch_size": 2, "seed": 0},
                              data={"num_points": POINTS, "eval_num_points": POINTS, "stride": 1, "num_workers": 0},
                              model_overrides={"variant": variant, "iters_train": iters, "iters_eval": iters})


@pytest.fixture(scope="module")
def pairs(tmp_path_factory, write_pairs):
    return write_pairs(tmp_path_factory.mktemp("data") / "train.h5", pairs=4, points=1500)


def _batch(path):
    ds = PairDataset([path], sampling(num_points=POINTS), train=False)
    return collate_pairs([ds[0], ds[1]])


@pytest.mark.parametrize("mode,variant", [("full", "decomposed"), ("hybrid", "decomposed"), ("self", "decomposed"),
                                          ("hybrid", "total")])
def test_each_mode_reduces_its_loss_on_a_fixed_batch(pairs, mode, variant):
    torch.manual_seed(0)
    module = EgoFlowModule(_config(mode, variant))
    batch = _batch(pairs)
    optimizer = torch.optim.Adam(module.parameters(), lr=2e-3)
    module.eval()  # no dropout: the comparison is about the optimisation, not the noise
    history = []
    for _ in range(6):
        terms = module.loss_terms(batch)
        optimizer.zero_grad()
        terms["total"].backward()
        optimizer.step()
        history.append(terms["total"].item())
    expected_terms = {"full": {"epe3d", "nonrigid", "rigid"}, "self": {"forward_backward", "nearest_neighbour"},
                      "hybrid": {"epe3d", "nonrigid", "rigid", "forward_backward", "nearest_neighbour"}}[mode]
    if variant == "total":
        expected_terms -= {"nonrigid", "rigid"}
    assert set(terms) - {"total"} == expected_terms
    assert min(history[-2:]) < history[0], history


def test_learning_rate_schedule_is_the_papers():
    assert step_decay_factor(84, 85, 35, 0.7) == 1.0
    assert step_decay_factor(85, 85, 35, 0.7) == pytest.approx(0.7)
    assert step_decay_factor(120, 85, 35, 0.7) == pytest.approx(0.49)


def test_fit_resume_and_test_from_the_cli(pairs, tmp_path):
    run = tmp_path / "run"
    common = ["fit", "--data", str(pairs), "--val", str(pairs), "--model", "tiny", "--mode", "hybrid",
              "--points", str(POINTS), "--batch-size", "2", "--workers", "0", "--stride", "1", "--iters", "1",
              "--accelerator", "cpu", "--devices", "1", "--limit-val-batches", "1", "--out", str(run)]
    result = runner.invoke(app, common + ["--max-steps", "2"])
    assert result.exit_code == 0, result.output
    assert (run / "config.yaml").is_file() and (run / "logs" / "metrics.csv").is_file()
    last = run / "checkpoints" / "last.ckpt"
    ckpt = load_checkpoint(last)  # Lightning's checkpoint needs no arbitrary unpickling
    assert ckpt["global_step"] == 2
    assert ckpt["hyper_parameters"]["config"]["train"]["mode"] == "hybrid"

    # Resuming restores weights, optimiser state and step; training then continues from there.
    result = runner.invoke(app, common + ["--max-steps", "3", "--resume", str(last)])
    assert result.exit_code == 0, result.output
    resumed = load_checkpoint(last)
    assert resumed["global_step"] == 3
    assert resumed["optimizer_states"][0]["state"][0]["step"].item() == 3

    out = tmp_path / "test"
    result = runner.invoke(app, ["test", str(last), "--data", str(pairs), "--points", "256", "--iters", "1,2",
                                 "--save-predictions", "--out", str(out)])
    assert result.exit_code == 0, result.output
    for k in ("K1", "K2"):
        metrics = json.loads((out / k / "metrics.json").read_text())["metrics"]
        assert {"EPE3D", "Acc3D_strict", "EPE2D", "ROE", "RLE"} <= set(metrics)
        assert (out / k / "per_pair.csv").read_text().count("\n") == 5  # header + 4 pairs
    assert (out / "epe3d_histogram.png").stat().st_size > 0
    import h5py

    with h5py.File(out / "K2" / "predictions.h5") as f:
        assert len(f["pairs"]) == 4 and f["pairs/0000000/flow_pred"].shape == (256, 3)
        assert f["pairs/0000000/pose_pred"].shape == (4, 4)


def test_evaluation_of_known_predictions_gives_the_known_metrics(pairs):
    """A predictor that returns the exact rigid motion misses only the perturbed points, by 0.5 m each."""
    store = PairStore(pairs)
    ds = PairDataset([pairs], sampling(num_points=None, max_depth=35.0), train=False)
    expected = []
    for pair_id in store.ids:
        rec = store[pair_id]
        target = rec.pc1 + rec.flow
        keep = (rec.pc1[:, 2] < 35) & (target[:, 2] < 35) & ((rec.pc1 @ rec.pose[:3, :3].T + rec.pose[:3, 3])[:, 2] < 35)
        rigid = rec.pc1 @ rec.pose[:3, :3].T + rec.pose[:3, 3]
        expected.append(np.linalg.norm((rigid - target)[keep], axis=1).mean())

    poses = iter(torch.from_numpy(store[pid].pose).float() for pid in store.ids)

    def rigid_predictor(pc1, pc2):
        pose = next(poses)
        return pc1 @ pose[:3, :3].T + pose[:3, 3] - pc1, pose[None]

    result = evaluate("rigid", rigid_predictor, ds, progress=False)
    assert result.means["EPE3D"] == pytest.approx(float(np.mean(expected)), rel=1e-4)
    assert result.means["ROE"] == pytest.approx(0.0, abs=0.05) and result.means["RLE"] < 1e-5


def test_bad_inputs_give_one_line_errors(pairs, tmp_path):
    result = runner.invoke(app, ["fit", "--data", str(tmp_path / "missing.h5")])
    assert result.exit_code == 2 and "missing.h5" in result.output and "does not exist" in result.output

    foreign = tmp_path / "foreign.h5"
    import h5py

    with h5py.File(foreign, "w") as f:
        f.attrs["schema"] = "something.else"
    result = runner.invoke(app, ["test", "--baseline", "zero", "--data", str(foreign)])
    assert result.exit_code != 0 and "foreign.h5" in result.output and "Traceback" not in result.output
    result = runner.invoke(app, ["test", "--baseline", "zero", "--data", str(pairs), "--iters", "1,five"])
    assert result.exit_code == 2 and "'1,five': expected integers" in " ".join(result.output.split())
    result = runner.invoke(app, ["test", str(pairs), "--data", str(pairs), "--iters", "1", "5"])
    assert result.exit_code == 2 and "unexpected extra argument" in result.output  # click options take one value

    # A checkpoint of another variant does not silently initialise a model.
    total = EgoFlowModule(_config("hybrid", "total"))
    path = tmp_path / "total.ckpt"
    torch.save({"state_dict": total.state_dict()}, path)
    result = runner.invoke(app, ["fit", "--data", str(pairs), "--model", "tiny", "--init", str(path),
                                 "--max-steps", "1", "--out", str(tmp_path / "r")])
    assert result.exit_code != 0 and "do not fit" in result.output


@pytest.mark.slow
def test_ddp_with_two_cpu_processes(pairs, tmp_path):
    """Lightning DDP over gloo with two CPU processes runs the same code."""
    run = tmp_path / "ddp"
    cmd = [sys.executable, "-m", "egoflow.cli.app", "fit", "--data", str(pairs), "--model", "tiny", "--mode", "full",
           "--points", "64", "--batch-size", "1", "--workers", "0", "--stride", "1", "--iters", "1",
           "--max-steps", "2", "--accelerator", "cpu", "--devices", "2", "--strategy", "ddp", "--out", str(run)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert load_checkpoint(run / "checkpoints" / "last.ckpt")["global_step"] == 2


def test_non_finite_loss_stops_with_the_batch_named(pairs):
    module = EgoFlowModule(_config("full"))
    with torch.no_grad():
        for p in module.model.flow_net.parameters():
            p.fill_(float("nan"))
    batch = _batch(pairs)
    with pytest.raises(NonFiniteLossError, match=r"pairs \['0000000', '0000001'\]"):
        module.training_step(batch, 7)


def test_divergence_guard_trips_on_a_runaway_loss_not_on_noise():
    rng = np.random.default_rng(0)
    noisy = DivergenceGuard(10.0)
    # A falling loss with batch-to-batch noise of a factor of ~3 never trips.
    assert all(noisy.update(float(0.5 * np.exp(-s / 100) * rng.uniform(0.5, 1.5)), s) is None for s in range(400))
    runaway = DivergenceGuard(10.0)
    losses_seen = [0.45] * 60 + [0.45 * 1.3 ** k for k in range(1, 40)]  # 0.44 -> 160 as in the divergent probes
    reasons = [runaway.update(v, s) for s, v in enumerate(losses_seen)]
    tripped = next(s for s, r in enumerate(reasons) if r)
    assert 60 < tripped < 99 and "diverged at step" in reasons[tripped] and "--lr" in reasons[tripped]
    assert DivergenceGuard(None).update(1e9, 0) is None


def test_divergence_stops_training_with_the_terms_named(pairs):
    module = EgoFlowModule(_config("full"))
    module.divergence = DivergenceGuard(10.0, warmup=1)
    batch = _batch(pairs)
    module.training_step(batch, 0)  # the lowest running mean so far: this batch's loss
    module.divergence.mean = module.divergence.lowest = 1e-6
    with pytest.raises(DivergenceError, match="diverged at step 0.*rigid="):
        module.training_step(batch, 1)


def test_gradient_norms_of_both_networks_are_logged(pairs):
    module = EgoFlowModule(_config("full"))
    logged = {}
    module.log = lambda name, value, **kw: logged.__setitem__(name, float(value))
    module.loss_terms(_batch(pairs))["total"].backward()
    module.on_before_optimizer_step(None)
    assert set(logged) == {"train/grad_norm_flow", "train/grad_norm_pose"} and min(logged.values()) > 0


def _write_unlabelled(path, pairs=2, points=600):
    from egoflow.data_prep.store.schema import PairRecord
    from egoflow.data_prep.store.writer import PairWriter

    rng = np.random.default_rng(5)
    with PairWriter(path, dataset="synthetic", split="train", created_by="test") as writer:
        for i in range(pairs):
            pc1 = rng.uniform([-5, -2, 1], [5, 2, 30], size=(points, 3)).astype(np.float32)
            pc2 = (pc1 + np.array([0.2, 0.0, -0.4])).astype(np.float32)[rng.permutation(points)]
            writer.write(PairRecord(pair_id=f"{i:07d}", pc1=pc1, flow=None, pc2=pc2, source=f"seq {i}",
                                    proj=np.array([[100.0, 0, 50, 0], [0, 100.0, 30, 0], [0, 0, 1, 0]]),
                                    image_size=(60, 100)))
    return path


def test_unlabelled_pairs_train_in_self_mode_only(tmp_path):
    path = _write_unlabelled(tmp_path / "unlabelled.h5")
    ds = PairDataset([path], sampling(num_points=POINTS), train=False)
    batch = collate_pairs([ds[0], ds[1]])
    assert not batch["has_flow"].any()
    terms = EgoFlowModule(_config("self")).loss_terms(batch)
    assert set(terms) == {"forward_backward", "nearest_neighbour", "total"} and torch.isfinite(terms["total"])
    with pytest.raises(UnlabelledDataError, match="--mode self"):
        EgoFlowModule(_config("hybrid")).loss_terms(batch)
    result = runner.invoke(app, ["test", "--baseline", "zero", "--data", str(path), "--out", str(tmp_path / "t")])
    assert result.exit_code != 0 and "no ground-truth flow" in result.output


def test_init_from_an_imported_published_checkpoint(tmp_path, load_golden):
    """`fit --init` accepts what `import-checkpoint` writes: the weights land in the LightningModule."""
    from egoflow.training.run import load_weights

    g = load_golden("egoflow_w8_k2.npz")
    src = tmp_path / "paper.pth.tar"
    torch.save({"state_dict": {"module." + k[3:]: torch.from_numpy(v) for k, v in g.items() if k.startswith("sd/")}},
               src)
    out = tmp_path / "imported.ckpt"
    result = runner.invoke(app, ["import-checkpoint", str(src), str(out), "--model", "w8"])
    assert result.exit_code == 0, result.output
    config = resolve_run_config(model="w8", train={"mode": "self"})
    module = EgoFlowModule(config)
    load_weights(module, out)
    imported = torch.load(out, weights_only=True)["state_dict"]
    ours = module.model.state_dict()
    assert imported.keys() == ours.keys()
    assert all(torch.equal(ours[k], v) for k, v in imported.items())


@pytest.mark.slow
def test_a_run_without_validation_checkpoints_every_epoch_and_resumes_after_a_kill(pairs, tmp_path):
    """Long studies are split with --resume: an interrupted run must have left its last finished epoch."""
    import time

    run = tmp_path / "killed"
    cmd = [sys.executable, "-m", "egoflow.cli.app", "fit", "--data", str(pairs), "--model", "tiny", "--mode", "full",
           "--points", "64", "--batch-size", "2", "--workers", "0", "--stride", "1", "--iters", "1",
           "--epochs", "1000", "--accelerator", "cpu", "--devices", "1", "--out", str(run)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    last = run / "checkpoints" / "last.ckpt"
    try:
        deadline = time.monotonic() + 300
        while not last.is_file() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.5)
        time.sleep(1.0)  # let the write finish before the kill
    finally:
        proc.kill()
        proc.wait()
    steps = load_checkpoint(last)["global_step"]
    assert steps >= 2 and steps % 2 == 0  # whole epochs of 2 steps (4 pairs, batch 2)
    result = runner.invoke(app, ["fit", "--data", str(pairs), "--model", "tiny", "--mode", "full", "--points", "64",
                                 "--batch-size", "2", "--workers", "0", "--stride", "1", "--iters", "1",
                                 "--max-steps", str(steps + 2), "--accelerator", "cpu", "--devices", "1",
                                 "--out", str(run), "--resume", str(last)])
    assert result.exit_code == 0, result.output
    assert load_checkpoint(last)["global_step"] == steps + 2

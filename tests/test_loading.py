"""`egoflow.evaluation.loading.load_network`: a checkpoint's network from its stored model config, no LightningModule."""

from __future__ import annotations

import subprocess
import sys

import pytest
import torch

from egoflow.checkpoint_io import CheckpointError
from egoflow.evaluation.loading import load_network, network_state
from egoflow.models.egoflow_net import EgoFlowNet


@pytest.fixture(scope="module", params=["decomposed", "total"])
def saved(request, tmp_path_factory, tiny_checkpoint):
    return tiny_checkpoint(tmp_path_factory.mktemp("ckpt") / f"{request.param}.ckpt", variant=request.param, iters=3)


def test_the_network_has_the_module_s_weights_and_predicts_as_the_module(saved):
    from egoflow.training.run import load_module

    loaded, module = load_network(saved), load_module(saved)
    assert type(loaded.network) is EgoFlowNet and not loaded.network.training
    assert loaded.model == module.config["model"] and loaded.iters_eval == 3
    assert loaded.decomposed == (module.config["model"]["variant"] == "decomposed")
    own = loaded.network.state_dict()
    assert set(own) == {k.removeprefix("model.") for k in module.state_dict()}
    for key, value in module.model.state_dict().items():
        assert torch.equal(own[key], value), key
    g = torch.Generator().manual_seed(1)
    pc1 = torch.rand(1, 256, 3, generator=g) * 4 + torch.tensor([0.0, 0.0, 3.0])
    pc2 = pc1 + 0.05
    with torch.no_grad():
        mine, theirs = loaded.network(pc1, pc2), module(pc1, pc2)
    assert torch.equal(mine.flow, theirs.flow) and torch.equal(mine.pose, theirs.pose)


def test_loading_a_network_imports_no_training_code(saved):
    code = ("import sys; from egoflow.evaluation.loading import load_network; load_network(sys.argv[1]); "
            "print(sorted(m for m in sys.modules if m.startswith('egoflow.training')))")
    done = subprocess.run([sys.executable, "-c", code, str(saved)], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"


def test_weights_that_do_not_fit_are_refused_naming_the_key(saved, tmp_path):
    payload = torch.load(saved, weights_only=True)
    extra = dict(payload, state_dict={**payload["state_dict"], "model.spare.weight": torch.zeros(2)})
    name = next(iter(payload["state_dict"]))
    missing = dict(payload, state_dict={k: v for k, v in payload["state_dict"].items() if k != name})
    misshaped = dict(payload, state_dict={**payload["state_dict"], name: torch.zeros(3, 1, 7)})
    for label, bad, words in (("extra", extra, "unexpected spare.weight"), ("missing", missing,
                              f"missing {name.removeprefix('model.')}"), ("misshaped", misshaped, "(3, 1, 7) in the file")):
        path = tmp_path / f"{label}.ckpt"
        torch.save(bad, path)
        with pytest.raises(CheckpointError, match="weights do not fit the model its stored config describes") as err:
            load_network(path)
        assert str(path) in str(err.value) and words in str(err.value)


def test_a_checkpoint_without_a_model_config_is_refused(saved, tmp_path):
    payload = torch.load(saved, weights_only=True)
    for label, bad in (("no-config", {"state_dict": payload["state_dict"]}),
                       ("no-model", {**payload, "hyper_parameters": {"config": {"train": {}}}}),
                       ("no-weights", {"hyper_parameters": payload["hyper_parameters"]})):
        path = tmp_path / f"{label}.ckpt"
        torch.save(bad, path)
        with pytest.raises(CheckpointError, match="not an egoflow"):
            load_network(path)


def test_the_module_prefix_is_dropped_and_other_keys_kept():
    assert network_state({"model.a.weight": 1, "b": 2, "modelx": 3}) == {"a.weight": 1, "b": 2, "modelx": 3}

"""Safe checkpoint loading: a checkpoint whose unpickling would run code is refused, by name, everywhere."""

from __future__ import annotations

import pytest
import torch
from typer.testing import CliRunner

from egoflow.cli.app import app
from egoflow.checkpoint_io import CheckpointError, load_checkpoint

runner = CliRunner()


class _Payload:
    """Unpickling this calls exec, which here only creates a marker file: proof that code ran."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return exec, (f"open({self.marker!r}, 'w').close()",)


@pytest.fixture
def malicious(tmp_path):
    marker = tmp_path / "code-ran"
    path = tmp_path / "downloaded.ckpt"
    torch.save({"state_dict": {"w": torch.zeros(2)}, "hyper_parameters": _Payload(marker)}, path)
    return path, marker


def test_a_checkpoint_that_would_run_code_is_refused_naming_the_file(malicious):
    path, marker = malicious
    with pytest.raises(CheckpointError) as err:
        load_checkpoint(path)
    message = str(err.value)
    assert message.startswith(f"{path}: refused") and "--trust-checkpoint" in message and "\n" not in message
    assert "exec" in message  # the offending global is named
    assert not marker.exists()


def test_trust_allows_arbitrary_unpickling(malicious):
    path, marker = malicious
    payload = load_checkpoint(path, trust=True)
    assert marker.exists()  # the refusal above is what kept the code from running
    assert torch.equal(payload["state_dict"]["w"], torch.zeros(2))


def test_tensors_and_plain_values_load_without_trust(tmp_path):
    path = tmp_path / "plain.ckpt"
    torch.save({"state_dict": {"w": torch.arange(3.0)}, "hyper_parameters": {"config": {"k": [1, 2.5, "x"]}},
                "epoch": 4}, path)
    payload = load_checkpoint(path)
    assert torch.equal(payload["state_dict"]["w"], torch.arange(3.0))
    assert payload["hyper_parameters"]["config"] == {"k": [1, 2.5, "x"]} and payload["epoch"] == 4


@pytest.mark.parametrize("content, words", [
    (None, "no such checkpoint file"), (b"", "not a readable torch checkpoint"),
    (b"plain text\n", "not a readable torch checkpoint"), ("tensor", "not a checkpoint (holds a Tensor")])
def test_missing_corrupt_and_foreign_files_give_one_line(tmp_path, content, words):
    path = tmp_path / "model.ckpt"
    if content == "tensor":
        torch.save(torch.zeros(2), path)
    elif content is not None:
        path.write_bytes(content)
    with pytest.raises(CheckpointError) as err:
        load_checkpoint(path)
    assert str(err.value).startswith(f"{path}: {words}") and "\n" not in str(err.value)


def test_a_truncated_checkpoint_is_named(tmp_path):
    good, bad = tmp_path / "good.ckpt", tmp_path / "bad.ckpt"
    torch.save({"state_dict": {"w": torch.zeros(1000)}}, good)
    bad.write_bytes(good.read_bytes()[:-300])
    with pytest.raises(CheckpointError, match=r"bad\.ckpt: not a readable torch checkpoint"):
        load_checkpoint(bad)


@pytest.mark.parametrize("command", [
    ["test", "{ckpt}", "--data", "{data}"],
    ["fit", "--data", "{data}", "--init", "{ckpt}", "--max-steps", "1"],
    ["fit", "--data", "{data}", "--resume", "{ckpt}", "--max-steps", "1"],
    ["import-checkpoint", "{ckpt}", "{out}"],
])
def test_every_command_that_reads_a_checkpoint_refuses_it(malicious, write_pairs, tmp_path, command):
    path, marker = malicious
    data = write_pairs(tmp_path / "pairs.h5", pairs=2, points=200)
    args = [a.format(ckpt=path, data=data, out=tmp_path / "out.ckpt") for a in command]
    if args[0] == "fit":
        args += ["--model", "tiny", "--mode", "self", "--points", "64", "--batch-size", "1", "--workers", "0",
                 "--accelerator", "cpu", "--devices", "1", "--out", str(tmp_path / "run")]
    result = runner.invoke(app, args)
    assert result.exit_code == 1, result.output
    last = result.output.strip().splitlines()[-1]
    assert last.startswith(f"error: {path}: refused") and "--trust-checkpoint" in last, result.output
    assert not marker.exists()

    # Trusted, the pickle runs (the file is then refused for what it holds, not for how it is pickled).
    result = runner.invoke(app, args + ["--trust-checkpoint"])
    assert marker.exists() and "refused" not in result.output

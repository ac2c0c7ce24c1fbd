"""Middlebury .flo reader/writer, crossed with OpenCV's readOpticalFlow / writeOpticalFlow."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.io.flo import read_flo, write_flo

RNG = np.random.default_rng(1)


def _flow(nan_pixels: bool = False) -> np.ndarray:
    flow = RNG.normal(scale=20.0, size=(6, 9, 2)).astype(np.float32)
    if nan_pixels:
        flow[1, 2] = np.nan
        flow[5, 8, 0] = np.nan
    return flow


@pytest.mark.parametrize("nan_pixels", [False, True])
def test_our_writer_opencv_reader(tmp_path, nan_pixels):
    flow = _flow(nan_pixels)
    path = tmp_path / "a.flo"
    write_flo(path, flow)
    np.testing.assert_array_equal(cv2.readOpticalFlow(str(path)), flow)  # NaN == NaN here


@pytest.mark.parametrize("nan_pixels", [False, True])
def test_opencv_writer_our_reader(tmp_path, nan_pixels):
    flow = _flow(nan_pixels)
    path = tmp_path / "a.flo"
    assert cv2.writeOpticalFlow(str(path), flow)
    decoded = read_flo(path)
    assert decoded.dtype == np.float32 and decoded.shape == (6, 9, 2)
    np.testing.assert_array_equal(decoded, flow)


def test_layout_from_the_definition(tmp_path):
    flow = np.zeros((2, 3, 2), np.float32)
    flow[0, 1] = (1.5, -2.0)  # row 0, column 1: u right, v down
    path = tmp_path / "a.flo"
    write_flo(path, flow)
    data = path.read_bytes()
    assert np.frombuffer(data[:4], "<f4")[0] == np.float32(202021.25)
    np.testing.assert_array_equal(np.frombuffer(data[4:12], "<i4"), [3, 2])
    np.testing.assert_array_equal(np.frombuffer(data[12:], "<f4")[:4], [0, 0, 1.5, -2.0])


def test_non_finite_only_refused_when_asked(tmp_path):
    path = tmp_path / "a.flo"
    write_flo(path, _flow(nan_pixels=True))
    assert np.isnan(read_flo(path)).sum() == 3
    with pytest.raises(DataFormatError, match="3 non-finite flow value.*index \\(1, 2, 0\\)"):
        read_flo(path, require_finite=True)


def _header(width: int, height: int) -> bytes:
    return b"PIEH" + np.array([width, height], "<i4").tobytes()


@pytest.mark.parametrize(
    "data,problem",
    [
        (b"", "truncated .flo header"),
        (b"PIEH\x09\x00", "truncated .flo header"),
        (b"HEIP" + bytes(8) + bytes(8), "bad .flo magic"),
        (_header(1, 1) + bytes(4), "truncated .flo data"),
        (_header(1, 1) + bytes(12), "trailing bytes"),
        (_header(-3, 2), "bad .flo size"),
        (_header(3, 0), "bad .flo size"),
        (_header(1 << 20, 1 << 20), "bad .flo size"),
    ],
    ids=["empty", "short header", "magic", "truncated", "trailing", "negative", "zero", "huge"],
)
def test_bad_files(tmp_path, data, problem):
    path = tmp_path / "bad.flo"
    path.write_bytes(data)
    with pytest.raises(DataFormatError, match=problem) as err:
        read_flo(path)
    assert str(err.value).startswith(f"{path}: ")


def test_missing_file_and_wrong_size(tmp_path):
    with pytest.raises(DataFormatError, match="file not found"):
        read_flo(tmp_path / "nope.flo")
    path = tmp_path / "a.flo"
    write_flo(path, _flow())
    read_flo(path, expected_shape=(6, 9))
    with pytest.raises(DataFormatError, match="expected 9x6"):
        read_flo(path, expected_shape=(9, 6))


@pytest.mark.parametrize("bad", [np.zeros((4, 4)), np.zeros((4, 4, 3)), np.zeros((0, 4, 2))])
def test_writer_refuses_wrong_shapes(tmp_path, bad):
    path = tmp_path / "a.flo"
    with pytest.raises(DataFormatError, match="flow must be"):
        write_flo(path, bad)
    assert not path.exists()

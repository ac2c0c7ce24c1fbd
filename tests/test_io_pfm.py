"""PFM reader/writer: OpenCV as the independent implementation, both byte orders, every bad input."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.io.pfm import read_pfm, write_pfm

RNG = np.random.default_rng(0)


def _image(channels: int) -> np.ndarray:
    shape = (5, 7) if channels == 1 else (5, 7, 3)
    return RNG.normal(scale=100.0, size=shape).astype(np.float32)


def _pfm_bytes(image: np.ndarray, byte_order: str, scale: bytes) -> bytes:
    """The format written out by hand from its definition: header lines, rows bottom-to-top."""
    magic = b"Pf" if image.ndim == 2 else b"PF"
    header = magic + b"\n%d %d\n" % (image.shape[1], image.shape[0]) + scale + b"\n"
    return header + np.flipud(image).astype(byte_order + "f4").tobytes()


@pytest.mark.parametrize("little_endian", [True, False])
@pytest.mark.parametrize("channels", [1, 3])
def test_our_writer_opencv_reader(tmp_path, channels, little_endian):
    image = _image(channels)
    path = tmp_path / "a.pfm"
    write_pfm(path, image, little_endian=little_endian)
    decoded = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    # OpenCV returns "PF" as BGR.
    np.testing.assert_array_equal(decoded if channels == 1 else decoded[..., ::-1], image)
    np.testing.assert_array_equal(read_pfm(path), image)


@pytest.mark.parametrize("channels", [1, 3])
def test_opencv_writer_our_reader(tmp_path, channels):
    image = _image(channels)
    path = tmp_path / "a.pfm"
    assert cv2.imwrite(str(path), image if channels == 1 else image[..., ::-1])
    decoded = read_pfm(path)
    assert decoded.dtype == np.float32 and decoded.flags.c_contiguous
    np.testing.assert_array_equal(decoded, image)


@pytest.mark.parametrize("byte_order,scale", [("<", b"-1.0"), (">", b"1.0"), ("<", b"-0.003921"), (">", b"42")])
def test_hand_encoded_both_byte_orders(tmp_path, byte_order, scale):
    image = _image(1)
    path = tmp_path / "a.pfm"
    path.write_bytes(_pfm_bytes(image, byte_order, scale))
    np.testing.assert_array_equal(read_pfm(path), image)


def test_rows_are_stored_bottom_to_top(tmp_path):
    image = np.zeros((3, 2), np.float32)
    image[0] = 1.0  # the top row
    path = tmp_path / "a.pfm"
    write_pfm(path, image)
    body = np.frombuffer(path.read_bytes()[-24:], "<f4")
    np.testing.assert_array_equal(body, [0, 0, 0, 0, 1, 1])
    assert path.read_bytes().startswith(b"Pf\n2 3\n-1.0\n")


def test_non_finite_only_refused_when_asked(tmp_path):
    image = _image(1)
    image[2, 3] = np.nan
    image[4, 0] = np.inf
    path = tmp_path / "a.pfm"
    write_pfm(path, image)
    decoded = read_pfm(path)
    assert np.isnan(decoded[2, 3]) and np.isposinf(decoded[4, 0])
    with pytest.raises(DataFormatError, match="2 non-finite"):
        read_pfm(path, require_finite=True)


def _corrupt(good: bytes) -> dict[str, tuple[bytes, str]]:
    header_end = len(b"Pf\n7 5\n-1.0\n")
    return {
        "empty": (b"", "truncated PFM header"),
        "truncated header": (good[:5], "truncated PFM header"),
        "truncated data": (good[:-4], "truncated PFM data"),
        "trailing bytes": (good + b"\0\0\0\0", "trailing bytes"),
        "bad magic": (b"P6" + good[2:], "bad PFM magic"),
        "bad size": (b"Pf\n7 x\n-1.0\n" + good[header_end:], "bad PFM header"),
        "one dimension": (b"Pf\n35\n-1.0\n" + good[header_end:], "bad PFM header"),
        "zero width": (b"Pf\n0 5\n-1.0\n", "bad PFM size"),
        "zero scale": (b"Pf\n7 5\n0.0\n" + good[header_end:], "bad PFM scale"),
        "bad scale": (b"Pf\n7 5\nabc\n" + good[header_end:], "bad PFM header"),
        "three channels claimed": (b"PF" + good[2:], "truncated PFM data"),
    }


@pytest.mark.parametrize("case", list(_corrupt(b"")))
def test_bad_files_raise_one_error_naming_the_file(tmp_path, case):
    good = _pfm_bytes(_image(1), "<", b"-1.0")
    data, problem = _corrupt(good)[case]
    path = tmp_path / "bad.pfm"
    path.write_bytes(data)
    with pytest.raises(DataFormatError, match=problem) as err:
        read_pfm(path)
    assert str(err.value).startswith(f"{path}: ")


def test_missing_file_and_wrong_size(tmp_path):
    with pytest.raises(DataFormatError, match="file not found"):
        read_pfm(tmp_path / "nope.pfm")
    with pytest.raises(DataFormatError, match="not a regular file"):
        read_pfm(tmp_path)
    path = tmp_path / "a.pfm"
    write_pfm(path, _image(1))
    assert read_pfm(path, expected_shape=(5, 7)).shape == (5, 7)
    with pytest.raises(DataFormatError, match="size 5x7 .*expected 540x960"):
        read_pfm(path, expected_shape=(540, 960))


@pytest.mark.parametrize("bad", [np.zeros((2, 3, 2)), np.zeros(4), np.array([["a"]]), np.zeros((0, 3))])
def test_writer_refuses_what_pfm_cannot_hold(tmp_path, bad):
    path = tmp_path / "a.pfm"
    with pytest.raises(DataFormatError):
        write_pfm(path, bad)
    assert not path.exists()

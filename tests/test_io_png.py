"""PNG formats: occlusion masks, obj_map, RGB, KITTI 16-bit disparity and flow.

Independent implementations: pypng (pure Python, RGB order) and OpenCV's own imread/imwrite (BGR).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import png
import pytest

from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.io.kitti_png import read_kitti_disparity, read_kitti_flow, write_kitti_disparity, write_kitti_flow
from egoflow.data_prep.io.label_png import read_obj_map, read_occlusion, write_obj_map, write_occlusion
from egoflow.data_prep.io.rgb_png import read_rgb, write_rgb

RNG = np.random.default_rng(2)
H, W = 7, 11


def pypng_read(path: Path) -> tuple[np.ndarray, dict]:
    """Pixels (H, W) or (H, W, C) in file order, and pypng's info (bitdepth, greyscale, planes)."""
    width, height, rows, info = png.Reader(filename=str(path)).read()
    dtype = np.uint16 if info["bitdepth"] == 16 else np.uint8
    pixels = np.vstack([np.asarray(row, dtype=dtype) for row in rows]).reshape(height, width, info["planes"])
    return (pixels[..., 0] if info["planes"] == 1 else pixels), info


def pypng_write(path: Path, pixels: np.ndarray, bitdepth: int, **mode) -> None:
    height, width = pixels.shape[:2]
    with open(path, "wb") as f:
        png.Writer(width, height, bitdepth=bitdepth, **mode).write(f, pixels.reshape(height, -1).tolist())


# --- Occlusion masks and obj_map: 8-bit greyscale ------------------------------------------------


def test_occlusion_written_as_8bit_grey_0_255(tmp_path):
    mask = RNG.random((H, W)) > 0.5
    path = tmp_path / "occ.png"
    write_occlusion(path, mask)
    pixels, info = pypng_read(path)
    assert info["bitdepth"] == 8 and info["greyscale"] and info["planes"] == 1
    np.testing.assert_array_equal(pixels, np.where(mask, 255, 0))
    np.testing.assert_array_equal(cv2.imread(str(path), cv2.IMREAD_UNCHANGED), np.where(mask, 255, 0))
    np.testing.assert_array_equal(read_occlusion(path), mask)


@pytest.mark.parametrize("writer", ["cv2", "pypng"])
def test_occlusion_any_nonzero_is_occluded(tmp_path, writer):
    values = RNG.choice(np.array([0, 1, 128, 255], np.uint8), size=(H, W))
    path = tmp_path / "occ.png"
    if writer == "cv2":
        assert cv2.imwrite(str(path), values)
    else:
        pypng_write(path, values, 8, greyscale=True)
    np.testing.assert_array_equal(read_occlusion(path), values != 0)


@pytest.mark.parametrize("writer", ["cv2", "pypng"])
def test_obj_map_round_trips(tmp_path, writer):
    labels = RNG.integers(0, 6, size=(H, W)).astype(np.uint8)
    ours, theirs = tmp_path / "ours.png", tmp_path / "theirs.png"
    write_obj_map(ours, labels)
    np.testing.assert_array_equal(pypng_read(ours)[0], labels)
    if writer == "cv2":
        assert cv2.imwrite(str(theirs), labels)
    else:
        pypng_write(theirs, labels, 8, greyscale=True)
    decoded = read_obj_map(theirs)
    assert decoded.dtype == np.uint8
    np.testing.assert_array_equal(decoded, labels)


def test_label_writers_refuse_bad_input(tmp_path):
    path = tmp_path / "x.png"
    with pytest.raises(DataFormatError, match="must be bool"):
        write_occlusion(path, np.zeros((H, W), np.uint8))
    with pytest.raises(DataFormatError, match="must be bool"):
        write_occlusion(path, np.zeros((H, W, 1), bool))
    with pytest.raises(DataFormatError, match="0..255"):
        write_obj_map(path, np.full((H, W), 256))
    with pytest.raises(DataFormatError, match="integer"):
        write_obj_map(path, np.zeros((H, W), np.float32))
    assert not path.exists()


# --- RGB images -----------------------------------------------------------------------------------


def test_rgb_round_trips_in_rgb_order(tmp_path):
    image = RNG.integers(0, 256, size=(H, W, 3)).astype(np.uint8)
    ours, theirs = tmp_path / "ours.png", tmp_path / "theirs.png"
    write_rgb(ours, image)
    pixels, info = pypng_read(ours)
    assert info["bitdepth"] == 8 and info["planes"] == 3
    np.testing.assert_array_equal(pixels, image)
    np.testing.assert_array_equal(cv2.imread(str(ours))[..., ::-1], image)
    assert cv2.imwrite(str(theirs), image[..., ::-1])  # OpenCV takes BGR
    np.testing.assert_array_equal(read_rgb(theirs), image)
    pypng_write(theirs, image, 8, greyscale=False)
    np.testing.assert_array_equal(read_rgb(theirs, expected_shape=(H, W)), image)


# --- KITTI disparity: uint16 grey, disp = I / 256, 0 = invalid --------------------------------------


def test_kitti_disparity_encoding_from_the_devkit_definition(tmp_path):
    codes = RNG.integers(0, 65536, size=(H, W)).astype(np.uint16)
    codes[0, :3] = (0, 1, 65535)
    path = tmp_path / "disp.png"
    pypng_write(path, codes, 16, greyscale=True)
    disparity, valid = read_kitti_disparity(path)
    assert disparity.dtype == np.float32 and valid.dtype == bool
    np.testing.assert_array_equal(valid, codes > 0)
    np.testing.assert_array_equal(disparity, codes.astype(np.float64) / 256.0)  # exact in float32
    assert disparity[0, 1] == 1 / 256 and disparity[0, 2] == 65535 / 256


def test_kitti_disparity_writer_is_read_by_pypng_and_opencv(tmp_path):
    disparity = RNG.uniform(0.01, 250.0, size=(H, W))
    valid = RNG.random((H, W)) > 0.3
    disparity[~valid] = np.nan  # invalid pixels are ignored, whatever they hold
    path = tmp_path / "disp.png"
    write_kitti_disparity(path, disparity, valid)
    expected = np.where(valid, np.rint(np.nan_to_num(disparity) * 256), 0).astype(np.uint16)
    pixels, info = pypng_read(path)
    assert info["bitdepth"] == 16 and info["greyscale"]
    np.testing.assert_array_equal(pixels, expected)
    np.testing.assert_array_equal(cv2.imread(str(path), cv2.IMREAD_UNCHANGED), expected)
    decoded, decoded_valid = read_kitti_disparity(path)
    np.testing.assert_array_equal(decoded_valid, valid)
    assert np.abs(decoded - disparity)[valid].max() <= 1 / 512
    assert (decoded[~valid] == 0).all()


@pytest.mark.parametrize(
    "value,problem",
    [(0.001, "outside the encodable range"), (256.0, "outside"), (-1.0, "outside"), (np.nan, "outside")],
    ids=["rounds-to-invalid", "too-large", "negative", "nan"],
)
def test_kitti_disparity_writer_refuses_unencodable_values(tmp_path, value, problem):
    disparity = np.ones((H, W))
    disparity[3, 4] = value
    path = tmp_path / "disp.png"
    with pytest.raises(DataFormatError, match=f"1 valid disparity value.*{problem}.*index \\(3, 4\\)"):
        write_kitti_disparity(path, disparity, np.ones((H, W), bool))
    assert not path.exists()
    with pytest.raises(DataFormatError, match="valid must be bool"):
        write_kitti_disparity(path, disparity, np.ones((H, W), np.uint8))


# --- KITTI flow: uint16 RGB = (u, v, valid), u = (I - 2**15) / 64 ----------------------------------


def test_kitti_flow_encoding_from_the_devkit_definition(tmp_path):
    flow = np.zeros((H, W, 2))
    flow[2, 5] = (1.5, -2.25)
    flow[6, 0] = (-512.0, 511.984375)
    valid = np.zeros((H, W), bool)
    valid[2, 5] = valid[6, 0] = True
    path = tmp_path / "flow.png"
    write_kitti_flow(path, flow, valid)
    pixels, info = pypng_read(path)  # file (RGB) order
    assert info["bitdepth"] == 16 and info["planes"] == 3
    np.testing.assert_array_equal(pixels[2, 5], [1.5 * 64 + 32768, -2.25 * 64 + 32768, 1])
    np.testing.assert_array_equal(pixels[6, 0], [0, 65535, 1])
    assert pixels[~valid].sum() == 0  # invalid pixels are all zero, as the devkit writes them
    bgr = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(bgr[2, 5], [1, -2.25 * 64 + 32768, 1.5 * 64 + 32768])  # [valid, v, u]


@pytest.mark.parametrize("writer", ["cv2", "pypng"])
def test_kitti_flow_read_from_independent_writers(tmp_path, writer):
    flow = np.round(RNG.normal(scale=50.0, size=(H, W, 2)) * 64) / 64
    valid = RNG.random((H, W)) > 0.2
    codes = np.dstack([flow * 64 + 2**15, valid]).astype(np.uint16)
    path = tmp_path / "flow.png"
    if writer == "cv2":
        assert cv2.imwrite(str(path), codes[..., ::-1])  # BGR = [valid, v, u]
    else:
        pypng_write(path, codes, 16, greyscale=False)
    decoded, decoded_valid = read_kitti_flow(path)
    assert decoded.dtype == np.float32 and decoded.shape == (H, W, 2)
    np.testing.assert_array_equal(decoded_valid, valid)
    np.testing.assert_array_equal(decoded[valid], flow[valid])
    assert (decoded[~valid] == 0).all()


def test_kitti_flow_round_trip_within_quantisation(tmp_path):
    flow = RNG.uniform(-300, 300, size=(H, W, 2))
    valid = RNG.random((H, W)) > 0.2
    path = tmp_path / "flow.png"
    write_kitti_flow(path, flow, valid)
    decoded, decoded_valid = read_kitti_flow(path)
    np.testing.assert_array_equal(decoded_valid, valid)
    assert np.abs(decoded - flow)[valid].max() <= 1 / 128


@pytest.mark.parametrize("value", [512.0, -512.01, np.inf, np.nan])
def test_kitti_flow_writer_refuses_unencodable_values(tmp_path, value):
    flow = np.zeros((H, W, 2))
    flow[1, 1, 1] = value
    path = tmp_path / "flow.png"
    with pytest.raises(DataFormatError, match="1 valid flow value.*index \\(1, 1, 1\\)"):
        write_kitti_flow(path, flow, np.ones((H, W), bool))
    assert not path.exists()
    valid = np.ones((H, W), bool)
    valid[1, 1] = False  # the same value at an invalid pixel is simply not stored
    write_kitti_flow(path, flow, valid)
    assert read_kitti_flow(path)[0][1, 1].tolist() == [0, 0]


# --- Bad files, for every PNG reader ----------------------------------------------------------------

READERS = {
    "occlusion": (read_occlusion, "8-bit greyscale"),
    "obj_map": (read_obj_map, "8-bit greyscale"),
    "rgb": (read_rgb, "8-bit RGB"),
    "disparity": (read_kitti_disparity, "16-bit greyscale"),
    "flow": (read_kitti_flow, "16-bit RGB"),
}
# One file of each kind the readers may be handed by mistake.
KINDS = {
    "8-bit greyscale": np.zeros((H, W), np.uint8),
    "16-bit greyscale": np.zeros((H, W), np.uint16),
    "8-bit RGB": np.zeros((H, W, 3), np.uint8),
    "16-bit RGB": np.zeros((H, W, 3), np.uint16),
    "8-bit RGBA": np.zeros((H, W, 4), np.uint8),
}


def _good_file(tmp_path: Path, kind: str) -> Path:
    path = tmp_path / f"{kind.replace(' ', '_')}.png"
    assert cv2.imwrite(str(path), KINDS[kind])
    return path


@pytest.mark.parametrize("reader", list(READERS))
def test_wrong_depth_or_channels_named_in_the_error(tmp_path, reader):
    read, wanted = READERS[reader]
    read(_good_file(tmp_path, wanted), expected_shape=(H, W))
    for kind in KINDS:
        if kind != wanted:
            path = _good_file(tmp_path, kind)
            with pytest.raises(DataFormatError, match=f"{kind} PNG, expected {wanted}") as err:
                read(path)
            assert str(err.value).startswith(f"{path}: ")


@pytest.mark.parametrize("reader", list(READERS))
def test_broken_files(tmp_path, reader):
    read, wanted = READERS[reader]
    good = _good_file(tmp_path, wanted).read_bytes()
    idat = good.index(b"IDAT")
    corrupt_data = bytearray(good)
    corrupt_data[idat + 6] ^= 0xFF
    cases = {
        "missing": (None, "file not found"),
        "empty": (b"", "not a PNG file"),
        "not png": (b"P5\n11 7\n255\n" + bytes(77), "not a PNG file"),
        "header only": (good[:20], "truncated PNG or missing IHDR"),
        "truncated": (good[: len(good) - 12], "truncated PNG"),
        "truncated in a chunk": (good[: idat + 8], "truncated PNG: b'IDAT' chunk"),
        "corrupt pixels": (bytes(corrupt_data), "corrupt PNG data"),
    }
    for name, (data, problem) in cases.items():
        path = tmp_path / f"{name}.png"
        if data is not None:
            path.write_bytes(data)
        with pytest.raises(DataFormatError, match=problem) as err:
            read(path)
        assert str(err.value).startswith(f"{path}: "), name
    with pytest.raises(DataFormatError, match=f"size {H}x{W} \\(HxW\\), expected 375x1242"):
        read(_good_file(tmp_path, wanted), expected_shape=(375, 1242))

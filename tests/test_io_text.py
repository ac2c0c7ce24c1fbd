"""Text formats: KITTI calib_cam_to_cam, FlyingThings3D camera_data, train_mapping, unused files."""

from __future__ import annotations

import numpy as np
import pytest

from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.io.calib import read_calib_cam_to_cam, write_calib_cam_to_cam
from egoflow.data_prep.io.camera_data import CameraFrame, read_camera_data, write_camera_data
from egoflow.data_prep.io.train_mapping import kept_scene_indices, read_train_mapping
from egoflow.data_prep.io.unused_files import UnusedEntry, read_unused_files, write_unused_files

# --- calib_cam_to_cam ---------------------------------------------------------------------------

# Shaped like the real files (KITTI devkit), including the corrupt P_rect_00 seen in a public copy.
CALIB = """calib_time: 09-Jan-2012 13:57:47
corner_dist: 9.950000e-02
S_00: 1.392000e+03 5.120000e+02
P_rect_00: 7.215377e+02 0.000000e+00 6.095593e+02 0.000000e+00 0.000000e+00 1,1+02
S_rect_02: 1.242000e+03 3.750000e+02
R_rect_02: 9.998817e-01 1.511453e-02 -2.841595e-03 -1.511724e-02 9.998853e-01 -9.338510e-04 2.827154e-03 9.766976e-04 9.999955e-01
P_rect_02: 7.215377e+02 0.000000e+00 6.095593e+02 4.485728e+01 0.000000e+00 7.215377e+02 1.728540e+02 2.163791e-01 0.000000e+00 0.000000e+00 1.000000e+00 2.745884e-03
"""


def test_calib_parses_only_the_requested_keys(tmp_path):
    path = tmp_path / "000000.txt"
    path.write_text(CALIB)
    calib = read_calib_cam_to_cam(path)
    assert set(calib) == {"P_rect_02", "S_rect_02"}
    p = calib["P_rect_02"]
    assert p.dtype == np.float64 and p.shape == (3, 4)
    assert (p[0, 0], p[0, 2], p[0, 3], p[2, 3]) == (721.5377, 609.5593, 44.85728, 0.002745884)
    np.testing.assert_array_equal(calib["S_rect_02"], [1242.0, 375.0])
    extra = read_calib_cam_to_cam(path, keys=("R_rect_02", "corner_dist"))
    assert extra["R_rect_02"].shape == (9,) and extra["corner_dist"].tolist() == [0.0995]
    with pytest.raises(DataFormatError, match="line 4: P_rect_00 has a non-numeric value"):
        read_calib_cam_to_cam(path, keys=("P_rect_00",))
    with pytest.raises(DataFormatError, match="line 1: calib_time has a non-numeric value"):
        read_calib_cam_to_cam(path, keys=("calib_time",))


def test_calib_writer_reproduces_the_real_layout(tmp_path):
    entries = {
        "calib_time": "09-Jan-2012 13:57:47",
        "corner_dist": np.array([0.0995]),
        "S_00": np.array([1392.0, 512.0]),
        "P_rect_00": "7.215377e+02 0.000000e+00 6.095593e+02 0.000000e+00 0.000000e+00 1,1+02",
        "S_rect_02": np.array([1242.0, 375.0]),
        "R_rect_02": np.array(
            [[9.998817e-01, 1.511453e-02, -2.841595e-03], [-1.511724e-02, 9.998853e-01, -9.338510e-04],
             [2.827154e-03, 9.766976e-04, 9.999955e-01]]
        ),
        "P_rect_02": np.array(
            [[721.5377, 0.0, 609.5593, 44.85728], [0.0, 721.5377, 172.854, 0.2163791], [0.0, 0.0, 1.0, 0.002745884]]
        ),
    }
    path = tmp_path / "calib.txt"
    write_calib_cam_to_cam(path, entries)
    assert path.read_text() == CALIB


@pytest.mark.parametrize(
    "text,problem",
    [
        ("S_rect_02: 1.242e+03 3.75e+02\n", "missing calibration key\\(s\\) P_rect_02"),
        ("P_rect_02 7.2e+02\nS_rect_02: 1 2\n", "missing calibration key\\(s\\) P_rect_02"),
        ("P_rect_02: 1 2 3\nS_rect_02: 1 2\n", "line 1: P_rect_02 has 3 values, expected 12"),
        ("P_rect_02: " + "1 " * 12 + "\nS_rect_02: 1 2 3\n", "line 2: S_rect_02 has 3 values, expected 2"),
        ("P_rect_02: " + "1 " * 11 + "nan\nS_rect_02: 1 2\n", "line 1: P_rect_02 must hold finite"),
        ("P_rect_02: " + "1 " * 12 + "\nS_rect_02:\n", "line 2: S_rect_02 must hold finite"),
        ("S_rect_02: 1 2\nS_rect_02: 1 2\nP_rect_02: " + "1 " * 12, "'S_rect_02' appears twice \\(lines 1 and 2\\)"),
    ],
    ids=["missing-key", "no-colon", "short", "long", "nan", "empty", "duplicate"],
)
def test_calib_bad_files(tmp_path, text, problem):
    path = tmp_path / "calib.txt"
    path.write_text(text)
    with pytest.raises(DataFormatError, match=problem) as err:
        read_calib_cam_to_cam(path)
    assert str(err.value).startswith(f"{path}: ")


def test_calib_missing_file_and_binary(tmp_path):
    with pytest.raises(DataFormatError, match="file not found"):
        read_calib_cam_to_cam(tmp_path / "none.txt")
    path = tmp_path / "calib.txt"
    path.write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe")
    with pytest.raises(DataFormatError, match="not a text file"):
        read_calib_cam_to_cam(path)


def test_calib_writer_refuses_bad_entries(tmp_path):
    path = tmp_path / "calib.txt"
    for entries in ({"a:b": "x"}, {"K": "two\nlines"}, {"K": np.array([np.inf])}, {"K": object()}):
        with pytest.raises(DataFormatError):
            write_calib_cam_to_cam(path, entries)
    assert not path.exists()


# --- camera_data.txt ----------------------------------------------------------------------------


def _pose(frame: int) -> CameraFrame:
    """A camera-to-world pair with the sample's orientation and a 1.0 baseline along local +x."""
    angle = np.deg2rad(frame)
    yaw = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    left = np.eye(4)
    left[:3, :3] = yaw @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])
    left[:3, 3] = (0.1 * frame, 0.5 * frame, 1.6)
    baseline = np.eye(4)
    baseline[0, 3] = 1.0
    return CameraFrame(left, left @ baseline)


def test_camera_data_text_layout(tmp_path):
    path = tmp_path / "camera_data.txt"
    write_camera_data(path, {6: CameraFrame(np.eye(4), np.eye(4))})
    identity = "1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1"
    assert path.read_text() == f"Frame 6\nL {identity}\nR {identity}\n\n"


def test_camera_data_missing_frame_and_out_of_order_blocks(tmp_path):
    frames = {frame: _pose(frame) for frame in (8, 6, 7, 10, 11, 12, 13, 14, 15)}  # no Frame 9
    path = tmp_path / "camera_data.txt"
    write_camera_data(path, frames)
    decoded = read_camera_data(path)
    assert list(decoded) == [8, 6, 7, 10, 11, 12, 13, 14, 15]
    for frame, camera in frames.items():
        # "%.12g" keeps 12 significant digits.
        np.testing.assert_allclose(decoded[frame].left, camera.left, rtol=0, atol=1e-11)
        np.testing.assert_allclose(decoded[frame].right, camera.right, rtol=0, atol=1e-11)
        assert decoded[frame].left.dtype == np.float64
    # The block after "Frame 8" holds frame 8's pose, wherever it sits.
    np.testing.assert_allclose(decoded[8].left[:3, 3], [0.8, 4.0, 1.6], atol=1e-11)
    assert 9 not in decoded


def test_camera_data_hand_written_file(tmp_path):
    # Extra blank lines, CRLF line ends and a missing trailing blank are tolerated.
    text = (
        "\r\nFrame 400\r\n"
        "L 1 0 0 2.5 0 1 0 0 0 0 1 0 0 0 0 1\r\n"
        "R 1 0 0 3.5 0 1 0 0 0 0 1 0 0 0 0 1\r\n\r\n\r\n"
        "Frame 7\n"
        "L 1 0 0 0 0 1 0 0 0 0 1 -4e-1 0 0 0 1\n"
        "R 1 0 0 1 0 1 0 0 0 0 1 0 0 0 0 1"
    )
    path = tmp_path / "camera_data.txt"
    path.write_text(text, newline="")
    decoded = read_camera_data(path)
    assert sorted(decoded) == [7, 400]
    assert decoded[400].left[0, 3] == 2.5 and decoded[400].right[0, 3] == 3.5
    assert decoded[7].left[2, 3] == -0.4


ROW = " ".join(["1", "0", "0", "0", "0", "1", "0", "0", "0", "0", "1", "0", "0", "0", "0", "1"])


@pytest.mark.parametrize(
    "text,problem",
    [
        ("", "no 'Frame N' blocks"),
        (f"Frame 6\nL {ROW}\n", "Frame 6 lacks its L or R line"),
        (f"L {ROW}\nR {ROW}\n", "line 1: L line before any 'Frame N' line"),
        (f"Frame 6\nL {ROW}\nL {ROW}\nR {ROW}\n", "line 3: second L line in Frame 6"),
        (f"Frame 6\nL {ROW}\nR {ROW}\nFrame 6\nL {ROW}\nR {ROW}\n", "line 4: Frame 6 appears twice"),
        (f"Frame 6\nL {ROW} 1\nR {ROW}\n", "line 2: expected 16 numbers after L, got 17"),
        (f"Frame 6\nL {ROW}\nR {ROW[:-2]}\n", "line 3: expected 16 numbers after R, got 15"),
        (f"Frame 6\nL {ROW.replace('0', 'x', 1)}\nR {ROW}\n", "line 2: non-numeric"),
        (f"Frame 6\nL {ROW.replace('0', 'nan', 1)}\nR {ROW}\n", "line 2: camera matrix is not finite"),
        (f"Frame 6\nL {ROW[:-1]}2\nR {ROW}\n", "line 2: camera matrix bottom row"),
        (f"Frame six\nL {ROW}\nR {ROW}\n", "line 1: unexpected line 'Frame six'"),
        (f"Frame 6 \nFrame: 7\nL {ROW}\nR {ROW}\n", "line 2: unexpected line"),
    ],
    ids=["empty", "no-R", "no-frame", "two-L", "dup-frame", "17", "15", "text", "nan", "bottom", "frame-word",
         "frame-colon"],
)
def test_camera_data_bad_files(tmp_path, text, problem):
    path = tmp_path / "camera_data.txt"
    path.write_text(text)
    with pytest.raises(DataFormatError, match=problem) as err:
        read_camera_data(path)
    assert str(err.value).startswith(f"{path}: ")


def test_camera_data_missing_file_and_bad_writer_input(tmp_path):
    with pytest.raises(DataFormatError, match="file not found"):
        read_camera_data(tmp_path / "camera_data.txt")
    path = tmp_path / "out.txt"
    with pytest.raises(DataFormatError, match="finite 4x4"):
        write_camera_data(path, {6: CameraFrame(np.eye(3), np.eye(4))})
    with pytest.raises(DataFormatError, match="finite 4x4"):
        write_camera_data(path, {6: CameraFrame(np.eye(4), np.full((4, 4), np.nan))})
    assert not path.exists()


# --- train_mapping.txt ----------------------------------------------------------------------------


def test_train_mapping_keeps_non_empty_lines(tmp_path):
    lines = ["", "2011_09_26 2011_09_26_drive_0009_sync 0000000384", "", "",
             "2011_09_28 2011_09_28_drive_0002_sync 0000000012", ""]
    path = tmp_path / "train_mapping.txt"
    path.write_text("\n".join(lines) + "\n")
    entries = read_train_mapping(path, expected_lines=6)
    assert entries == lines
    assert kept_scene_indices(entries) == [1, 4]


@pytest.mark.parametrize(
    "text,problem",
    [
        ("2011_09_26 2011_09_26_drive_0009_sync\n", "line 1: expected 'date drive frame'"),
        ("\n\n2011_09_26 drive frame384\n", "line 3: expected"),
        ("\n\n", "2 lines, expected 3"),
    ],
)
def test_train_mapping_bad_files(tmp_path, text, problem):
    path = tmp_path / "train_mapping.txt"
    path.write_text(text)
    with pytest.raises(DataFormatError, match=problem):
        read_train_mapping(path, expected_lines=3)
    with pytest.raises(DataFormatError, match="file not found"):
        read_train_mapping(tmp_path / "none.txt")


# --- all_unused_files.txt -------------------------------------------------------------------------


def test_unused_files_round_trip(tmp_path):
    text = "TRAIN/A/0005/left/0006.png\nTRAIN/A/0005/right/0006.png\nTEST/B/0137/left/0015.png\n"
    path = tmp_path / "all_unused_files.txt"
    path.write_text(text)
    entries = read_unused_files(path)
    assert entries[0] == UnusedEntry(split="TRAIN", letter="A", scene=5, view="left", frame=6)
    assert entries[2] == UnusedEntry("TEST", "B", 137, "left", 15)
    assert {e for e in entries if e.view == "left"} == {entries[0], entries[2]}
    out = tmp_path / "out.txt"
    write_unused_files(out, entries)
    assert out.read_text() == text


@pytest.mark.parametrize(
    "line", ["TRAIN/A/0005/left/0006", "VAL/A/0005/left/0006.png", "TRAIN/A/0005/centre/0006.png",
             "TRAIN/A/05a/left/0006.png", "TRAIN A 0005 left 0006"]
)
def test_unused_files_malformed_line(tmp_path, line):
    path = tmp_path / "all_unused_files.txt"
    path.write_text(f"TRAIN/A/0005/left/0006.png\n\n{line}\n")
    with pytest.raises(DataFormatError, match="line 3: expected e.g."):
        read_unused_files(path)


def test_unused_files_writer_refuses_bad_entries(tmp_path):
    path = tmp_path / "out.txt"
    with pytest.raises(DataFormatError, match="cannot write"):
        write_unused_files(path, [UnusedEntry("TRAIN", "A", 1, "middle", 6)])
    assert not path.exists()

"""Tests for unimask.data.bvh: the CMU 01_01 fixture, a synthetic file with an unusual layout, and errors."""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from unimask.data.bvh import SCALE_CANDIDATES, BVHError, BVHMotion, read_bvh, write_bvh
from unimask.rotations import euler_to_matrix

CMU_BVH = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "bvh" / "cmu_01_01.bvh"
TOL = 1e-6  # [m] and rotation-matrix entries

# --- CMU fixture -------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def cmu() -> BVHMotion:
    if not CMU_BVH.is_file():
        pytest.skip(f"CMU fixture {CMU_BVH} is absent (it lives in the shared data folder, not the repo)")
    return read_bvh(CMU_BVH)


@pytest.fixture(scope="module")
def cmu_positions(cmu: BVHMotion) -> np.ndarray:
    return cmu.positions()  # (T, J, 3) [m]


def test_cmu_header(cmu: BVHMotion) -> None:
    assert cmu.num_frames == 2752
    assert cmu.frame_time == pytest.approx(0.0083333)
    assert round(cmu.fps) == 120
    names = cmu.skeleton.joint_names
    sites = [j for j, name in enumerate(names) if name.endswith("_Site")]
    assert cmu.skeleton.num_joints == 31 + 7
    assert len(sites) == 7 and all(cmu.channels[j] == () for j in sites)
    assert sum(1 for c in cmu.channels if c) == 31
    assert cmu.channels[0] == ("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation")
    assert names[0] == "Hips" and "Head_Site" in names
    assert cmu.local_rot.shape == (2752, 38, 3, 3) and cmu.root_pos.shape == (2752, 3)
    assert cmu.frame_offsets is None


def test_cmu_bone_lengths_constant(cmu: BVHMotion, cmu_positions: np.ndarray) -> None:
    child = np.arange(1, cmu.skeleton.num_joints)
    parent = np.asarray(cmu.skeleton.parents)[child]
    lengths = np.linalg.norm(cmu_positions[:, child] - cmu_positions[:, parent], axis=-1)  # (T, J-1)
    assert lengths.std(axis=0).max() < 1e-6
    np.testing.assert_allclose(lengths[0], np.linalg.norm(cmu.skeleton.offsets[child], axis=-1), atol=1e-9)


def test_cmu_scale_and_height(cmu: BVHMotion, cmu_positions: np.ndarray) -> None:
    assert cmu.scale == pytest.approx(SCALE_CANDIDATES["cmu"])
    first = cmu_positions[0]  # (J, 3), Y up
    assert 0.7 < first[0, 1] < 1.2
    assert 1.4 < first[:, 1].max() - first[:, 1].min() < 2.0


def test_cmu_round_trip(cmu: BVHMotion, cmu_positions: np.ndarray, tmp_path: Path) -> None:
    path = tmp_path / "copy.bvh"
    write_bvh(path, cmu)
    again = read_bvh(path)
    _assert_same_motion(cmu, again)
    np.testing.assert_allclose(again.positions(), cmu_positions, atol=TOL)
    assert [p.name for p in tmp_path.iterdir()] == ["copy.bvh"]  # no temporary file left behind


# --- synthetic file: non-zero root OFFSET, XYZ and YXZ orders, 6 interleaved channels on a non-root joint ---

CHANNELS_ROOT = "Xrotation Yrotation Zrotation Xposition Yposition Zposition"
CHANNELS_CHEST = "Yrotation Xposition Xrotation Yposition Zrotation Zposition"
HIERARCHY_CM = f"""HIERARCHY
ROOT Pelvis
{{
	OFFSET 1.0 2.0 3.0
	CHANNELS 6 {CHANNELS_ROOT}
	JOINT Chest
	{{
		OFFSET 0.0 20.0 0.0
		CHANNELS 6 {CHANNELS_CHEST}
		JOINT Head
		{{
			OFFSET 0.0 15.0 0.0
			CHANNELS 3 Yrotation Xrotation Zrotation
			End Site
			{{
				OFFSET 0.0 10.0 0.0
			}}
		}}
	}}
	JOINT Leg
	{{
		OFFSET 10.0 -40.0 0.0
		CHANNELS 1 Xrotation
		End Site
		{{
			OFFSET 0.0 -40.0 0.0
		}}
	}}
}}
"""
NUM_CHANNELS = 6 + 6 + 3 + 1
NUM_FRAMES = 4


def _synthetic_values(seed: int = 0) -> np.ndarray:
    """(T, C) frame values: angles [deg] in ±170 (middle angles ±80), positions [cm] in ±50."""
    rng = np.random.default_rng(seed)
    values = rng.uniform(-170.0, 170.0, (NUM_FRAMES, NUM_CHANNELS))
    values[:, [1, 8, 13]] = rng.uniform(-80.0, 80.0, (NUM_FRAMES, 3))  # middle Euler angles
    values[:, [3, 4, 5, 7, 9, 11]] = rng.uniform(-50.0, 50.0, (NUM_FRAMES, 6))  # Pelvis and Chest positions
    return np.round(values, 6)  # as written in the file


def _synthetic_text(values: np.ndarray) -> str:
    rows = "\n".join(" ".join(f"{v:.6f}" for v in row) for row in values)
    return f"{HIERARCHY_CM}MOTION\nFrames: {len(values)}\nFrame Time: 0.04\n{rows}\n"


@pytest.fixture()
def synthetic(tmp_path: Path) -> tuple[Path, np.ndarray]:
    values = _synthetic_values()
    path = tmp_path / "synthetic.bvh"
    path.write_text(_synthetic_text(values))
    return path, values


def test_synthetic_layout_is_read_as_declared(synthetic: tuple[Path, np.ndarray]) -> None:
    path, values = synthetic
    motion = read_bvh(path)
    assert motion.scale == SCALE_CANDIDATES["cm"]
    assert motion.skeleton.joint_names == ("Pelvis", "Chest", "Head", "Head_Site", "Leg", "Leg_Site")
    assert motion.channels[1] == tuple(CHANNELS_CHEST.split()) and motion.channels[3] == ()
    assert motion.fps == pytest.approx(25.0) and motion.num_frames == NUM_FRAMES
    rad = np.deg2rad(values)
    np.testing.assert_allclose(motion.local_rot[:, 0], euler_to_matrix(rad[:, 0:3], "xyz"), atol=1e-12)
    np.testing.assert_allclose(motion.local_rot[:, 1], euler_to_matrix(rad[:, [6, 8, 10]], "yxz"), atol=1e-12)
    np.testing.assert_allclose(motion.local_rot[:, 4], euler_to_matrix(
        np.stack([rad[:, 15], 0 * rad[:, 15], 0 * rad[:, 15]], -1), "xyz"), atol=1e-12)
    positions = motion.positions()
    np.testing.assert_allclose(positions[:, 0], values[:, 3:6] * 0.01, atol=1e-12)  # channels replace OFFSET
    chest_offset_m = values[:, [7, 9, 11]] * 0.01  # (T, 3) this frame's Chest offset
    np.testing.assert_allclose(positions[:, 1] - positions[:, 0],
                               np.einsum("tab,tb->ta", motion.local_rot[:, 0], chest_offset_m), atol=1e-12)


def test_synthetic_round_trip(synthetic: tuple[Path, np.ndarray], tmp_path: Path) -> None:
    path, _ = synthetic
    motion = read_bvh(path)
    copy = tmp_path / "out" / "copy.bvh"
    copy.parent.mkdir()
    write_bvh(copy, motion)
    again = read_bvh(copy)
    _assert_same_motion(motion, again)
    np.testing.assert_allclose(again.frame_offsets, motion.frame_offsets, atol=TOL)
    np.testing.assert_allclose(again.positions(), motion.positions(), atol=TOL)
    text = copy.read_text()
    assert f"CHANNELS 6 {CHANNELS_CHEST}" in text and "CHANNELS 1 Xrotation" in text


def test_explicit_scale(synthetic: tuple[Path, np.ndarray]) -> None:
    path, values = synthetic
    motion = read_bvh(path, scale=1.0)
    assert motion.scale == 1.0
    np.testing.assert_allclose(motion.positions()[:, 0], values[:, 3:6], atol=1e-9)
    with pytest.raises(ValueError, match="scale"):
        read_bvh(path, scale=-1.0)


def test_write_refuses_rotation_without_channels(synthetic: tuple[Path, np.ndarray], tmp_path: Path) -> None:
    motion = read_bvh(synthetic[0])
    local_rot = motion.local_rot.copy()
    local_rot[:, 3] = euler_to_matrix(np.array([0.3, 0.0, 0.0]), "xyz")  # End Site "Head_Site" turned
    turned = BVHMotion(motion.skeleton, motion.channels, motion.frame_time, local_rot, motion.root_pos,
                       motion.frame_offsets, motion.scale)
    with pytest.raises(ValueError, match="Head_Site"):
        write_bvh(tmp_path / "turned.bvh", turned)
    assert not list(tmp_path.glob("turned*")) and not list(tmp_path.glob(".turned*"))


def _assert_same_motion(a: BVHMotion, b: BVHMotion) -> None:
    assert b.skeleton.joint_names == a.skeleton.joint_names
    assert b.skeleton.parents == a.skeleton.parents
    assert b.channels == a.channels
    assert b.frame_time == a.frame_time and b.scale == pytest.approx(a.scale)
    np.testing.assert_allclose(b.skeleton.offsets, a.skeleton.offsets, atol=TOL)
    np.testing.assert_allclose(b.local_rot, a.local_rot, atol=TOL)
    np.testing.assert_allclose(b.root_pos, a.root_pos, atol=TOL)


# --- errors name the file and the line ------------------------------------------------------------------

Edit = Callable[[list[str]], int]  # changes the lines in place, returns the 1-based line the error names


def _line_of(lines: list[str], text: str) -> int:
    return next(n for n, line in enumerate(lines, 1) if text in line)


def _replace_channel(lines: list[str]) -> int:
    n = _line_of(lines, "CHANNELS 3 Yrotation Xrotation Zrotation")
    lines[n - 1] = lines[n - 1].replace("Xrotation", "Wrotation")
    return n


def _drop_value(lines: list[str]) -> int:
    n = _line_of(lines, "Frame Time") + 2  # second frame row
    lines[n - 1] = lines[n - 1].rsplit(" ", 1)[0]
    return n


def _set_value(text: str) -> Edit:
    def edit(lines: list[str]) -> int:
        n = _line_of(lines, "Frame Time") + 1
        fields = lines[n - 1].split()
        fields[2] = text
        lines[n - 1] = " ".join(fields)
        return n

    return edit


def _more_frames(lines: list[str]) -> int:
    n = _line_of(lines, "Frames:")
    lines[n - 1] = f"Frames: {NUM_FRAMES + 1}"
    return n


def _bad_frame_time(lines: list[str]) -> int:
    n = _line_of(lines, "Frame Time")
    lines[n - 1] = "Frame Time: -0.04"
    return n


def _no_motion(lines: list[str]) -> int:
    del lines[_line_of(lines, "MOTION") - 1:]
    return len(lines)


def _no_hierarchy(lines: list[str]) -> int:
    del lines[0]
    return 1


def _empty(lines: list[str]) -> int:
    lines.clear()
    return 1


@pytest.mark.parametrize(
    ("edit", "reason"),
    [
        (_replace_channel, "unknown channel 'Wrotation'; expected one of Xposition, Yposition"),
        (_drop_value, f"has {NUM_CHANNELS - 1} values; expected {NUM_CHANNELS}"),
        (_set_value("nan"), "column 3 (Pelvis Zrotation) is 'nan'; expected a finite number"),
        (_set_value("1.2.3"), "column 3 (Pelvis Zrotation) is '1.2.3'; expected a finite number"),
        (_more_frames, f"Frames: {NUM_FRAMES + 1} but {NUM_FRAMES} frame rows follow"),
        (_bad_frame_time, "expected a positive number of seconds"),
        (_no_motion, "no MOTION section"),
        (_no_hierarchy, "expected 'HIERARCHY'"),
        (_empty, "the file is empty"),
    ],
    ids=["unknown-channel", "value-count", "nan", "non-numeric", "frames-mismatch", "frame-time", "no-motion",
         "no-hierarchy", "empty"],
)
def test_errors_name_file_and_line(edit: Edit, reason: str, tmp_path: Path) -> None:
    lines = _synthetic_text(_synthetic_values()).splitlines()
    line = edit(lines)
    path = tmp_path / "bad.bvh"
    path.write_text("\n".join(lines) + ("\n" if lines else ""))
    with pytest.raises(BVHError, match=re.escape(f"{path}:{line}: ")) as info:
        read_bvh(path)
    assert info.value.line == line
    assert reason in str(info.value)


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "absent.bvh"
    with pytest.raises(BVHError, match=re.escape(f"{path}: cannot read the file")) as info:
        read_bvh(path)
    assert info.value.line is None and info.value.path == str(path)

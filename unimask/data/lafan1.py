"""LaFAN1 (Harvey et al. 2020): BVH takes, the benchmark's windows and its training statistics.

The protocol (PROTOCOLS.md, "LaFAN1"): train on subjects 1–4, test on subject 5. Test windows hold 65 frames
every 40 frames; training statistics come from 50-frame windows every 20 frames. Every window is centred on
its root's mean XZ, turned about the vertical so that the root faces +X at the last past frame (frame 9),
and quaternions carry no sign flips along time. A window starting at ``i`` is taken while ``i + length`` is
below the take's frame count, as the benchmark does.

Shapes: N windows, T frames, J = 22 joints. Quaternions are (w, x, y, z) as in :mod:`unimask.rotations`;
positions are in metres (the files are in centimetres; the normalised L2P does not depend on the unit).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from unimask.data.bvh import read_bvh
from unimask.rotations import matrix_to_quat, quat_to_matrix
from unimask.skeleton import Skeleton

__all__ = ["TAKES", "TRAIN_SUBJECTS", "TEST_SUBJECTS", "N_PAST", "Take", "Windows", "read_take", "load_takes",
           "window_starts", "make_windows", "prepare_windows", "position_stats", "quat_mul", "remove_quat_discontinuities",
           "global_pose", "LICENSE"]

# The 77 takes of the distribution ("<action>_<subject>"): the names a folder is checked against.
TAKES = tuple(f"{action}_subject{s}" for action, subjects in (
    ("aiming1", "14"), ("aiming2", "235"), ("dance1", "123"), ("dance2", "12345"), ("fallAndGetUp1", "145"),
    ("fallAndGetUp2", "23"), ("fallAndGetUp3", "1"), ("fight1", "235"), ("fightAndSports1", "14"),
    ("ground1", "145"), ("ground2", "23"), ("jumps1", "125"), ("multipleActions1", "1234"),
    ("obstacles1", "125"), ("obstacles2", "125"), ("obstacles3", "34"), ("obstacles4", "234"),
    ("obstacles5", "234"), ("obstacles6", "145"), ("push1", "2"), ("pushAndFall1", "14"),
    ("pushAndStumble1", "235"), ("run1", "25"), ("run2", "14"), ("sprint1", "24"), ("walk1", "125"),
    ("walk2", "134"), ("walk3", "12345"), ("walk4", "1")) for s in subjects)
TRAIN_SUBJECTS = ("subject1", "subject2", "subject3", "subject4")
TEST_SUBJECTS = ("subject5",)
N_PAST = 10  # past frames of the inbetweening protocol; the facing is unified at frame N_PAST - 1
LICENSE = "CC BY-NC-ND 4.0 (Ubisoft La Forge Animation Dataset): non-commercial use only"


@dataclass(frozen=True, eq=False)
class Take:
    """One BVH take on the 22 joints (End Sites dropped).

    Attributes:
        name: file stem, e.g. "ground1_subject5".
        skeleton: the tree; ``offsets`` [m] are the rest offsets from the parent.
        local_quat: (T, J, 4) local rotations, signs continuous along time.
        root_pos: (T, 3) root (joint 0) position [m].
    """

    name: str
    skeleton: Skeleton
    local_quat: np.ndarray
    root_pos: np.ndarray

    @property
    def num_frames(self) -> int:
        return self.local_quat.shape[0]


@dataclass(frozen=True, eq=False)
class Windows:
    """Benchmark windows, centred and turned (see the module docstring).

    Attributes:
        local_quat: (N, T, J, 4); root_pos: (N, T, 3) [m].
        global_quat: (N, T, J, 4); global_pos: (N, T, J, 3) [m] (forward kinematics of the above).
        skeleton: the tree.
        counts: (take name, windows it gave) for every take read.
    """

    local_quat: np.ndarray
    root_pos: np.ndarray
    global_quat: np.ndarray
    global_pos: np.ndarray
    skeleton: Skeleton
    counts: tuple[tuple[str, int], ...]

    def __len__(self) -> int:
        return self.local_quat.shape[0]


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (..., 4) quaternions (w, x, y, z): the rotation ``b`` then ``a``."""
    aw, av = a[..., :1], a[..., 1:]
    bw, bv = b[..., :1], b[..., 1:]
    w = aw * bw - np.sum(av * bv, -1, keepdims=True)
    v = aw * bv + bw * av + np.cross(av, bv)
    return np.concatenate([w, v], -1)


def remove_quat_discontinuities(q: np.ndarray, axis: int = 0) -> np.ndarray:
    """Flip q[t] to -q[t] where it points away from q[t-1] along ``axis``, so that signs never jump."""
    q = np.moveaxis(np.array(q, dtype=np.float64), axis, 0)
    for t in range(1, q.shape[0]):
        q[t] = np.where(np.sum(q[t] * q[t - 1], -1, keepdims=True) < 0, -q[t], q[t])
    return np.moveaxis(q, 0, axis)


def global_pose(skeleton: Skeleton, local_quat: np.ndarray, root_pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forward kinematics: (..., J, 4) local quaternions, (..., 3) root position → global quaternions
    (..., J, 4) (products of the local ones, so their signs follow) and positions (..., J, 3)."""
    quats, pos = [], []
    for j, p in enumerate(skeleton.parents):
        if p < 0:
            quats.append(local_quat[..., j, :])
            pos.append(root_pos)
        else:
            quats.append(quat_mul(quats[p], local_quat[..., j, :]))
            pos.append(pos[p] + (quat_to_matrix(quats[p]) @ skeleton.offsets[j])[..., :])
    return np.stack(quats, -2), np.stack(pos, -2)


def read_take(path: str | Path) -> Take:
    """A LaFAN1 BVH file: joints with channels only, quaternions made sign-continuous over the take."""
    motion = read_bvh(path)
    keep = [j for j, channels in enumerate(motion.channels) if channels]  # End Sites carry none
    old = motion.skeleton
    index = {j: k for k, j in enumerate(keep)}
    skeleton = Skeleton("lafan1", tuple(old.joint_names[j] for j in keep),
                        tuple(index[old.parents[j]] if old.parents[j] >= 0 else -1 for j in keep),
                        old.offsets[keep])
    local_quat = remove_quat_discontinuities(matrix_to_quat(motion.local_rot[:, keep]))
    root_pos = motion.root_pos + old.offsets[0]  # the root's position channels [m]
    return Take(Path(path).stem, skeleton, local_quat, root_pos)


def load_takes(root: str | Path, subjects: tuple[str, ...]) -> list[Take]:
    """The takes of ``subjects`` found in ``root``; each missing one is warned about by name.

    Raises:
        FileNotFoundError: ``root`` is not a folder, or holds none of the takes.
    """
    root = Path(root).expanduser()
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: no such folder; expected the LaFAN1 BVH folder (e.g. ~/datasets/lafan1)")
    wanted = [t for t in TAKES if t.split("_")[1] in subjects]
    missing = [t for t in wanted if not (root / f"{t}.bvh").is_file()]
    if missing:
        warnings.warn(f"{root}: {len(missing)} of the {len(wanted)} LaFAN1 takes of {', '.join(subjects)} are "
                      f"missing: {', '.join(missing)}", stacklevel=2)
    if len(missing) == len(wanted):
        raise FileNotFoundError(f"{root}: none of the LaFAN1 takes of {', '.join(subjects)} "
                                f"(expected files like {wanted[0]}.bvh)")
    return [read_take(root / f"{t}.bvh") for t in wanted if t not in missing]


def window_starts(num_frames: int, length: int, offset: int) -> np.ndarray:
    """Starts 0, offset, 2·offset, ... while ``start + length < num_frames`` (the benchmark's rule)."""
    return np.arange(0, max(num_frames - length, 0), offset)


def _face_x(local_quat: np.ndarray, root_pos: np.ndarray, frame: int) -> tuple[np.ndarray, np.ndarray]:
    """Turn windows (N, T, ...) about the vertical so that the root's local Y axis, projected on the
    ground, points along +X at ``frame`` (the benchmark's facing: LaFAN1's hips point Y forward)."""
    forward = quat_to_matrix(local_quat[:, frame, 0])[..., :, 1]  # (N, 3)
    angle = np.arctan2(-forward[:, 2], forward[:, 0])  # yaw that takes +X onto the forward direction
    half = -0.5 * angle  # the inverse turn, about +Y
    turn = np.stack([np.cos(half), np.zeros_like(half), np.sin(half), np.zeros_like(half)], -1)  # (N, 4), w ≥ 0
    quat = local_quat.copy()
    quat[:, :, 0] = quat_mul(turn[:, None], local_quat[:, :, 0])
    pos = np.einsum("nij,ntj->nti", quat_to_matrix(turn), root_pos)
    return quat, pos


def make_windows(takes: list[Take], length: int, offset: int, n_past: int = N_PAST) -> Windows:
    """The benchmark's windows of ``length`` frames every ``offset`` frames over ``takes``.

    Raises:
        ValueError: no take is long enough for one window.
    """
    quats, roots, counts = [], [], []
    for take in takes:
        starts = window_starts(take.num_frames, length, offset)
        counts.append((take.name, len(starts)))
        frames = starts[:, None] + np.arange(length)  # (n, T)
        quats.append(take.local_quat[frames])
        roots.append(take.root_pos[frames])
    if not sum(c for _, c in counts):
        raise ValueError(f"no take holds more than {length} frames; expected LaFAN1 takes of thousands of frames")
    return prepare_windows(np.concatenate(quats), np.concatenate(roots), takes[0].skeleton, tuple(counts), n_past)


def prepare_windows(local_quat: np.ndarray, root_pos: np.ndarray, skeleton: Skeleton,
                    counts: tuple[tuple[str, int], ...] = (), n_past: int = N_PAST) -> Windows:
    """Raw window slices (N, T, J, 4) and (N, T, 3) → :class:`Windows`: root XZ centred on the window's
    mean, facing unified at frame ``n_past - 1``, forward kinematics."""
    centre = root_pos[:, :, [0, 2]].mean(axis=1)  # (N, 2)
    root_pos = root_pos.copy()
    root_pos[:, :, [0, 2]] -= centre[:, None]
    local_quat, root_pos = _face_x(local_quat, root_pos, n_past - 1)
    global_quat, global_pos = global_pose(skeleton, local_quat, root_pos)
    return Windows(local_quat, root_pos, global_quat, global_pos, skeleton, counts)


def position_stats(windows: Windows) -> tuple[np.ndarray, np.ndarray]:
    """L2P's normalisation: mean and (population) std of every global position coordinate, (J·3,) each,
    over all windows and frames (the benchmark takes them from 50-frame training windows every 20 frames)."""
    flat = windows.global_pos.reshape(-1, windows.global_pos.shape[2] * 3)
    return flat.mean(0), flat.std(0)

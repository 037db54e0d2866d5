"""Recorded motions as clips for the MJCF human: Human3.6M and CMU exp-map files, BVH motions, and a
zero-phase low-pass filter. Clips are :class:`unimask.data.synthetic.Clip` on their skeleton's y-up frame."""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import numpy as np

from unimask.data.bvh import BVHMotion
from unimask.data.expmap import integrate_root, read_expmap_file
from unimask.data.h36m import RECORDED_FPS, VALUES_PER_ROW
from unimask.data.synthetic import Clip
from unimask.rotations import expmap_to_matrix
from unimask.skeleton import Skeleton, cmu_skeleton, fk, h36m_skeleton

__all__ = ["bvh_clip", "load_cmu_clip", "load_h36m_clip", "load_handover_take", "smooth_clip"]


# --- Human3.6M exp-map files as clips -----------------------------------------------------------------


def _check_sample_rate(sample_rate: int) -> None:
    if not (isinstance(sample_rate, int) and sample_rate >= 1):
        raise ValueError(f"sample_rate must be a positive integer, got {sample_rate!r}")


def _ground(skeleton: Skeleton, local_rot: np.ndarray, root_pos: np.ndarray, *, start_at_origin: bool = False) -> None:
    """In place: shift ``root_pos`` so that the take's lowest joint touches y = 0 (and, with
    ``start_at_origin``, its first frame stands above the origin)."""
    if start_at_origin:
        root_pos[:, [0, 2]] -= root_pos[0, [0, 2]]
    root_pos[:, 1] -= fk(skeleton, local_rot, root_pos)[..., 1].min()

def load_h36m_clip(path: str | Path, sample_rate: int = 2) -> Clip:
    """A Human3.6M exp-map file as a replayable clip with local rotations, at 50 / ``sample_rate`` Hz.

    Local rotations are ``R(-r)`` (the release is written for row-vector FK, see :mod:`unimask.data.expmap`);
    the root is integrated from the per-frame deltas at 50 Hz, then every ``sample_rate``-th frame is kept
    (2 gives the 25 Hz of the benchmarks). The clip is shifted vertically so that its lowest joint over the
    whole take touches the ground plane y = 0 (the release's root starts at the origin).

    Args:
        path: ``.../S<k>/<action>_<subaction>.txt``.
        sample_rate: keep every n-th frame (a positive integer).

    Returns:
        A :class:`~unimask.data.synthetic.Clip` on the Human3.6M tree, named ``<subject>_<file stem>``
        (e.g. "S5_walking_1"), with the source in ``meta``.
    """
    _check_sample_rate(sample_rate)
    path = Path(path)
    rows = read_expmap_file(path, VALUES_PER_ROW)
    skeleton = h36m_skeleton(22)
    local_rot = expmap_to_matrix(-rows[:, 3:].reshape(-1, skeleton.num_joints, 3))
    root_rot, root_pos = integrate_root(rows)
    local_rot[:, 0] = root_rot
    local_rot, root_pos = local_rot[::sample_rate], root_pos[::sample_rate] * 1e-3
    _ground(skeleton, local_rot, root_pos)
    action, _, take = path.stem.rpartition("_")
    meta = {"source": str(path), "subject": path.parent.name, "action": action, "subaction": take,
            "sample_rate": sample_rate}
    return Clip(f"{path.parent.name}_{path.stem}", skeleton, RECORDED_FPS / sample_rate, local_rot, root_pos,
                meta=meta)



def load_cmu_clip(path: str | Path, sample_rate: int = 2) -> Clip:
    """A CMU-Mocap exp-map file (the benchmark's release, 38 joints) as a replayable clip, at 50 /
    ``sample_rate`` Hz, on :func:`~unimask.skeleton.cmu_skeleton` (38 joints, all predicted).

    The release's root triple is the absolute position (in its length unit, 0.07 m), its first joint the
    root's rotation; local rotations are ``R(-r)`` as for Human3.6M. The clip is shifted so that its lowest
    joint over the take touches the ground plane, and its start sits above the origin.
    """
    from unimask.data import cmu

    _check_sample_rate(sample_rate)
    path = Path(path)
    rows = read_expmap_file(path, cmu.VALUES_PER_ROW)[::sample_rate]
    skeleton = cmu_skeleton(38)
    local_rot = expmap_to_matrix(-rows[:, 3:].reshape(-1, skeleton.num_joints, 3))
    root_pos = rows[:, 0:3] * cmu.UNIT_M
    _ground(skeleton, local_rot, root_pos, start_at_origin=True)
    action, _, take = path.stem.rpartition("_")
    meta = {"source": str(path), "split": path.parent.parent.name, "action": action, "take": take,
            "sample_rate": sample_rate}
    return Clip(f"cmu_{path.stem}", skeleton, cmu.RECORDED_FPS / sample_rate, local_rot, root_pos, meta=meta)


def bvh_clip(motion: BVHMotion, name: str, up_axis: str = "y", family: str = "") -> Clip:
    """A :class:`~unimask.data.bvh.BVHMotion` as a replayable clip on its own tree (End Sites included).

    Files with position channels on every joint (the Bandai-Namco set) give the human the bone lengths of
    the first frame's channels: their static OFFSET lines do not describe the body (there they place the
    hips 4.5 m from the root). Where those channels move a joint over the take, it must be the only child of
    a root that stays put (Bandai-Namco's ``joint_Root`` above ``Hips``): its motion becomes the root's
    translation. Any other joint whose offset varies by more than 1 cm is refused: the rigid MJCF human
    cannot stretch its bones.

    The clip is turned to y up (``up_axis = "z"``: rotated -90 deg about x), shifted so that its lowest
    joint over the take touches the ground and its start stands above the origin.

    Args:
        motion: the file as :func:`unimask.data.bvh.read_bvh` read it (lengths in metres).
        name: the clip's name.
        up_axis: the file's vertical axis, "y" (CMU, LaFAN1, Bandai-Namco) or "z".
        family: the tree's name for :func:`unimask.skeleton.joint_map` ("cmu", "lafan1", "bandai"); "" keeps
            the file's.
    """
    if up_axis not in ("y", "z"):
        raise ValueError(f"up_axis must be 'y' or 'z', got {up_axis!r}")
    skeleton = motion.skeleton
    local_rot, root_pos = np.array(motion.local_rot), np.array(motion.root_pos)
    if motion.frame_offsets is not None:
        frame_offsets = np.array(motion.frame_offsets)
        root_pos = root_pos + frame_offsets[:, 0]
        frame_offsets[:, 0] = 0.0
        moving = np.flatnonzero(np.abs(frame_offsets - frame_offsets[:1]).max(axis=(0, 2)) > 0.01)
        children = skeleton.children(0)
        root_still = np.ptp(root_pos, axis=0).max() < 1e-9 and np.abs(local_rot[:, 0] - local_rot[:1, 0]).max() < 1e-9
        if len(moving) and not (list(moving) == list(children) == [children[0]] and root_still):
            names = ", ".join(skeleton.joint_names[j] for j in moving)
            raise ValueError(f"the file's per-frame bone offsets of {names} vary by more than 1 cm over the take; "
                             "the rigid MJCF human needs constant bone lengths")
        for j in moving:  # the root's only child carries the body: its offset becomes the root's translation
            root_pos = root_pos + np.einsum("tij,tj->ti", local_rot[:, 0], frame_offsets[:, j])
            frame_offsets[:, j] = 0.0
        skeleton = Skeleton(skeleton.name, skeleton.joint_names, skeleton.parents, frame_offsets[0], skeleton.predicted)
    if up_axis == "z":  # world z-up -> skeleton y-up: -90 deg about x
        turn = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
        local_rot[:, 0] = turn @ local_rot[:, 0]
        root_pos = root_pos @ turn.T
    if family:
        skeleton = Skeleton(family, skeleton.joint_names, skeleton.parents, skeleton.offsets, skeleton.predicted)
    _ground(skeleton, local_rot, root_pos, start_at_origin=True)
    return Clip(name, skeleton, motion.fps, local_rot, root_pos, meta={"bvh_scale_m": motion.scale})

def smooth_clip(clip: Clip, cutoff_hz: float, order: int = 4) -> Clip:
    """``clip`` low-pass filtered: a zero-phase Butterworth filter (``scipy.signal.sosfiltfilt``) of order
    ``order`` at ``cutoff_hz`` on every joint's local rotation (as a sign-continuous quaternion, renormalised)
    and on the root position.

    Why: Human3.6M's wrist and hand-end angles jitter by centimetres per frame at the hand's end, which a
    gripper closing on a held object cannot follow; mocap pipelines low-pass their markers at a few Hz for the
    same reason. ``cutoff_hz`` must lie below the Nyquist frequency ``clip.fps / 2``.
    """
    from scipy.signal import butter, sosfiltfilt
    from scipy.spatial.transform import Rotation

    nyquist = clip.fps / 2.0
    if not 0.0 < cutoff_hz < nyquist:
        raise ValueError(f"cutoff must be in (0, {nyquist:g}) Hz (half the clip's {clip.fps:g} fps), got {cutoff_hz}")
    frames, joints = clip.local_rot.shape[:2]
    sos = butter(order, cutoff_hz / nyquist, output="sos")
    padlen = min(3 * (2 * len(sos) + 1), frames - 1)  # sosfiltfilt's default, cut to what a short clip allows
    quat = Rotation.from_matrix(clip.local_rot.reshape(-1, 3, 3)).as_quat().reshape(frames, joints, 4)
    flips = np.sign(np.sum(quat[1:] * quat[:-1], axis=-1, keepdims=True))  # q and -q are one rotation
    quat[1:] *= np.cumprod(np.where(flips == 0, 1.0, flips), axis=0)
    quat = sosfiltfilt(sos, quat, axis=0, padlen=padlen)
    quat /= np.linalg.norm(quat, axis=-1, keepdims=True)
    local_rot = Rotation.from_quat(quat.reshape(-1, 4)).as_matrix().reshape(frames, joints, 3, 3)
    root_pos = sosfiltfilt(sos, clip.root_pos, axis=0, padlen=padlen)
    meta = {**clip.meta, "smooth_hz": cutoff_hz}
    return dataclasses.replace(clip, local_rot=local_rot, root_pos=root_pos, meta=meta)


# --- Real handovers (the Dynamic Human-to-Human Handover Dataset) as clips ------------------------------


def load_handover_take(path: str | Path, role: str) -> Clip:
    """One person of a recorded handover take as a clip: the giver ("giver", legs in a standing pose, as they
    are not tracked) or the receiver, fitted onto the Human3.6M tree with their own bone lengths
    (:func:`unimask.data.dynamic_handover.fit_person`), at the take's 30 fps in the dataset's frame turned
    y-up. ``meta`` has the fit's residual, ``"handover_point"`` (the fitted right hand's end at the recorded
    receiver's first contact, skeleton frame [m]; every giver but one offers with the right hand),
    ``"object_at_contact"`` (the object marker then), ``"object_start"`` (at the first frame) and
    ``events["contact"]`` [s]. Fits are cached in the
    process (a sweep plays each take once per predictor)."""
    path = Path(path)
    return _fitted_take(str(path.resolve()), path.stat().st_mtime_ns, role)


@functools.lru_cache(maxsize=64)
def _fitted_take(path: str, _mtime_ns: int, role: str) -> Clip:
    from unimask.data.dynamic_handover import KEYPOINTS, contact_frame, read_take, take_clip, to_skeleton_frame

    take = read_take(path)
    fit = take_clip(take, role)
    contact = contact_frame(take)
    if contact is None:  # 3 % of the normal takes: the hand never comes within the threshold; its closest frame
        hands = take.receiver[:, [KEYPOINTS.index("hand_right"), KEYPOINTS.index("handtip_right")]]
        contact = int(np.linalg.norm(hands - take.object_pos[:, None], axis=-1).min(axis=1).argmin())
    joints = fk(fit.skeleton, fit.clip.local_rot[contact], fit.clip.root_pos[contact])
    hand_end = joints[fit.skeleton.index("R_Wrist_End")]
    meta = {**fit.clip.meta, "source": path, "role": role, "residual_mm": fit.residual_mm,
            "residual_p95_mm": fit.residual_p95_mm, "handover_point": hand_end.tolist(),
            "object_at_contact": to_skeleton_frame(take.object_pos[contact]).tolist(),
            "object_start": to_skeleton_frame(take.object_pos[0]).tolist()}
    return dataclasses.replace(fit.clip, name=f"{take.name}_{role}", events={"contact": contact / take.fps},
                               meta=meta)

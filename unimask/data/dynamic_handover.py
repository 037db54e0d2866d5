"""The Dynamic Human-to-Human Handover Dataset (Kim et al., ICRA 2025): safe reading, splits, and a fit of each
person onto the Human3.6M skeleton.

Files: ``motion_normal_0..899.pkl`` and ``motion_variation_0..99.pkl``, each a pickled dict of float64 arrays,
30 Hz: ``pose_giver`` and ``pose_receiver`` (T, 34, 3) ZED BODY_34 keypoints (:data:`KEYPOINTS`),
``pose_object`` (T, 3) the object's marker, ``quat_object`` (T, 4, w first). Dataset frame: metres, z up, floor
at z = 0, the giver stands near the origin facing +x, the receiver walks in from +x. The files carry no licence:
read them where the user put them, never ship them. A pickle can run code, so :func:`read_take` unpickles with
a whitelist of numpy's array reconstruction and nothing else.

Splits (:data:`SPLITS`, fixed): the 900 normal takes in contiguous blocks by index, because neighbouring takes
were most likely recorded with the same people and blocks keep those apart: ``train`` 0-719, ``val`` 720-809,
``test`` 810-899; ``variation`` is the 100 variation takes, the dataset's out-of-distribution set (less straight
paths, pauses, backing up, contact at 3.8 s instead of 1.9 s).

The fit (:func:`fit_person`): keypoints are rotated into the skeleton's frame (y up, +z forward, +x the person's
left; :data:`SKELETON_FROM_DATASET`), a per-person Human3.6M tree is built with the rest directions kept and
each mapped bone's length set to the take's median keypoint distance, then local rotations and the root
position are solved by least squares over all frames at once: an analytic guess (bone directions, with the
elbow and knee folding about their local x axis), refined by 60 L-BFGS iterations on a 6D rotation
parameterisation (within 0.15 mm of converged). No smoothness term: the tracker's output is already smooth.
Measured on the 90 ``test`` takes, one CPU thread (``python -c "from unimask.data.dynamic_handover import
_report; _report(takes=90)"``): receiver 7.7 mm mean, 23.8 mm p95; giver's upper body 6.8 / 19.9 mm;
0.5 s per 120-frame person (variation takes: 9.8 and 9.3 mm mean). The residual is the tracker's: it scales
bone groups per frame (legs by up to +-15 % within a take), which fixed bones cannot follow; with per-frame
bone lengths the same fit reaches under 1 mm, and fitting the fixed lengths too instead of taking medians
gains nothing.

The giver's legs are not tracked (they move rigidly with the pelvis, feet often below the floor), so
``standing_legs=True`` replaces them with a standing pose and leaves :data:`LEG_KEYPOINTS` out of the fit and
the residual (the hip keypoints stay: they move with the tracked pelvis). The ankles stand straight under the
hip joints, the feet point along the pelvis heading (toe base and toe site on the floor, the ankle
:data:`ANKLE_HEIGHT` above it) and the knees forward. Each leg keeps the tracker's proportions, scaled so that
it is straight and vertical at the take's highest hip. The giver's tracked pelvis rises and falls (5.5 cm
range median, 10 cm at most), so in the other frames the knees bend (31 deg median, 61 deg at most) rather than
the upper body moving: legs held straight with the root set from the floor would move the upper body and the
giving hand with it, doubling the residual (13.8 mm against 6.6 mm on 20 test takes).
"""

from __future__ import annotations

import io
import math
import pickle
import re
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from unimask.data.synthetic import ANKLE_HEIGHT, Clip
from unimask.rotations import matrix_to_sixd, sixd_to_matrix_torch
from unimask.skeleton import Skeleton, fk, fk_torch, h36m_skeleton

__all__ = [
    "FPS",
    "H36M_FROM_KEYPOINTS",
    "KEYPOINTS",
    "LEG_KEYPOINTS",
    "MISSING_JOINTS",
    "SKELETON_FROM_DATASET",
    "SPLITS",
    "CONTACT_DISTANCE",
    "HandoverTake",
    "PersonFit",
    "TakeFileError",
    "contact_frame",
    "fit_person",
    "read_take",
    "split_files",
    "take_clip",
    "to_skeleton_frame",
]

FPS = 30.0

# ZED BODY_34 (Azure Kinect's 32 joints + heels), in file order. "left"/"right" are the person's own sides.
KEYPOINTS = (
    "pelvis", "spine_navel", "spine_chest", "neck",
    "clavicle_left", "shoulder_left", "elbow_left", "wrist_left", "hand_left", "handtip_left", "thumb_left",
    "clavicle_right", "shoulder_right", "elbow_right", "wrist_right", "hand_right", "handtip_right", "thumb_right",
    "hip_left", "knee_left", "ankle_left", "foot_left",
    "hip_right", "knee_right", "ankle_right", "foot_right",
    "head", "nose", "eye_left", "ear_left", "eye_right", "ear_right", "heel_left", "heel_right",
)
_KP = {name: k for k, name in enumerate(KEYPOINTS)}

# --- Files ----------------------------------------------------------------------------------------

_KEYS = {"pose_giver": (len(KEYPOINTS), 3), "pose_receiver": (len(KEYPOINTS), 3), "pose_object": (3,),
         "quat_object": (4,)}
_NAME = re.compile(r"motion_(normal|variation)_(0|[1-9][0-9]*)\.pkl")
_MAX_BYTES = 64 * 2**20  # real takes are under 1 MB; a bigger file is not a take
_QUAT_TOLERANCE = 1e-3


class TakeFileError(ValueError):
    """A take file (or a dataset folder) that cannot be read; the message is one line starting with the path."""


@dataclass(frozen=True, eq=False)
class HandoverTake:
    """One take in the dataset's frame (metres, z up, floor z = 0).

    Attributes:
        name: file stem, e.g. "motion_normal_12".
        kind: "normal" or "variation".
        index: the number in the file name.
        giver, receiver: (T, 34, 3) keypoints [m], :data:`KEYPOINTS` order.
        object_pos: (T, 3) object marker [m].
        object_quat: (T, 4) object orientation, unit quaternion, w first.
        fps: frame rate [Hz].
    """

    name: str
    kind: str
    index: int
    giver: np.ndarray
    receiver: np.ndarray
    object_pos: np.ndarray
    object_quat: np.ndarray
    fps: float = FPS

    @property
    def num_frames(self) -> int:
        return self.object_pos.shape[0]

    @property
    def duration(self) -> float:
        """Length [s]."""
        return self.num_frames / self.fps


def _array_globals() -> dict[tuple[str, str], object]:
    """The only globals a take may name: numpy's array reconstruction, under its numpy 1 and numpy 2 modules."""
    try:
        from numpy._core import multiarray  # numpy >= 2
    except ImportError:  # pragma: no cover - numpy 1.x
        from numpy.core import multiarray
    allowed: dict[tuple[str, str], object] = {("numpy", "ndarray"): np.ndarray, ("numpy", "dtype"): np.dtype}
    for module in ("numpy.core.multiarray", "numpy._core.multiarray"):
        allowed[(module, "_reconstruct")] = multiarray._reconstruct
        allowed[(module, "scalar")] = multiarray.scalar
    return allowed


_ALLOWED_GLOBALS = _array_globals()


class _RefusedGlobal(Exception):
    def __init__(self, module: str, name: str) -> None:
        super().__init__(f"{module}.{name}")


class _ArrayUnpickler(pickle.Unpickler):
    """Unpickles numpy arrays and plain containers; refuses every other global (a pickle can name any callable)."""

    def find_class(self, module: str, name: str) -> object:
        try:
            return _ALLOWED_GLOBALS[(module, name)]
        except KeyError:
            raise _RefusedGlobal(module, name) from None

    def persistent_load(self, pid: object) -> object:
        raise _RefusedGlobal("persistent_id", repr(pid)[:40])


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


def _parse_name(path: Path) -> tuple[str, int]:
    match = _NAME.fullmatch(path.name)
    if match is None:
        raise TakeFileError(f"{path}: file name must be motion_normal_N.pkl or motion_variation_N.pkl")
    return match.group(1), int(match.group(2))


def _unpickle(path: Path) -> object:
    try:
        size = path.stat().st_size
        if size > _MAX_BYTES:
            raise TakeFileError(f"{path}: {size} bytes; a take is a pickle under {_MAX_BYTES // 2**20} MiB")
        data = path.read_bytes()
    except OSError as e:
        raise TakeFileError(f"{path}: cannot read ({_one_line(e.strerror or e)})") from None
    try:
        return _ArrayUnpickler(io.BytesIO(data)).load()
    except _RefusedGlobal as e:
        raise TakeFileError(f"{path}: refused pickle global '{e}'; a take holds numpy arrays only") from None
    except Exception as e:  # a damaged pickle raises almost anything (EOFError, UnpicklingError, ValueError, ...)
        raise TakeFileError(f"{path}: not a readable pickle ({type(e).__name__}: {_one_line(e)[:120]}); "
                            f"expected a pickled dict of numpy arrays") from None


def _check_arrays(path: Path, content: object) -> dict[str, np.ndarray]:
    """The four arrays as float64, or a one-line error saying what was expected."""
    expected = ", ".join(f"{k} (T, {', '.join(map(str, s))})" for k, s in _KEYS.items())
    if not isinstance(content, dict):
        raise TakeFileError(f"{path}: holds a {type(content).__name__}; expected a dict of {expected}")
    if set(content) != set(_KEYS):
        missing, extra = sorted(set(_KEYS) - set(content)), sorted(map(str, set(content) - set(_KEYS)))
        raise TakeFileError(f"{path}: keys missing {missing or 'none'}, unexpected {extra or 'none'}; "
                            f"expected exactly {expected}")
    arrays = {}
    for key, shape in _KEYS.items():
        value = content[key]
        if not (isinstance(value, np.ndarray) and np.issubdtype(value.dtype, np.floating)):
            raise TakeFileError(f"{path}: {key} is a {type(value).__name__} of {getattr(value, 'dtype', '-')}; "
                                f"expected a float array (T, {', '.join(map(str, shape))})")
        if value.ndim != 1 + len(shape) or value.shape[1:] != shape:
            raise TakeFileError(f"{path}: {key} has shape {value.shape}; expected (T, {', '.join(map(str, shape))})")
        arrays[key] = np.array(value, dtype=np.float64)
    frames = {key: a.shape[0] for key, a in arrays.items()}
    if len(set(frames.values())) != 1:
        raise TakeFileError(f"{path}: frame counts differ ({frames}); expected one T for all four arrays")
    if next(iter(frames.values())) < 2:
        raise TakeFileError(f"{path}: {next(iter(frames.values()))} frames; expected at least 2")
    for key, a in arrays.items():
        if not np.isfinite(a).all():
            bad = int((~np.isfinite(a)).reshape(a.shape[0], -1).any(-1).sum())
            raise TakeFileError(f"{path}: {key} has non-finite values in {bad} frames; expected finite values")
    norm_error = np.abs(np.linalg.norm(arrays["quat_object"], axis=-1) - 1.0).max()
    if norm_error > _QUAT_TOLERANCE:
        raise TakeFileError(f"{path}: quat_object rows have norms off 1 by up to {norm_error:.3g}; "
                            f"expected unit quaternions")
    return arrays


def read_take(path: str | Path) -> HandoverTake:
    """Read one take safely (no code in the file can run).

    Raises:
        TakeFileError: a bad file name, an unreadable or hostile pickle, or arrays of the wrong keys, shapes,
            frame counts or values; one line starting with the path.
    """
    path = Path(path)
    kind, index = _parse_name(path)
    arrays = _check_arrays(path, _unpickle(path))
    for a in arrays.values():
        a.setflags(write=False)
    return HandoverTake(path.stem, kind, index, arrays["pose_giver"], arrays["pose_receiver"],
                        arrays["pose_object"], arrays["quat_object"])


# --- Splits ---------------------------------------------------------------------------------------

_SPLIT_RANGES = {"train": ("normal", 0, 720), "val": ("normal", 720, 810), "test": ("normal", 810, 900),
                 "variation": ("variation", 0, 100)}
SPLITS: dict[str, list[str]] = {
    split: [f"motion_{kind}_{i}.pkl" for i in range(start, stop)]
    for split, (kind, start, stop) in _SPLIT_RANGES.items()
}


def split_files(root: str | Path, split: str) -> list[Path]:
    """The files of ``split`` under ``root`` (the ``whole_motions`` folder), in index order.

    Raises:
        TakeFileError: an unknown split, or a root missing any of the split's files.
    """
    if split not in SPLITS:
        raise TakeFileError(f"unknown split {split!r} (root {root}); expected one of {', '.join(SPLITS)}")
    root = Path(root)
    paths = [root / name for name in SPLITS[split]]
    missing = [p.name for p in paths if not p.is_file()]
    if missing:
        raise TakeFileError(f"{root}: split {split!r} needs {len(paths)} files, found {len(paths) - len(missing)} "
                            f"(missing e.g. {missing[0]}); expected the dataset's data/whole_motions folder")
    return paths


# --- The mapping onto Human3.6M -------------------------------------------------------------------

# Dataset (x, y, z) → skeleton (y, z, x): up becomes +y, the giver's facing (+x) becomes +z and the giver's
# left (+y) becomes +x, as in the Human3.6M rest offsets (RightUpLeg at -x). A cyclic permutation: det = +1.
SKELETON_FROM_DATASET = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])


def to_skeleton_frame(points: np.ndarray) -> np.ndarray:
    """(..., 3) dataset-frame points [m] → the skeleton's y-up frame."""
    return np.asarray(points, dtype=np.float64) @ SKELETON_FROM_DATASET.T


def _side_mapping(side: str) -> dict[str, str]:
    cap, letter = side.capitalize(), side[0].upper()
    return {
        f"{cap}Arm": f"shoulder_{side}",  # the shoulder joint (H36M's {cap}Shoulder is the clavicle, on the neck)
        f"{cap}ForeArm": f"elbow_{side}",
        f"{cap}Hand": f"wrist_{side}",
        # The hand's end: the hand tip, not the hand keypoint. Both lie on the forearm line (hand at a third of
        # the wrist-tip distance), so they give the same hand direction; the tip is 154 mm from the wrist
        # (H36M: 100 mm, ratio 1.54), the hand keypoint 52 mm (ratio 0.52), and the tip is the end of the hand.
        f"{letter}_Wrist_End": f"handtip_{side}",
        f"{cap}HandThumb_Site": f"thumb_{side}",  # {cap}HandThumb sits on the wrist (zero offset); its site is the tip
        f"{cap}UpLeg": f"hip_{side}",
        f"{cap}Leg": f"knee_{side}",
        f"{cap}Foot": f"ankle_{side}",
        f"{cap}ToeBase": f"foot_{side}",
    }


# Human3.6M joint → the keypoint at its position. Unused keypoints: spine_navel (halfway along the straight
# pelvis-chest line, where H36M has no joint: its Spine sits on the hips), the clavicles (on the neck-shoulder
# line; H36M's LeftShoulder/RightShoulder sit on the Neck, the same offset from Spine1), nose, eyes, ears and
# heels (no H36M joint).
H36M_FROM_KEYPOINTS: dict[str, str] = {
    "Hips": "pelvis",
    "Spine1": "spine_chest",  # where the neck and the clavicles branch, as the chest does in BODY_34
    "Neck": "neck",
    "Head": "head",
    **_side_mapping("left"),
    **_side_mapping("right"),
}
LEG_KEYPOINTS = tuple(f"{part}_{side}" for side in ("left", "right") for part in ("knee", "ankle", "foot"))


def _missing_joints() -> tuple[str, ...]:
    sk = h36m_skeleton(22)
    return tuple(sk.joint_names[j] for j in sk.predicted if sk.joint_names[j] not in H36M_FROM_KEYPOINTS)


MISSING_JOINTS = _missing_joints()  # Head_Site and the toe-base sites: they follow their parent's rotation


def _bone_keypoints() -> dict[str, tuple[str, str]]:
    """Human3.6M joint → the keypoint pair whose distance is the length of its rest offset."""
    bones = {"Spine1": ("pelvis", "spine_chest"), "Neck": ("spine_chest", "neck"), "Head": ("neck", "head")}
    for side in ("left", "right"):
        cap, letter = side.capitalize(), side[0].upper()
        bones |= {
            f"{cap}Shoulder": ("spine_chest", "neck"),  # the clavicle's root stays on the neck, as in H36M
            f"{cap}Arm": ("neck", f"shoulder_{side}"),
            f"{cap}ForeArm": (f"shoulder_{side}", f"elbow_{side}"),
            f"{cap}Hand": (f"elbow_{side}", f"wrist_{side}"),
            f"{letter}_Wrist_End": (f"wrist_{side}", f"handtip_{side}"),
            f"{cap}HandThumb_Site": (f"wrist_{side}", f"thumb_{side}"),
            f"{cap}UpLeg": ("pelvis", f"hip_{side}"),
            f"{cap}Leg": (f"hip_{side}", f"knee_{side}"),
            f"{cap}Foot": (f"knee_{side}", f"ankle_{side}"),
            f"{cap}ToeBase": (f"ankle_{side}", f"foot_{side}"),
        }
    return bones


_BONES = _bone_keypoints()

# --- The fit --------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class PersonFit:
    """One person fitted onto a per-person Human3.6M tree.

    Attributes:
        clip: the motion at 30 Hz in the skeleton's y-up frame (world position kept: dataset (x, y, z) is
            skeleton (y, z, x)).
        skeleton: the person's tree (Human3.6M names, parents and predicted joints; fitted bone lengths).
        residual_mm: mean distance between fitted joints and their keypoints [mm].
        residual_p95_mm: its 95th percentile [mm].
        bone_lengths: Human3.6M joint name → length of its rest offset [m], for every joint with an offset.
        fitted_joints: the Human3.6M joints the residual is over.
    """

    clip: Clip
    skeleton: Skeleton
    residual_mm: float
    residual_p95_mm: float
    bone_lengths: dict[str, float]
    fitted_joints: tuple[str, ...] = field(default=())


def _check_positions(positions: np.ndarray) -> np.ndarray:
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim != 3 or positions.shape[1:] != (len(KEYPOINTS), 3) or positions.shape[0] < 2:
        raise ValueError(f"positions have shape {positions.shape}; expected (T >= 2, {len(KEYPOINTS)}, 3)")
    if not np.isfinite(positions).all():
        raise ValueError("positions must be finite")
    return positions


def _person_skeleton(keypoints: np.ndarray) -> tuple[Skeleton, dict[str, float]]:
    """The Human3.6M tree with the take's median keypoint distances as bone lengths.

    Unmapped bones keep their direction and H36M length times the person's size ratio (the summed measured
    lengths over the summed H36M lengths of the mapped bones).
    """
    base = h36m_skeleton(22)
    rest = np.linalg.norm(base.offsets, axis=-1)
    measured = {name: float(np.median(np.linalg.norm(keypoints[:, _KP[b]] - keypoints[:, _KP[a]], axis=-1)))
                for name, (a, b) in _BONES.items()}
    spine = base.index("Spine")
    measured["Spine1"] -= rest[spine]  # the pelvis-chest distance spans Spine (0.1 mm) and Spine1
    ratio = sum(measured.values()) / sum(rest[base.index(n)] for n in measured)
    lengths = rest * ratio
    for name, length in measured.items():
        lengths[base.index(name)] = max(length, 1e-3)
    return _with_lengths(base, lengths)


def _with_lengths(base: Skeleton, lengths: np.ndarray) -> tuple[Skeleton, dict[str, float]]:
    rest = np.linalg.norm(base.offsets, axis=-1)
    directions = np.divide(base.offsets, rest[:, None], out=np.zeros_like(base.offsets), where=rest[:, None] > 0)
    skeleton = Skeleton("h36m", base.joint_names, base.parents, directions * lengths[:, None], base.predicted)
    bone_lengths = {name: float(lengths[j]) for j, name in enumerate(base.joint_names) if rest[j] > 0}
    return skeleton, bone_lengths


# Analytic initial guess ---------------------------------------------------------------------------

_X, _Y, _Z = np.eye(3)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _rotate(rot: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("...ij,...j->...i", rot, v)


def _triad(rest_a: np.ndarray, rest_b: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(T, 3, 3) rotation taking ``rest_a`` exactly onto ``a`` and ``rest_b`` as close as it can onto ``b``."""

    def frame(u: np.ndarray, w: np.ndarray) -> np.ndarray:
        e1 = _unit(u)
        e2 = _unit(w - np.sum(w * e1, -1, keepdims=True) * e1)
        return np.stack([e1, e2, np.cross(e1, e2)], -1)

    rest = frame(*np.broadcast_arrays(rest_a, rest_b))
    return frame(a, b) @ np.swapaxes(rest, -1, -2)


def _min_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(T, 3, 3) smallest rotation taking unit vectors ``a`` onto ``b`` (Rodrigues; any axis when opposite)."""
    a, b = np.broadcast_arrays(_unit(a), _unit(b))
    axis = np.cross(a, b)
    sin, cos = np.linalg.norm(axis, axis=-1), np.sum(a * b, -1)
    fallback = np.cross(a, np.where(np.abs(a[..., :1]) < 0.9, _X, _Y))  # a perpendicular, for a ≈ -b
    axis = _unit(np.where((sin < 1e-9)[..., None], fallback, axis))
    angle = np.arctan2(sin, cos)
    k = np.zeros(axis.shape + (3,))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -axis[..., 2], axis[..., 1], -axis[..., 0]
    k = k - np.swapaxes(k, -1, -2)
    s, c = np.sin(angle)[..., None, None], np.cos(angle)[..., None, None]
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


def _guess_rules(sk: Skeleton, kp: dict[str, np.ndarray]):
    """Per joint name, a function (parent global rotation, joint position) → the joint's global rotation, and
    the dict of global rotations the rules read (filled in tree order by :func:`_initial_guess`)."""

    def swing(child: str, target: str):
        offset = sk.offsets[sk.index(child)]

        def rule(parent_rot, pos):
            local_target = _rotate(np.swapaxes(parent_rot, -1, -2), kp[target] - pos)
            return parent_rot @ _min_rotation(offset, local_target)

        return rule

    def limb(child: str, middle: str, end: str, fold_rest: np.ndarray, reference: str):
        """Upper arm or thigh: the bone onto the ``middle`` keypoint, turned so that the lower bone (towards
        ``end``) folds towards ``fold_rest`` about local x; a straight limb folds towards ``fold_rest`` in the
        ``reference`` joint's frame (chest or pelvis), which the 0.1 weight leaves negligible once bent."""
        offset = sk.offsets[sk.index(child)]

        def rule(parent_rot, pos):
            fold = _unit(kp[end] - kp[middle]) + 0.1 * _rotate(globals_[sk.index(reference)], fold_rest)
            return _triad(offset, fold_rest, kp[middle] - pos, fold)

        return rule

    def triad(rest_a, target_a, rest_b, target_b):
        return lambda parent_rot, pos: _triad(rest_a, rest_b, target_a(pos), target_b(pos))

    globals_: dict[int, np.ndarray] = {}
    rules = {
        # The hip line exact, the spine as close as it goes (the Spine joint takes up the rest).
        "Hips": triad(_X, lambda p: kp["hip_left"] - kp["hip_right"], _Y, lambda p: kp["spine_chest"] - p),
        "Spine": swing("Spine1", "spine_chest"),
        "Spine1": triad(_Y, lambda p: kp["neck"] - p, _X, lambda p: kp["shoulder_left"] - kp["shoulder_right"]),
        "Neck": swing("Head", "head"),
    }
    for side in ("left", "right"):
        cap = side.capitalize()
        rules |= {
            f"{cap}Shoulder": swing(f"{cap}Arm", f"shoulder_{side}"),
            # The forearm folds towards local +z (forward in the hanging arm), the shin towards -z (backward).
            f"{cap}Arm": limb(f"{cap}ForeArm", f"elbow_{side}", f"wrist_{side}", _Z, "Spine1"),
            f"{cap}ForeArm": swing(f"{cap}Hand", f"wrist_{side}"),
            f"{cap}Hand": triad(_Y, lambda p, s=side: kp[f"handtip_{s}"] - p, _Z,
                                lambda p, s=side: kp[f"thumb_{s}"] - p),
            f"{cap}HandThumb": swing(f"{cap}HandThumb_Site", f"thumb_{side}"),
            f"{cap}UpLeg": limb(f"{cap}Leg", f"knee_{side}", f"ankle_{side}", -_Z, "Hips"),
            f"{cap}Leg": swing(f"{cap}Foot", f"ankle_{side}"),
            f"{cap}Foot": swing(f"{cap}ToeBase", f"foot_{side}"),
        }
    return rules, globals_


def _initial_guess(sk: Skeleton, keypoints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T, J, 3, 3) local rotations and (T, 3) root from bone directions; joints without a rule keep identity."""
    kp = {name: keypoints[:, k] for k, name in enumerate(KEYPOINTS)}
    rules, globals_ = _guess_rules(sk, kp)
    frames = keypoints.shape[0]
    root = kp["pelvis"] - sk.offsets[0]
    local = np.tile(np.eye(3), (frames, sk.num_joints, 1, 1))
    positions: dict[int, np.ndarray] = {}
    for j, (name, p) in enumerate(zip(sk.joint_names, sk.parents)):
        parent_rot = globals_[p] if p >= 0 else np.tile(np.eye(3), (frames, 1, 1))
        positions[j] = root + sk.offsets[j] if p < 0 else positions[p] + _rotate(globals_[p], sk.offsets[j])
        globals_[j] = rules[name](parent_rot, positions[j]) if name in rules else parent_rot
        local[:, j] = np.swapaxes(parent_rot, -1, -2) @ globals_[j]
    return local, root


# Least-squares refinement -------------------------------------------------------------------------


def _ancestors(sk: Skeleton, joints: list[int]) -> list[int]:
    """Joints whose rotation moves any of ``joints`` (their strict ancestors), in tree order."""
    found: set[int] = set()
    for j in joints:
        p = sk.parents[j]
        while p >= 0:
            found.add(p)
            p = sk.parents[p]
    return sorted(found)


def _refine(sk: Skeleton, local: np.ndarray, root: np.ndarray, joints: list[int], targets: np.ndarray,
            iterations: int) -> tuple[np.ndarray, np.ndarray]:
    """L-BFGS on the 6D rotations of the joints that move ``joints`` and the root, towards (T, N, 3) ``targets``."""
    active = _ancestors(sk, joints)
    fixed = torch.from_numpy(local.copy())
    sixd = torch.from_numpy(np.ascontiguousarray(matrix_to_sixd(local[:, active]))).requires_grad_(True)
    root_t = torch.from_numpy(root.copy()).requires_grad_(True)
    target_t = torch.from_numpy(targets)
    optimizer = torch.optim.LBFGS([sixd, root_t], lr=1.0, max_iter=iterations, history_size=20,
                                  tolerance_grad=1e-12, tolerance_change=1e-16, line_search_fn="strong_wolfe")
    scale = 1e4 / targets.shape[0]  # squared cm per frame: keeps the loss near 1 whatever the take's length

    def closure() -> torch.Tensor:
        optimizer.zero_grad()
        rot = _scatter(fixed, active, sixd_to_matrix_torch(sixd))
        error = fk_torch(sk, rot, root_t)[:, joints] - target_t
        loss = scale * error.square().sum()
        loss.backward()
        return loss

    with _one_thread():
        optimizer.step(closure)
    with torch.no_grad():
        rot = _scatter(fixed, active, sixd_to_matrix_torch(sixd))
    return rot.numpy(), root_t.detach().numpy()


@contextmanager
def _one_thread():
    """Run torch on one thread: the fit's tensors are tiny, and extra threads only contend (10x slower on a
    busy two-core machine)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def _scatter(fixed: torch.Tensor, active: list[int], rotations: torch.Tensor) -> torch.Tensor:
    """(T, J, 3, 3) ``fixed`` with the ``active`` joints replaced by (T, A, 3, 3) ``rotations``."""
    columns = list(fixed.unbind(1))
    for i, j in enumerate(active):
        columns[j] = rotations[:, i]
    return torch.stack(columns, 1)


def fit_person(positions: np.ndarray, *, standing_legs: bool = False, name: str = "person",
               iterations: int = 60) -> PersonFit:
    """Fit one person's keypoints with the Human3.6M tree (see the module docstring).

    Args:
        positions: (T, 34, 3) keypoints in the dataset frame [m] (z up), :data:`KEYPOINTS` order.
        standing_legs: replace the legs with a standing pose and leave :data:`LEG_KEYPOINTS` out (the giver).
        name: the clip's name.
        iterations: L-BFGS iterations over the whole take.

    Returns:
        The fit; its clip is at 30 Hz in the skeleton's y-up frame.
    """
    keypoints = to_skeleton_frame(_check_positions(positions))
    skeleton, bone_lengths = _person_skeleton(keypoints)
    fitted = [n for n, k in H36M_FROM_KEYPOINTS.items() if not (standing_legs and k in LEG_KEYPOINTS)]
    joints = [skeleton.index(n) for n in fitted]
    targets = keypoints[:, [_KP[H36M_FROM_KEYPOINTS[n]] for n in fitted]]
    local, root = _initial_guess(skeleton, keypoints)
    local, root = _refine(skeleton, local, root, joints, targets, iterations)
    meta = {"source": "Dynamic Human-to-Human Handover Dataset", "legs": "fitted to the tracked legs"}
    if standing_legs:
        skeleton, bone_lengths, local = _stand(skeleton, local, root)
        meta["legs"] = "standing pose (the giver's legs are not tracked)"
    error_mm = 1000.0 * np.linalg.norm(fk(skeleton, local, root)[:, joints] - targets, axis=-1)
    residual, p95 = float(error_mm.mean()), float(np.percentile(error_mm, 95))
    meta |= {"residual_mm": residual, "residual_p95_mm": p95, "frame": "skeleton y-up; dataset (x, y, z) = (y, z, x)"}
    clip = Clip(name, skeleton, FPS, local, root, meta=meta)
    return PersonFit(clip, skeleton, residual, p95, bone_lengths, tuple(fitted))


# Standing legs ------------------------------------------------------------------------------------


def _ry(angle: np.ndarray) -> np.ndarray:
    c, s, zero, one = np.cos(angle), np.sin(angle), np.zeros_like(angle), np.ones_like(angle)
    return np.stack([np.stack([c, zero, s], -1), np.stack([zero, one, zero], -1), np.stack([-s, zero, c], -1)], -2)


def _rx(angle: np.ndarray) -> np.ndarray:
    c, s, zero, one = np.cos(angle), np.sin(angle), np.zeros_like(angle), np.ones_like(angle)
    return np.stack([np.stack([one, zero, zero], -1), np.stack([zero, c, -s], -1), np.stack([zero, s, c], -1)], -2)


def _global_rotations(sk: Skeleton, local: np.ndarray) -> np.ndarray:
    glob = np.empty_like(local)
    for j, p in enumerate(sk.parents):
        glob[:, j] = local[:, j] if p < 0 else glob[:, p] @ local[:, j]
    return glob


def _stand(sk: Skeleton, local: np.ndarray, root: np.ndarray) -> tuple[Skeleton, dict[str, float], np.ndarray]:
    """Standing legs under a fitted upper body: ankles under the hip joints, toes on the floor, knees forward.

    The thigh, shin and foot keep the tracker's proportions, scaled so that the leg is straight at the take's
    highest hip joint (then no frame needs the root moved); lower hips bend the knees (two-link IK).
    Returns the new skeleton, bone lengths and local rotations; the root is unchanged.
    """
    pos, glob = fk(sk, local, root), _global_rotations(sk, local)
    forward = _rotate(glob[:, 0], _Z)
    yaw = np.arctan2(forward[:, 0], forward[:, 2])  # heading of the pelvis about +y
    hips = {side: sk.index(f"{side}UpLeg") for side in ("Left", "Right")}
    lengths = np.linalg.norm(sk.offsets, axis=-1)
    for side, hip in hips.items():
        bones = [sk.index(f"{side}{part}") for part in ("Leg", "Foot", "ToeBase")]
        reach = float(pos[:, hip, 1].max()) - ANKLE_HEIGHT  # hip to ankle when straight at the highest hip
        lengths[bones] *= max(reach, 0.1) / (lengths[bones[0]] + lengths[bones[1]])
    skeleton, bone_lengths = _with_lengths(h36m_skeleton(22), lengths)
    local = local.copy()
    for side, hip in hips.items():
        thigh, shin = lengths[sk.index(f"{side}Leg")], lengths[sk.index(f"{side}Foot")]
        toe = lengths[sk.index(f"{side}ToeBase")]
        drop = np.clip(pos[:, hip, 1] - ANKLE_HEIGHT, 1e-3, thigh + shin)  # hip above the ankle [m]
        thigh_tilt = np.arccos(np.clip((thigh**2 + drop**2 - shin**2) / (2 * thigh * drop), -1.0, 1.0))
        shin_tilt = np.arccos(np.clip((shin**2 + drop**2 - thigh**2) / (2 * shin * drop), -1.0, 1.0))
        pitch = math.asin(min(1.0, ANKLE_HEIGHT / toe))  # toe base on the floor, ankle ANKLE_HEIGHT above it
        heading = _ry(yaw)
        # Thigh forward by thigh_tilt (Rx(-a) tilts -y towards +z); the knee folds by the sum of both tilts.
        local[:, hip] = np.swapaxes(glob[:, 0], -1, -2) @ heading @ _rx(-thigh_tilt)
        local[:, sk.index(f"{side}Leg")] = _rx(thigh_tilt + shin_tilt)
        local[:, sk.index(f"{side}Foot")] = _rx(pitch - shin_tilt)
        local[:, sk.index(f"{side}ToeBase")] = _rx(np.full_like(yaw, -pitch))  # toes level on the floor
    return skeleton, bone_lengths, local


# --- Takes as clips, contact ----------------------------------------------------------------------

_ROLES = {"giver": True, "receiver": False}
CONTACT_DISTANCE = 0.2  # [m], see contact_frame


def take_clip(take: HandoverTake, role: str) -> PersonFit:
    """Fit the giver (standing legs) or the receiver of ``take``; the clip is named ``<take>_<role>``, and the
    receiver's clip has a "contact" event [s] when :func:`contact_frame` finds one."""
    if role not in _ROLES:
        raise ValueError(f"unknown role {role!r}; expected one of {', '.join(_ROLES)}")
    fit = fit_person(getattr(take, role), standing_legs=_ROLES[role], name=f"{take.name}_{role}")
    contact = contact_frame(take) if role == "receiver" else None
    if contact is None:
        return fit
    return replace(fit, clip=replace(fit.clip, events={"contact": contact / take.fps}))


def contact_frame(take: HandoverTake, *, distance: float = CONTACT_DISTANCE) -> int | None:
    """First frame the receiver's right hand (hand or hand-tip keypoint) is within ``distance`` [m] of the
    object marker, or None if it never is.

    The marker is not where hands hold the object (it sits 0.28 m from the giver's hand): the closest approach
    over a normal take is 0.08 m median (5-95 %: 0.035-0.15 m, at most 0.36 m), and it often comes after the
    handover, while the receiver carries the object. 0.2 m gives a contact time of 1.93 s median over the normal
    takes (3.9 s over the variations), the hand at 1.3 m/s and the object at 0.5 m/s then; 3 % of the normal
    takes (1 % of the variations) never come that close and give None. Numbers from
    ``python -c "from unimask.data.dynamic_handover import _contact_report; _contact_report()"``.
    """
    hands = take.receiver[:, [_KP["hand_right"], _KP["handtip_right"]]]
    gap = np.linalg.norm(hands - take.object_pos[:, None], axis=-1).min(-1)
    close = np.flatnonzero(gap < distance)
    return int(close[0]) if close.size else None


def _report(root: str | Path | None = None, split: str = "test", takes: int = 20) -> None:
    """Print the fit residuals, the fit time and the contact times quoted in the docstrings (one CPU thread)."""
    import time

    root = Path(root or Path.home() / "datasets" / "dynamic_handover" / "data" / "whole_motions")
    stats: dict[str, list[tuple[float, float, float]]] = {"giver": [], "receiver": []}
    contacts = []
    for path in split_files(root, split)[:takes]:
        take = read_take(path)
        for role, rows in stats.items():
            start = time.perf_counter()
            fit = take_clip(take, role)
            rows.append((fit.residual_mm, fit.residual_p95_mm, (time.perf_counter() - start) * 120 / take.num_frames))
        contacts.append(contact_frame(take))
    for role, rows in stats.items():
        mean, p95, seconds = np.mean(rows, 0)
        print(f"{split} ({len(rows)} takes) {role}: residual {mean:.1f} mm mean, {p95:.1f} mm p95; {seconds:.2f} s "
              f"per 120 frames")
    found = [c / FPS for c in contacts if c is not None]
    print(f"contact within {CONTACT_DISTANCE} m: {len(found)}/{len(contacts)} takes, median {np.median(found):.2f} s")


def _contact_report(root: str | Path | None = None) -> None:
    """Print the closest hand-marker approach and the contact times quoted in :func:`contact_frame`."""
    root = Path(root or Path.home() / "datasets" / "dynamic_handover" / "data" / "whole_motions")
    for label, splits in (("normal", ("train", "val", "test")), ("variation", ("variation",))):
        closest, contacts = [], []
        for path in [p for split in splits for p in split_files(root, split)]:
            take = read_take(path)
            hands = take.receiver[:, [_KP["hand_right"], _KP["handtip_right"]]]
            closest.append(np.linalg.norm(hands - take.object_pos[:, None], axis=-1).min())
            contacts.append(contact_frame(take))
        found = [c / FPS for c in contacts if c is not None]
        low, median, high, top = np.percentile(closest, [5, 50, 95, 100])
        print(f"{label}: closest approach {median:.3f} m median (5-95 %: {low:.3f}-{high:.3f}, max {top:.3f}); "
              f"contact within {CONTACT_DISTANCE} m in {len(found)}/{len(contacts)} takes, {np.median(found):.2f} s "
              f"median")

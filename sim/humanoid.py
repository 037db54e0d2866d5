"""A humanoid robot by MJCF path as the teleoperation target (e.g. Unitree G1 from MuJoCo Menagerie).

The teleop task drives its avatar through keypoint sites (pelvis, chest, neck, head and per side hip,
knee, foot (ankle), shoulder, elbow, hand (wrist)), the pelvis held by a weld to the mocap body
"avatar_anchor". A humanoid loaded by path gets the same: :func:`humanoid_scene_spec` attaches the file
(names prefixed "humanoid/"), puts the keypoint sites on the bodies a keypoint table names (at the body's
origin, which is its joint's centre, plus an offset), adds the anchor and the weld, and makes it follow the
built-in avatar's conventions: geoms in group 4 with ``contype`` = 0 and ``conaffinity`` = 1 (they touch
the scene, never each other or the human) and ``gravcomp`` = 1 on every body (a puppet: gravity does not pull
the limbs off their targets; balance is not what the teleop benchmark measures).

The keypoint table of a robot is a fact about its model (body names and joint centres). Built in:
:data:`HUMANOID_KEYPOINTS` ``["g1"]`` for Menagerie's ``unitree_g1/g1.xml``.

    spec = humanoid_scene_spec("~/robots/unitree_g1/g1.xml", "g1")
"""

from __future__ import annotations

import os
from pathlib import Path

import mujoco

from sim.assets import load_scene_spec

__all__ = ["HUMANOID_KEYPOINTS", "HUMANOID_PREFIX", "humanoid_file", "humanoid_scene_spec"]

HUMANOID_PREFIX = "humanoid/"
_AVATAR_GEOM_GROUP = 4

# keypoint site → (body, offset in the body's frame [m]). G1: the hip, knee, ankle, shoulder, elbow and wrist
# joint centres are their link frames' origins; the mid-hip point lies 0.133 m below the pelvis frame, the
# neck 0.245 m and the head centre about 0.36 m above the torso frame (the waist joints' centre).
HUMANOID_KEYPOINTS: dict[str, dict[str, tuple[str, tuple[float, float, float]]]] = {
    "g1": {
        "pelvis": ("pelvis", (0.0, 0.0, -0.133)),
        "chest": ("torso_link", (0.0, 0.0, 0.05)),
        "neck": ("torso_link", (0.004, 0.0, 0.245)),
        "head": ("torso_link", (0.02, 0.0, 0.36)),
        **{f"{side}_{part}": (f"{side}_{link}", (0.0, 0.0, 0.0)) for side in ("left", "right")
           for part, link in (("hip", "hip_roll_link"), ("knee", "knee_link"), ("foot", "ankle_roll_link"),
                              ("shoulder", "shoulder_roll_link"), ("elbow", "elbow_link"),
                              ("hand", "wrist_roll_link"))},
    },
}


def humanoid_file(path: str | Path, keypoints: str) -> Path:
    """The humanoid's file, checked once (a scenario does this when it loads): it exists, compiles and has
    every body its keypoint table names.

    Raises:
        ValueError: a missing file, an unknown table, a body the file lacks (listing the file's bodies).
    """
    file = _resolve(path)
    _keypoint_spec(file, keypoints)
    try:
        mujoco.MjModel.from_xml_path(str(file))
    except ValueError as err:
        raise ValueError(f"avatar_mjcf {str(file)!r} does not load: {str(err).splitlines()[0]}") from err
    return file


def _resolve(path: str | Path) -> Path:
    file = Path(os.path.expandvars(str(path))).expanduser().resolve()
    if not file.is_file():
        raise ValueError(f"avatar_mjcf {str(path)!r}: no such file")
    return file


def _keypoint_spec(file: Path, keypoints: str) -> mujoco.MjSpec:
    """The file parsed (not compiled), with every body of the keypoint table present."""
    if keypoints not in HUMANOID_KEYPOINTS:
        raise ValueError(f"avatar_keypoints must be one of {', '.join(HUMANOID_KEYPOINTS)}, got {keypoints!r}")
    try:
        spec = mujoco.MjSpec.from_file(str(file))
    except ValueError as err:
        raise ValueError(f"avatar_mjcf {str(file)!r} does not load: {str(err).splitlines()[0]}") from err
    bodies = [b.name for b in spec.bodies]
    missing = sorted({body for body, _ in HUMANOID_KEYPOINTS[keypoints].values()} - set(bodies))
    if missing:
        raise ValueError(f"avatar_keypoints {keypoints!r} needs bodies {', '.join(missing)} that {file.name} lacks; "
                         f"it has: {', '.join(bodies)}")
    return spec


def humanoid_scene_spec(path: str | Path, keypoints: str = "g1") -> mujoco.MjSpec:
    """The scene with the humanoid at the world origin as the teleop avatar (see the module docstring)."""
    file = _resolve(path)
    robot = _keypoint_spec(file, keypoints)  # parsed once per scene, compiled with it
    robot.nkey = 0
    for geom in robot.geoms:
        geom.group = _AVATAR_GEOM_GROUP
        geom.contype, geom.conaffinity = 0, 1
    for body in robot.bodies:
        body.gravcomp = 1.0
    root = robot.worldbody.first_body()
    root_name, root_pos = root.name, list(root.pos)
    scene = load_scene_spec(None)
    scene.worldbody.add_frame().attach_body(root, HUMANOID_PREFIX, "")
    for site, (body, offset) in HUMANOID_KEYPOINTS[keypoints].items():  # unprefixed, like the avatar's sites
        scene.body(HUMANOID_PREFIX + body).add_site(name=site, pos=list(offset), size=[0.02, 0, 0], group=3,
                                                    rgba=[0.2, 0.6, 1.0, 0.6])
    scene.worldbody.add_body(name="avatar_anchor", mocap=True, pos=root_pos)
    scene.add_equality(name="avatar_root", type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY,
                       name1="avatar_anchor", name2=HUMANOID_PREFIX + root_name,
                       data=[0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 1, 0], solref=[0.01, 1.0])
    scene.modelname = f"testbed_{file.stem}"
    return scene

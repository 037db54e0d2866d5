"""The testbed's MJCF assets and how they combine: scene, 7-DoF arm, avatar.

Files (in :data:`ASSETS_DIR`): ``scene.xml`` (floor, table, light, the fixed "perception" camera),
``arm7.xml`` (7-DoF arm with a parallel gripper, site "ee") and ``avatar.xml`` (a 1.69 m humanoid for
whole-body retargeting). Each file compiles on its own; :func:`load_scene_spec` puts one robot into the
scene and returns a ``mujoco.MjSpec`` that callers may extend (e.g. :func:`sim.human.attach_human`) before
compiling.

World frame: z up, metres; the human area is around the origin, a human there faces +x.

Geom groups and collision bits (``contype`` / ``conaffinity``; a pair collides when
``(contype_a & conaffinity_b) | (contype_b & conaffinity_a)`` is non-zero):

======  =====  =======  ===========  ===============================================
geoms   group  contype  conaffinity  collides with
======  =====  =======  ===========  ===============================================
scene   0      1        1            robot, avatar
robot   1      1        3            scene, itself (links 3+ apart), human (contype 2)
human   2      2        0            robot only (built by :mod:`sim.human`)
avatar  4      0        1            scene, robot; never itself, never a human
======  =====  =======  ===========  ===============================================

How a robot is combined with the scene: its MJCF is merged into the scene's document (assets, defaults,
contact exclusions, equalities, actuators, keyframes appended; its bodies placed in the scene's
mount frame), as an ``<include>`` would, so every name stays as written in the robot's file ("ee",
"finger_left", ...). ``MjSpec.attach`` would need a name prefix, which would rename them.

A robot by MJCF path (:func:`sim.mjcf_robot.mjcf_robot`) is attached instead, its names prefixed
"robot/" (:mod:`sim.mjcf_robot`).

Robot mounts: "arm7" stands on the table edge at the scene frame "robot_mount" (x = 1.10 m, z = 0.75 m,
turned to face the human, -x); "avatar" stands at the world origin (its pelvis is then driven through
the mocap body "avatar_anchor").
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco

from sim.mjcf_robot import MJCF_PREFIX, attach_mjcf, mjcf_robot, normalise_robot_spec
from sim.panda import build_panda_spec, panda_xml
from sim.robot_adapter import ARM7, DEFAULT_ROBOT, PANDA, ROBOT_ADAPTERS, MjcfSource, RobotAdapter

__all__ = [
    "ARM7",
    "PANDA",
    "ASSETS_DIR",
    "DEFAULT_ROBOT",
    "MJCF_PREFIX",
    "MjcfSource",
    "ROBOT_ADAPTERS",
    "RobotAdapter",
    "ROBOTS",
    "arm_spec",
    "asset_path",
    "avatar_spec",
    "load_scene_spec",
    "mjcf_robot",
    "normalise_robot_spec",
    "robot_spec",
    "scene_xml",
]

ASSETS_DIR = Path(__file__).resolve().parents[1] / "assets"


ROBOTS = ("arm7", "panda", "avatar")
_FILES = {"scene": "scene.xml", "arm7": "arm7.xml", "avatar": "avatar.xml"}
_MOUNT_FRAME = {"arm7": "robot_mount", "panda": "robot_mount", "avatar": None}  # None: the world origin
# Top-level sections whose children are appended when a robot document is merged into the scene.
_MERGED_SECTIONS = ("asset", "default", "contact", "equality", "tendon", "actuator", "sensor", "keyframe")


def asset_path(name: str) -> Path:
    """Path of an asset file by short name ("scene", "arm7", "avatar").

    Raises:
        ValueError: for an unknown name (the message lists the valid ones).
    """
    if name not in _FILES:
        raise ValueError(f"unknown asset {name!r}; expected one of {', '.join(_FILES)}")
    return ASSETS_DIR / _FILES[name]


def arm_spec() -> mujoco.MjSpec:
    """The 7-DoF arm alone (base at the origin, z up), as a fresh spec."""
    return mujoco.MjSpec.from_file(str(asset_path("arm7")))


def avatar_spec() -> mujoco.MjSpec:
    """The avatar alone (standing at the origin, facing +x), as a fresh spec."""
    return mujoco.MjSpec.from_file(str(asset_path("avatar")))


def robot_spec(robot: str) -> mujoco.MjSpec:
    """A robot alone by name ("arm7", "panda" or "avatar"), as a fresh spec.

    Raises:
        ValueError: for an unknown robot (the message lists the valid ones).
    """
    _check_robot(robot)
    if robot == "panda":
        return build_panda_spec()
    return mujoco.MjSpec.from_file(str(asset_path(robot)))


def scene_xml(robot: str | None = "arm7") -> str:
    """The MJCF text of the scene with ``robot`` merged in (None: the bare scene)."""
    scene = ET.parse(asset_path("scene")).getroot()
    if robot is not None:
        _check_robot(robot)
        _merge_robot(scene, _robot_document(robot), _MOUNT_FRAME[robot])
    return ET.tostring(scene, encoding="unicode")


def load_scene_spec(robot: str | RobotAdapter | None = "arm7") -> mujoco.MjSpec:
    """The scene with one robot in it, as a fresh spec (compile it with ``spec.compile()``).

    Args:
        robot: "arm7" or "panda" (on the table, facing the human area), "avatar" (at the origin), an adapter
            (a built-in's, or one from :func:`mjcf_robot`, whose file is attached with the prefix "robot/"),
            or None (no robot).

    Returns:
        A spec whose names are those of the asset files; the robot keeps its keyframes.

    Raises:
        ValueError: for an unknown robot (the message lists the valid ones).
    """
    if isinstance(robot, RobotAdapter):
        if robot.source is None:
            return load_scene_spec(robot.robot)
        spec = mujoco.MjSpec.from_string(scene_xml(None))
        attach_mjcf(spec, robot)
        spec.modelname = f"testbed_{robot.robot}"
        return spec
    spec = mujoco.MjSpec.from_string(scene_xml(robot))
    spec.modelname = "testbed" if robot is None else f"testbed_{robot}"
    return spec


def _robot_document(robot: str) -> ET.Element:
    """The robot's MJCF document: a file in assets/, or the Panda built from its published kinematics."""
    if robot == "panda":
        return ET.fromstring(panda_xml())
    return ET.parse(asset_path(robot)).getroot()


def _check_robot(robot: str) -> None:
    if robot not in ROBOTS:
        raise ValueError(f"unknown robot {robot!r}; expected one of {', '.join(ROBOTS)} (or None for no robot)")


def _merge_robot(scene: ET.Element, robot: ET.Element, mount_frame: str | None) -> None:
    """Append the robot document's sections to the scene's and put its bodies under the mount frame."""
    for tag in _MERGED_SECTIONS:
        source = robot.find(tag)
        if source is None:
            continue
        target = scene.find(tag)
        if target is None:
            target = ET.SubElement(scene, tag)
        target.extend(list(source))
    parent = scene.find("worldbody")
    if mount_frame is not None:
        frames = {f.get("name"): f for f in parent.iter("frame")}
        if mount_frame not in frames:
            raise ValueError(f"scene has no frame {mount_frame!r}; frames: {', '.join(map(str, frames))}")
        parent = frames[mount_frame]
    parent.extend(list(robot.find("worldbody")))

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

A robot by MJCF path (:func:`mjcf_robot`, ``[robot] mjcf = "PATH"`` in a scenario) is attached instead
(``MjsFrame.attach_body``, so its meshes, defaults and keyframes come along) with every name prefixed
"robot/", after :func:`normalise_robot_spec` has made it follow the table above: every geom in group 1
(so every robot geom blocks a line of sight; Menagerie files keep collision meshes in group 3, which the
ray casts skip), collision geoms ``contype`` = 1, ``conaffinity`` = 3 (Menagerie's 1/1 would never touch
the human), unnamed geoms named after their body.

Robot mounts: "arm7" stands on the table edge at the scene frame "robot_mount" (x = 1.10 m, z = 0.75 m,
turned to face the human, -x); "avatar" stands at the world origin (its pelvis is then driven through
the mocap body "avatar_anchor").
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import mujoco

from sim.panda import PANDA_LIMITS, build_panda_spec, panda_xml

__all__ = [
    "ARM7",
    "PANDA",
    "ASSETS_DIR",
    "DEFAULT_ROBOT",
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


@dataclass(frozen=True)
class RobotAdapter:
    """The parts of a manipulator a task uses, by name: the tasks never name a robot's parts themselves.

    Attributes:
        robot: the robot in :func:`load_scene_spec`.
        base_body: the body at the robot's base (its subtree is the robot: safety, contacts, line of sight).
        ee_site: the grasp point between the fingers, the IK target.
        finger_geoms: the geoms whose contact with an object counts as holding it; the gap between two
            fingers' geoms is the gripper's opening, whatever moves the fingers (slides or a hinge linkage).
        velocity_limits: the arm joints' velocity limits [rad/s], root first (empty: none declared).
        elliptic_friction: simulate with MuJoCo's elliptic friction cone and ``impratio`` = 10, its advice for
            grasping (without it, heavy objects creep through the Panda's pads); arm7 keeps the pyramidal cone
            its results were measured with.
        gripper_actuator: one actuator that drives all fingers (e.g. Menagerie's tendon actuator); "" when each
            driven finger joint has a position actuator of its own (the built-ins).
        gripper_ctrl: that actuator's (open, closed) control values.
        source: where a robot loaded by path comes from (None for the built-ins).
    """

    robot: str
    base_body: str
    ee_site: str
    finger_geoms: tuple[str, ...]
    velocity_limits: tuple[float, ...] = ()
    elliptic_friction: bool = False
    gripper_actuator: str = ""
    gripper_ctrl: tuple[float, ...] = ()
    source: MjcfSource | None = None

    def check(self, model: mujoco.MjModel) -> None:
        """Raise ValueError naming the first part this adapter names that ``model`` lacks (listing what it has)."""
        kinds = (("base_body", mujoco.mjtObj.mjOBJ_BODY, model.nbody, (self.base_body,)),
                 ("ee_site", mujoco.mjtObj.mjOBJ_SITE, model.nsite, (self.ee_site,)),
                 ("finger_geoms", mujoco.mjtObj.mjOBJ_GEOM, model.ngeom, self.finger_geoms),
                 ("gripper_actuator", mujoco.mjtObj.mjOBJ_ACTUATOR, model.nu,
                  (self.gripper_actuator,) if self.gripper_actuator else ()))
        for key, obj, count, names in kinds:
            for name in names:
                if mujoco.mj_name2id(model, obj, name) < 0:
                    raise ValueError(f"robot {self.robot!r}: {key} {name!r} is not in the model; "
                                     f"{_kind(obj)}s: {', '.join(_names(model, obj, count))}")

    def configure(self, model: mujoco.MjModel) -> None:
        """Apply the robot's simulation options to a compiled scene."""
        if self.elliptic_friction:
            model.opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
            model.opt.impratio = 10.0


@dataclass(frozen=True)
class MjcfSource:
    """A robot file and how it is placed: the parts of :class:`RobotAdapter` that only loading needs.

    Attributes:
        path: the MJCF file (absolute).
        ee_body: the body that carries the added end-effector site ("" when the file names a site).
        ee_offset_m: that site's position in ``ee_body`` [m].
        mount_pos: the base's world position [m]; None: the scene's "robot_mount" frame on the table edge.
        mount_yaw_deg: the base's heading about +z [deg] with ``mount_pos`` (0 faces +x).
        gripper_gain_scale: factor on the gripper actuator's gain and bias (its stiffness and damping; the position
            it servos to stays), e.g. 20 for Menagerie's Panda, whose gripper squeezes a 5 cm object with about
            1 N per finger where the real hand gives 70 N (a known limit of that file: mujoco_menagerie#9).
        finger_solref, finger_solimp: contact parameters for the finger geoms (MuJoCo's geom ``solref``
            (time constant [s], damping ratio) and the first three of ``solimp``); None keeps the file's.
            Stiffer finger contacts stop a held object creeping out of small pads over a long carry (MuJoCo's
            soft contacts let a sustained load slip slowly).
    """

    path: str
    ee_body: str = ""
    ee_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mount_pos: tuple[float, float, float] | None = None
    mount_yaw_deg: float = 0.0
    gripper_gain_scale: float = 1.0
    finger_solref: tuple[float, float] | None = None
    finger_solimp: tuple[float, float, float] | None = None


ARM7 = RobotAdapter("arm7", "arm_base", "ee", ("finger_left", "finger_right"))
PANDA = RobotAdapter("panda", "link0", "grasp", ("left_finger_pad", "right_finger_pad"), velocity_limits=tuple(v for _, v, _ in PANDA_LIMITS),
                     elliptic_friction=True)
ROBOT_ADAPTERS = {"arm7": ARM7, "panda": PANDA}
DEFAULT_ROBOT = "panda"  # the handover's robot when a scenario names none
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
        _attach_mjcf(spec, robot)
        spec.modelname = f"testbed_{robot.robot}"
        return spec
    spec = mujoco.MjSpec.from_string(scene_xml(robot))
    spec.modelname = "testbed" if robot is None else f"testbed_{robot}"
    return spec


# --- Robots by MJCF path ---------------------------------------------------------------------------

MJCF_PREFIX = "robot/"
_ROBOT_GEOM_GROUP = 1


def normalise_robot_spec(spec: mujoco.MjSpec) -> None:
    """Make a robot file follow the testbed's geom conventions (see the module docstring), in place."""
    for body in spec.bodies:
        for k, geom in enumerate(body.geoms):
            if not geom.name:
                geom.name = f"{body.name or 'body'}_geom{k}"
    for geom in spec.geoms:
        geom.group = _ROBOT_GEOM_GROUP
        if geom.contype or geom.conaffinity:
            geom.contype, geom.conaffinity = 1, 3


def mjcf_robot(path: str | Path, *, gripper_actuator: str, gripper_open: float, gripper_closed: float,
               ee_site: str = "", ee_body: str = "", ee_offset_m: Sequence[float] = (0.0, 0.0, 0.0),
               base_body: str = "", finger_bodies: Sequence[str] = (), velocity_limits: Sequence[float] = (),
               mount_pos: Sequence[float] | None = None, mount_yaw_deg: float = 0.0,
               elliptic_friction: bool = True, gripper_gain_scale: float = 1.0,
               finger_solref: Sequence[float] | None = None, finger_solimp: Sequence[float] | None = None,
               name: str = "") -> RobotAdapter:
    """The adapter of a manipulator loaded from an MJCF file, checked against the file.

    Args:
        path: the robot's MJCF file ("~" and environment variables expanded).
        gripper_actuator: the actuator that opens and closes the gripper (a tendon or joint actuator).
        gripper_open: its control value for fully open.
        gripper_closed: its control value for closed.
        ee_site: the grasp site between the fingertips, if the file has one; otherwise
        ee_body: the body to put the grasp site on, at ``ee_offset_m`` in that body's frame [m].
        base_body: the robot's base (default: the top body above the end effector).
        finger_bodies: bodies whose collision geoms count as holding an object, at least two (default: the
            bodies of the slide joints below the end effector; a hinge-linkage gripper such as a Robotiq or
            an xArm gripper names its two finger bodies).
        velocity_limits: arm joint velocity limits [rad/s], root first (empty: none; the IK then has none).
        mount_pos: the base's world position [m]; None: the table's "robot_mount" frame.
        mount_yaw_deg: the base's heading about +z [deg] with ``mount_pos``.
        elliptic_friction: see :class:`RobotAdapter`.
        gripper_gain_scale: see :class:`MjcfSource`.
        finger_solref: see :class:`MjcfSource`.
        finger_solimp: see :class:`MjcfSource`.
        name: the robot's name in reports (default: "mjcf:" and the file's stem).

    Returns:
        An adapter whose part names carry the prefix "robot/", for :func:`load_scene_spec` and the tasks.

    Raises:
        ValueError: a missing file, a name the file lacks (the message lists what it has), a bad setting.
    """
    file = Path(os.path.expandvars(str(path))).expanduser().resolve()
    if not file.is_file():
        raise ValueError(f"mjcf {str(path)!r}: no such file")
    try:
        spec = mujoco.MjSpec.from_file(str(file))
        normalise_robot_spec(spec)
        model = spec.compile()
    except ValueError as err:
        raise ValueError(f"mjcf {str(file)!r} does not load: {str(err).splitlines()[0]}") from err
    top = [b for b in range(1, model.nbody) if model.body_parentid[b] == 0]
    if len(top) != 1:
        raise ValueError(f"mjcf {str(file)!r} must hold one robot under one top-level body; it has {len(top)} "
                         f"({', '.join(model.body(b).name for b in top)})")
    if bool(ee_site) == bool(ee_body):
        raise ValueError("give exactly one of ee_site (a site in the file) or ee_body (a body to put one on)")
    if ee_site:
        _require(model, mujoco.mjtObj.mjOBJ_SITE, model.nsite, "ee_site", ee_site, file)
        ee_body_id = int(model.site_bodyid[model.site(ee_site).id])
    else:
        ee_body_id = _require(model, mujoco.mjtObj.mjOBJ_BODY, model.nbody, "ee_body", ee_body, file)
        if len(ee_offset_m) != 3:
            raise ValueError(f"ee_offset_m must be 3 numbers [m], got {list(ee_offset_m)}")
    actuator = _require(model, mujoco.mjtObj.mjOBJ_ACTUATOR, model.nu, "gripper_actuator", gripper_actuator, file)
    if not 0.0 < gripper_gain_scale <= 1000.0:
        raise ValueError(f"gripper_gain_scale must be in (0, 1000], got {gripper_gain_scale}")
    if gripper_open == gripper_closed:
        raise ValueError(f"gripper_open and gripper_closed must differ, both are {gripper_open}")
    if model.actuator_ctrllimited[actuator]:
        lo, hi = model.actuator_ctrlrange[actuator]
        for key, value in (("gripper_open", gripper_open), ("gripper_closed", gripper_closed)):
            if not lo <= value <= hi:
                raise ValueError(f"{key} = {value} is outside {gripper_actuator!r}'s ctrlrange {lo:g} .. {hi:g}")
    chain = _ancestors(model, ee_body_id)
    base = _require(model, mujoco.mjtObj.mjOBJ_BODY, model.nbody, "base_body", base_body, file) if base_body \
        else chain[-1]
    if base not in chain:
        raise ValueError(f"base_body {base_body!r} is not above the end effector's body "
                         f"{model.body(ee_body_id).name!r}; bodies on that path: "
                         f"{', '.join(model.body(b).name for b in reversed(chain))}")
    fingers = [_require(model, mujoco.mjtObj.mjOBJ_BODY, model.nbody, "finger_bodies", b, file) for b in finger_bodies] \
        or _slide_fingers(model, ee_body_id, file)
    if len(set(fingers)) < 2:
        raise ValueError(f"finger_bodies must name at least two bodies, got {list(finger_bodies)}")
    finger_geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] in fingers
                    and (model.geom_contype[g] or model.geom_conaffinity[g])]
    if not finger_geoms:
        raise ValueError(f"finger bodies {', '.join(model.body(b).name for b in fingers)} have no collision geoms")
    arm_joints = [j for b in reversed(chain) for j in range(model.body_jntadr[b], model.body_jntadr[b]
                                                             + model.body_jntnum[b])]
    if velocity_limits and len(velocity_limits) != len(arm_joints):
        raise ValueError(f"velocity_limits has {len(velocity_limits)} values; the arm has {len(arm_joints)} joints "
                         f"({', '.join(model.joint(j).name for j in arm_joints)})")
    if mount_pos is not None and len(mount_pos) != 3:
        raise ValueError(f"mount_pos must be 3 numbers [m], got {list(mount_pos)}")
    source = MjcfSource(str(file), ee_body, tuple(float(v) for v in ee_offset_m),
                        None if mount_pos is None else tuple(float(v) for v in mount_pos), float(mount_yaw_deg),
                        float(gripper_gain_scale), *_contact_parameters(finger_solref, finger_solimp))

    def prefixed(part: str) -> str:
        return MJCF_PREFIX + part

    return RobotAdapter(
        robot=name or f"mjcf:{file.stem}", base_body=prefixed(model.body(base).name),
        ee_site=prefixed(ee_site or _ADDED_EE_SITE),
        finger_geoms=tuple(prefixed(model.geom(g).name) for g in finger_geoms),
        velocity_limits=tuple(float(v) for v in velocity_limits), elliptic_friction=elliptic_friction,
        gripper_actuator=prefixed(gripper_actuator), gripper_ctrl=(float(gripper_open), float(gripper_closed)),
        source=source)


_ADDED_EE_SITE = "grasp_site"


def _slide_fingers(model: mujoco.MjModel, ee_body: int, file: Path) -> list[int]:
    """The bodies of the slide joints below the end effector (a parallel gripper's fingers)."""
    slides = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE
              and ee_body in _ancestors(model, int(model.jnt_bodyid[j]))]
    if not slides:
        raise ValueError(f"no finger slide joints below {model.body(ee_body).name!r} in {file}; name the finger "
                         "bodies with finger_bodies (a hinge-linkage gripper)")
    return sorted({int(model.jnt_bodyid[j]) for j in slides})


def _contact_parameters(solref, solimp) -> tuple[tuple | None, tuple | None]:
    """finger_solref / finger_solimp checked: (time constant > 0 [s], damping ratio > 0) and
    (d0, dwidth in (0, 1), width > 0 [m])."""
    if solref is not None and (len(solref) != 2 or not all(math.isfinite(v) and v > 0 for v in solref)):
        raise ValueError(f"finger_solref must be [time constant > 0 s, damping ratio > 0], got {list(solref)}")
    if solimp is not None and (len(solimp) != 3 or not all(0 < v < 1 for v in solimp[:2])
                               or not math.isfinite(solimp[2]) or solimp[2] <= 0):
        raise ValueError(f"finger_solimp must be [d0, dwidth in (0, 1), width > 0 m], got {list(solimp)}")
    return (None if solref is None else tuple(float(v) for v in solref),
            None if solimp is None else tuple(float(v) for v in solimp))


def _require(model: mujoco.MjModel, obj: mujoco.mjtObj, count: int, key: str, name: str, file: Path) -> int:
    """Id of a named object of the robot file; the error names the key and lists the file's names of that kind."""
    idx = mujoco.mj_name2id(model, obj, name)
    if idx < 0:
        raise ValueError(f"{key} = {name!r}: {file.name} has no such {_kind(obj)}; it has: "
                         f"{', '.join(_names(model, obj, count)) or '(none named)'}")
    return idx


def _names(model: mujoco.MjModel, obj: mujoco.mjtObj, count: int) -> list[str]:
    """The names of a model's objects of one kind (``count`` of them), unnamed ones left out."""
    return [n for n in (mujoco.mj_id2name(model, obj, i) for i in range(count)) if n]


def _kind(obj: mujoco.mjtObj) -> str:
    return obj.name.removeprefix("mjOBJ_").lower()


def _ancestors(model: mujoco.MjModel, body: int) -> list[int]:
    """``body`` and its parents up to (not including) the world, nearest first."""
    chain = []
    while body > 0:
        chain.append(body)
        body = int(model.body_parentid[body])
    return chain


def _attach_mjcf(scene: mujoco.MjSpec, adapter: RobotAdapter) -> None:
    """Attach the robot file's top body (normalised, grasp site added) at its mount, names prefixed."""
    source = adapter.source
    robot = mujoco.MjSpec.from_file(source.path)
    normalise_robot_spec(robot)
    robot.nkey = 0  # <size nkey> only reserves keyframes; the scene's own setting stays (no attach conflict)
    if source.ee_body:
        robot.body(source.ee_body).add_site(name=_ADDED_EE_SITE, pos=list(source.ee_offset_m), size=[0.005, 0, 0],
                                           group=3, rgba=[1, 0, 0, 0.5])
    if source.gripper_gain_scale != 1.0:
        actuator = robot.actuator(adapter.gripper_actuator.removeprefix(MJCF_PREFIX))
        actuator.gainprm = [v * source.gripper_gain_scale for v in actuator.gainprm]
        actuator.biasprm = [v * source.gripper_gain_scale for v in actuator.biasprm]
    for name in adapter.finger_geoms:
        geom = robot.geom(name.removeprefix(MJCF_PREFIX))
        if source.finger_solref is not None:
            geom.solref = list(source.finger_solref)
        if source.finger_solimp is not None:
            geom.solimp = [*source.finger_solimp, *geom.solimp[3:]]
    if source.mount_pos is None:
        frame = next(f for f in scene.frames if f.name == "robot_mount")
    else:
        yaw = math.radians(source.mount_yaw_deg)
        frame = scene.worldbody.add_frame(pos=list(source.mount_pos), quat=[math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)])
    frame.attach_body(robot.worldbody.first_body(), MJCF_PREFIX, "")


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

"""Manipulators loaded from an MJCF file (:func:`mjcf_robot`, ``[robot] mjcf = "PATH"`` in a scenario).

Such a robot is not merged into the scene as the built-ins are (:mod:`sim.assets`) but attached
(``MjsFrame.attach_body``, so its meshes, defaults and keyframes come along) with every name prefixed
"robot/", after :func:`normalise_robot_spec` has made it follow the geom conventions of :mod:`sim.assets`: every geom in group 1
(so every robot geom blocks a line of sight; Menagerie files keep collision meshes in group 3, which the
ray casts skip), collision geoms ``contype`` = 1, ``conaffinity`` = 3 (Menagerie's 1/1 would never touch
the human), unnamed geoms named after their body.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import mujoco

from sim.robot_adapter import MjcfSource, RobotAdapter, model_names, object_kind

__all__ = ["MJCF_PREFIX", "attach_mjcf", "mjcf_robot", "normalise_robot_spec"]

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
               name: str = "", track_feedback: bool = False) -> RobotAdapter:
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
        track_feedback: see :class:`RobotAdapter` (needs ``velocity_limits``).

    Returns:
        An adapter whose part names carry the prefix "robot/", for :func:`load_scene_spec` and the tasks.

    Raises:
        ValueError: a missing file, a name the file lacks (the message lists what it has), a bad setting.
    """
    if mount_pos is None and mount_yaw_deg:
        raise ValueError(f"mount_yaw_deg = {mount_yaw_deg} turns the base given by mount_pos; give mount_pos too (without "
                         "it the table's robot_mount frame places the robot, turned as it is)")
    if ee_site and any(ee_offset_m):
        raise ValueError("ee_offset_m places the grasp site put on ee_body; with ee_site (the file's own site) leave "
                         "it out")
    file = Path(os.path.expandvars(str(path))).expanduser().resolve()
    if file.is_dir():
        raise ValueError(f"mjcf {str(path)!r}: is a folder; expected the robot's MJCF (XML) file")
    if not file.is_file():
        raise ValueError(f"mjcf {str(path)!r}: no such file")
    try:
        spec = mujoco.MjSpec.from_file(str(file))
        normalise_robot_spec(spec)
        model = spec.compile()
    except ValueError as err:
        reason = " ".join(str(err).split())[:300]  # MuJoCo's parser puts the line number on a line of its own
        raise ValueError(f"mjcf {str(file)!r} does not load: {reason}") from err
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
        source=source, track_feedback=track_feedback)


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
        raise ValueError(f"{key} = {name!r}: {file.name} has no such {object_kind(obj)}; it has: "
                         f"{', '.join(model_names(model, obj, count)) or '(none named)'}")
    return idx


def _ancestors(model: mujoco.MjModel, body: int) -> list[int]:
    """``body`` and its parents up to (not including) the world, nearest first."""
    chain = []
    while body > 0:
        chain.append(body)
        body = int(model.body_parentid[body])
    return chain


def attach_mjcf(scene: mujoco.MjSpec, adapter: RobotAdapter) -> None:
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

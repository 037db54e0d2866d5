"""What a task needs to know of a manipulator, by name (:class:`RobotAdapter`), and the built-in ones."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco

from sim.panda import PANDA_LIMITS

__all__ = ["ARM7", "DEFAULT_ROBOT", "MjcfSource", "PANDA", "ROBOT_ADAPTERS", "RobotAdapter", "model_names"]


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
        track_feedback: the arm's joint targets track the measured joints, each within its lead (velocity
            limit × servo time constant, :attr:`sim.arm.ArmRetargeter.target_lead`) of the joint, so that the
            servos drive no joint past its limit; needs ``velocity_limits``. Off by default: the closed-loop
            results so far were measured with open-loop targets (issue 34).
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
    track_feedback: bool = False

    def __post_init__(self) -> None:
        if self.track_feedback and not self.velocity_limits:
            raise ValueError(f"robot {self.robot!r}: track_feedback needs the arm's velocity_limits, and it declares "
                             "none")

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
                                     f"{object_kind(obj)}s: {', '.join(model_names(model, obj, count))}")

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


def model_names(model: mujoco.MjModel, obj: mujoco.mjtObj, count: int) -> list[str]:
    """The names of a model's objects of one kind (``count`` of them), unnamed ones left out."""
    return [n for n in (mujoco.mj_id2name(model, obj, i) for i in range(count)) if n]


def object_kind(obj: mujoco.mjtObj) -> str:
    return obj.name.removeprefix("mjOBJ_").lower()

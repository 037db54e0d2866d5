"""Human-to-robot handover: the human reaches out holding an object, the arm meets the hand and takes it.

Rules (as the established handover benchmark counts them, PROTOCOLS.md):

- The human holds the object (a cylinder welded to a mocap body that follows the hand) until the robot has
  held it with both fingers for ``release_after_s``; then the human lets go (the weld is switched off).
- Success: after the human let go, both fingers stay in contact with the object for ``hold_s``.
- Failure causes: "contact" (any robot geom touches the human's body), "drop" (after the human let go the
  fingers lose the object for ``drop_after_s``, or it falls below ``drop_height_m``), "timeout" (no
  success within ``timeout_s``).

Where the object is: upright, its centre ``object_offset_m`` beyond the hand's end joint along the hand
(wrist → hand end), so the human holds it at its near side and the robot grasps its far side. The robot
computes the same point from the predicted wrist and hand end.

The built-in policy (:meth:`HandoverTask.policy`) has four phases, the gripper approaching horizontally
from the robot's side with its fingers closing sideways:

- "wait": hold the ready pose until the hand is offered (its end ``offer_distance_m`` in front of the chest,
  towards the robot) now or, anticipating, in any forecast frame up to ``lookahead_s`` ahead;
- "reach": go to the pre-grasp point ``pregrasp_m`` in front of the object at the *meeting point*, where
  the offered hand comes to rest. Without anticipation that is where the object is now; with it, the
  first forecast frame up to ``lookahead_s`` at which the object is slower than ``rest_speed_mps`` (or the
  last offered frame, the hand still moving at the horizon);
- "approach": once at the pre-grasp point of the object's current estimate, move in onto it;
- "close": within ``grasp_distance_m``, close the gripper and hold still; a miss (fingers shut on nothing)
  opens the gripper and goes back to "reach".

The gripper's setpoint moves at most ``max_speed_mps`` (a collaborative robot's speed limit near people):
that is what makes a head start, from knowing early where the hand will stop, worth something.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Literal, NamedTuple

import mujoco
import numpy as np

from sim.human import human_contacts
from sim.retarget import ArmRetargeter
from sim.tasks.common import (
    ForecastLog,
    Percept,
    PerceptionConfig,
    build_perception,
    check_ranges,
    make_perceiver,
)
from sim.tasks.scene import build_scene
from unimask.skeleton import Skeleton

__all__ = ["OUTCOMES", "HandoverConfig", "HandoverStep", "HandoverTask"]

OUTCOMES = ("success", "contact", "drop", "timeout")
_FINGERS = ("finger_left", "finger_right")
_UP = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class HandoverConfig:
    """The handover's rules, object and built-in policy.

    Attributes:
        hand: the human's hand holding the object ("right" or "left").
        anticipation: act on the forecast (where the hand will be) rather than the reconstruction only.
        lookahead_s: how far ahead the forecast is searched for the offer and the meeting point [s].
        max_speed_mps: speed limit of the gripper's setpoint [m/s].
        rest_speed_mps: the hand counts as at rest (the meeting point) below this speed [m/s].
        timeout_s: failure when no success by then [s].
        hold_s: how long the robot must hold the object after the human let go [s].
        release_after_s: the human lets go once both fingers have touched the object this long [s].
        drop_after_s: after the release, fingers off the object this long is a drop [s].
        drop_height_m: the object below this height is a drop [m].
        offer_distance_m: the hand counts as offered when its end is this far in front of the chest [m].
        pregrasp_m: stand-off of the pre-grasp point in front of the object [m].
        approach_tolerance_m: distance to the pre-grasp point at which the approach starts [m].
        grasp_distance_m: distance to the object's estimate at which the gripper closes [m].
        object_offset_m: object centre beyond the hand's end joint, along the hand [m].
        object_radius_m: cylinder radius [m].
        object_height_m: cylinder height [m].
        object_mass_kg: object mass [kg].
    """

    hand: Literal["right", "left"] = "right"
    anticipation: bool = True
    lookahead_s: float = 1.0
    max_speed_mps: float = 0.5
    rest_speed_mps: float = 0.1
    timeout_s: float = 13.0
    hold_s: float = 0.1
    release_after_s: float = 0.2
    drop_after_s: float = 0.08
    drop_height_m: float = 0.3
    offer_distance_m: float = 0.25
    pregrasp_m: float = 0.08
    approach_tolerance_m: float = 0.03
    grasp_distance_m: float = 0.025
    object_offset_m: float = 0.09
    object_radius_m: float = 0.025
    object_height_m: float = 0.16
    object_mass_kg: float = 0.2

    def __post_init__(self) -> None:
        if self.hand not in ("right", "left"):
            raise ValueError(f"hand must be 'right' or 'left', got {self.hand!r}")
        check_ranges(self, {"lookahead_s": (0.0, 1.0, "[s]"), "max_speed_mps": (0.01, 10.0, "[m/s]"),
                            "rest_speed_mps": (0.0, 5.0, "[m/s]"),
                            "timeout_s": (0.1, 120.0, "[s]"),
                            "hold_s": (0.0, 5.0, "[s]"), "release_after_s": (0.0, 5.0, "[s]"),
                            "drop_after_s": (0.0, 5.0, "[s]"), "drop_height_m": (0.0, 2.0, "[m]"),
                            "offer_distance_m": (0.0, 1.0, "[m]"), "pregrasp_m": (0.0, 0.5, "[m]"),
                            "approach_tolerance_m": (1e-3, 0.5, "[m]"), "grasp_distance_m": (1e-3, 0.2, "[m]"),
                            "object_offset_m": (0.0, 0.5, "[m]"), "object_radius_m": (0.005, 0.04, "[m]"),
                            "object_height_m": (0.02, 0.5, "[m]"), "object_mass_kg": (0.001, 5.0, "[kg]")})


class HandoverStep(NamedTuple):
    """One control step of a handover (world frame, metres, seconds)."""

    t: float
    phase: str
    percept: Percept
    object_true: np.ndarray  # (3,)
    object_estimate: np.ndarray  # (3,) from the reconstruction
    target: np.ndarray  # (3,) end-effector target
    ee: np.ndarray  # (3,) after the physics steps
    gripper: float  # finger opening [m], mean of both
    fingers_on_object: int  # 0, 1 or 2
    human_holds: bool
    human_contacts: int
    plan_ms: float  # policy + IK


class HandoverTask:
    """One handover episode at a time on the table scene with the 7-DoF arm.

    Args:
        clip: the human's motion (y-up skeleton frame), e.g. ``unimask.data.synthetic.reach_handover``.
        skeleton: its skeleton.
        perception: the occlusion models.
        predictor: "zero-velocity", "constant-velocity", "oracle" (the true motion), a shipped checkpoint
            name or a checkpoint file.
        config: rules, object, policy.
        control_hz: control rate [Hz].
        human_position: (x, y) of the human [m]; it faces +x, the arm.
        seed: seeds the occlusion.
    """

    def __init__(self, clip, skeleton: Skeleton, perception: PerceptionConfig | None = None,
                 predictor: str = "h36m-world", config: HandoverConfig | None = None, *,
                 control_hz: float = 25.0, human_position: tuple[float, float] = (0.0, 0.0), seed: int = 0) -> None:
        perception, config = perception or PerceptionConfig(), config or HandoverConfig()
        self.config, self.clip, self.skeleton, self.control_hz = config, clip, skeleton, control_hz
        self.dt = 1.0 / control_hz
        side = config.hand.capitalize()
        self._joints = {name: skeleton.index(name) for name in (f"{side}Hand", f"{side[0]}_Wrist_End")}
        predicted = list(skeleton.predicted)
        self._predicted_joints = {name: predicted.index(j) for name, j in self._joints.items()}
        scene = build_scene("arm7", skeleton, clip, human_position=human_position, extend=self._add_object)
        self.model, self.data, self.replay = scene
        self.substeps = max(1, round(self.dt / self.model.opt.timestep))
        self.arm = ArmRetargeter(self.model, self.data)
        self._object_body = self.model.body("handover_object").id
        self._object_geom = self.model.geom("handover_object").id
        self._finger_geoms = [self.model.geom(name).id for name in _FINGERS]
        self._finger_qadr = [self.model.jnt_qposadr[self.model.joint(f"{n}_joint").id] for n in _FINGERS]
        self._weld = self.model.equality("handover_grip").id
        self._holder = self.model.body_mocapid[self.model.body("handover_holder").id]
        self._object_qadr = self.model.jnt_qposadr[self.model.body_jntadr[self._object_body]]
        self._robot_base_xy = self.model.body("arm_base").pos[:2].copy()
        self._chest = predicted.index(skeleton.index("Spine1"))
        delay = round(perception.delay_s * control_hz) / control_hz
        pipeline = build_perception(perception, self.model, self.data, self.replay.layout, skeleton, self.dt, seed)
        self.perceiver = make_perceiver(predictor, pipeline, skeleton, delay, self.replay)
        self.lookahead_frames = max(1, round(config.lookahead_s * self.perceiver.fps))
        self.ghost_frames = self.lookahead_frames  # the video's prediction ghost: the far end of the plan
        self.seed = seed
        self.reset(seed)

    # -- scene --

    def _add_object(self, spec: mujoco.MjSpec) -> None:
        cfg = self.config
        holder = spec.worldbody.add_body(name="handover_holder", mocap=True, pos=[0.0, 0.0, 1.0])
        holder.add_site(name="handover_holder", size=[0.005, 0, 0], group=3)
        body = spec.worldbody.add_body(name="handover_object", pos=[0.0, 0.0, 1.0])
        body.add_freejoint(name="handover_object")
        body.add_geom(name="handover_object", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                      size=[cfg.object_radius_m, cfg.object_height_m / 2.0, 0.0], mass=cfg.object_mass_kg,
                      contype=1, conaffinity=1, group=0, condim=4, friction=[1.5, 0.01, 0.001],
                      rgba=[0.95, 0.75, 0.15, 1.0])
        # Weld the object's frame onto the holder's (no offset): the human's grip, switched off on release.
        spec.add_equality(name="handover_grip", type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY,
                          name1="handover_object", name2="handover_holder",
                          data=[0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 1, 0], solref=[0.01, 1.0])

    def object_point(self, joints: np.ndarray, index: dict[str, int]) -> np.ndarray:
        """Object centre [m] from wrist and hand-end positions in ``joints`` (rows named by ``index``)."""
        wrist, end = (joints[index[name]] for name in self._joints)
        along = end - wrist
        norm = np.linalg.norm(along)
        return end + (along / norm if norm > 1e-6 else np.zeros(3)) * self.config.object_offset_m

    # -- episode --

    def reset(self, seed: int | None = None) -> None:
        """Start over: human at the clip's start holding the object, arm at home, perception reseeded."""
        mujoco.mj_resetData(self.model, self.data)
        if self.model.nkey:
            mujoco.mj_resetDataKeyframe(self.model, self.data, 0)
        self.seed = self.seed if seed is None else seed
        self.replay.set_time(0.0)
        object_now = self.object_point(self.replay.joint_positions_world(), self._joints)
        self.data.mocap_pos[self._holder] = object_now
        self.data.qpos[self._object_qadr:self._object_qadr + 7] = [*object_now, 1.0, 0.0, 0.0, 0.0]
        self.data.eq_active[self._weld] = 1
        mujoco.mj_forward(self.model, self.data)
        self.arm.reset()
        self._ready_pos = self.data.site("ee").xpos.copy()
        self._setpoint = self._ready_pos.copy()
        self.perceiver.reset(self.seed)
        self.log = ForecastLog(self.skeleton.predicted, self.control_hz, self.perceiver.fps)
        self.step_index, self.phase = 0, "wait"
        self.outcome: str | None = None
        self.success_time: float | None = None
        self.release_time: float | None = None
        self._touch_s = self._held_s = self._lost_s = 0.0
        self._hold_target: np.ndarray | None = None
        self._grasp_target: np.ndarray | None = None
        self.contact_steps, self.first_contact = 0, None
        self._human_contact_count = 0
        self.min_hand_distance = np.inf

    @property
    def done(self) -> bool:
        return self.outcome is not None

    @property
    def human_holds(self) -> bool:
        return bool(self.data.eq_active[self._weld])

    def approach_rotation(self, object_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unit approach direction (object → robot, horizontal) and the gripper quaternion (w, x, y, z).

        Gripper frame: z (towards the fingertips) points at the human, y (finger travel) horizontal.
        """
        away = np.append(self._robot_base_xy - object_world[:2], 0.0)
        away /= max(np.linalg.norm(away), 1e-9)
        z = -away
        y = np.cross(_UP, z)
        y /= np.linalg.norm(y)
        rotation = np.column_stack([np.cross(y, z), y, z])
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, rotation.reshape(-1))
        return away, quat

    def offered(self, joints: np.ndarray) -> bool:
        """Whether the pose ``joints`` (P, 3) holds the hand out: the hand's end at least ``offer_distance_m``
        in front of the chest, towards the robot."""
        chest = joints[self._chest]
        towards_robot = np.append(self._robot_base_xy - chest[:2], 0.0)
        towards_robot /= max(np.linalg.norm(towards_robot), 1e-9)
        end = joints[self._predicted_joints[list(self._joints)[1]]]
        return float((end - chest) @ towards_robot) >= self.config.offer_distance_m

    def meeting_point(self, percept: Percept) -> np.ndarray | None:
        """Where the gripper should meet the object (its centre, world [m]), or None while no hand is offered.

        The handover happens where the hand comes to rest: the first frame, of the reconstruction and (when
        anticipating) the forecast up to ``lookahead_s``, at which the hand is offered and the object moves
        slower than ``rest_speed_mps``; failing that, the last offered frame (the hand is still moving).
        """
        cfg = self.config
        frames = [percept.now]
        if cfg.anticipation:
            frames += list(percept.future[: self.lookahead_frames])
        points = [self.object_point(pose, self._predicted_joints) for pose in frames]
        meeting = None
        for k, (pose, point) in enumerate(zip(frames, points)):
            if not self.offered(pose):
                continue
            meeting = point
            # Speed over the step to the next frame (from the previous one at the last frame; 0 for one frame).
            other = points[k + 1] if k + 1 < len(points) else points[max(k - 1, 0)]
            if np.linalg.norm(other - point) * self.perceiver.fps < cfg.rest_speed_mps:
                break
        return meeting

    def policy(self, percept: Percept, ee: np.ndarray) -> tuple[np.ndarray, np.ndarray, str]:
        """The built-in policy: (end-effector target [m], gripper quaternion, gripper command)."""
        cfg = self.config
        object_now = self.object_point(percept.now, self._predicted_joints)
        away, quat = self.approach_rotation(object_now)
        if self.phase == "close":
            if self._hold_target is not None:
                return self._hold_target, quat, "closed"
            if not (self._fingers_shut() and self._fingers_on_object() == 0):
                return self._grasp_target, quat, "closed"
            self.phase, self._grasp_target = "wait", None  # a miss: open and start over
        offered_now = self.offered(percept.now)
        meeting = self.meeting_point(percept)
        if meeting is None:
            self.phase = "wait"  # nothing offered (yet, or any more)
        elif self.phase == "wait":
            self.phase = "reach"
        distance = np.linalg.norm(ee - object_now)
        if self.phase == "approach" and (distance > 2.0 * cfg.pregrasp_m or not offered_now):
            self.phase = "reach"  # the hand moved away
        pregrasp_now = object_now + away * cfg.pregrasp_m
        if self.phase == "reach" and offered_now and np.linalg.norm(ee - pregrasp_now) < cfg.approach_tolerance_m:
            self.phase = "approach"
        if self.phase == "approach" and distance < cfg.grasp_distance_m:
            # Commit: close where the object is now and stay there, rather than chase a noisy estimate.
            self.phase, self._grasp_target = "close", object_now
            return object_now, quat, "closed"
        if self.phase == "approach":
            return object_now, quat, "open"
        if self.phase == "reach":
            return meeting + away * cfg.pregrasp_m, quat, "open"
        return self._ready_pos, quat, "open"

    def limit_speed(self, target: np.ndarray) -> np.ndarray:
        """Move the gripper's setpoint towards ``target`` by at most ``max_speed_mps`` per control period."""
        step = target - self._setpoint
        norm = np.linalg.norm(step)
        max_step = self.config.max_speed_mps * self.dt
        self._setpoint = self._setpoint + (step * (max_step / norm) if norm > max_step else step)
        return self._setpoint.copy()

    def perceive(self) -> Percept:
        """Pose the human at the current time, move the held object with it, and run perception."""
        t = self.step_index * self.dt
        self.replay.set_time(t)
        truth = self.replay.joint_positions_world()
        self._object_true = self.object_point(truth, self._joints)
        if self.human_holds:
            self.data.mocap_pos[self._holder] = self._object_true
        percept = self.perceiver(t, truth)
        self.log.add(percept)
        return percept

    def act(self, ctrl: np.ndarray) -> None:
        """Apply a full ctrl vector, step the physics one control period, then apply the rules."""
        self.data.ctrl[:] = ctrl
        for _ in range(self.substeps):
            mujoco.mj_step(self.model, self.data)
        self._apply_rules(self.step_index * self.dt + self.dt)
        self.step_index += 1

    def step(self) -> HandoverStep:
        """One control step with the built-in policy."""
        percept = self.perceive()
        start = time.perf_counter()
        ee = self.data.site("ee").xpos.copy()
        target, quat, gripper = self.policy(percept, ee)
        command = self.arm.solve(self.limit_speed(target), quat, gripper=gripper)
        plan_ms = (time.perf_counter() - start) * 1e3
        self.act(command.ctrl)
        return HandoverStep(
            percept.t, self.phase, percept, self._object_true.copy(),
            self.object_point(percept.now, self._predicted_joints), command.target_pos_world,
            self.data.site("ee").xpos.copy(), float(np.mean(self.data.qpos[self._finger_qadr])),
            self._fingers_on_object(), self.human_holds, self._human_contact_count, plan_ms)

    # -- rules --

    def _fingers_on_object(self) -> int:
        touching = set()
        for contact in self.data.contact[: self.data.ncon]:
            pair = {int(contact.geom1), int(contact.geom2)}
            if self._object_geom in pair:
                touching |= pair & set(self._finger_geoms)
        return len(touching)

    def _fingers_shut(self) -> bool:
        return bool(np.all(self.data.qpos[self._finger_qadr] < 0.1 * self.config.object_radius_m))

    def _apply_rules(self, t: float) -> None:
        cfg = self.config
        contacts = _robot_human_contacts(self.model, self.data)
        self._human_contact_count = len(contacts)
        ee = self.data.site("ee").xpos
        hand_end = self.data.xpos[self.replay.layout.body_ids[list(self._joints.values())[1]]]
        self.min_hand_distance = min(self.min_hand_distance, float(np.linalg.norm(ee - hand_end)))
        if contacts:
            self.contact_steps += 1
            self.first_contact = self.first_contact or contacts[0]
            return self._finish("contact")
        both = self._fingers_on_object() == 2
        if self.human_holds:
            self._touch_s = self._touch_s + self.dt if both else 0.0
            if self._touch_s >= cfg.release_after_s - 1e-9:
                self.data.eq_active[self._weld] = 0  # the human lets go
                self.release_time = t
                self._hold_target = self.data.site("ee").xpos.copy()
        else:
            self._held_s = self._held_s + self.dt if both else 0.0
            self._lost_s = 0.0 if both else self._lost_s + self.dt
            if self.data.xpos[self._object_body][2] < cfg.drop_height_m or self._lost_s >= cfg.drop_after_s - 1e-9:
                return self._finish("drop")
            if self._held_s >= cfg.hold_s - 1e-9:
                self.success_time = t
                return self._finish("success")
        if t >= cfg.timeout_s - 1e-9:
            self._finish("timeout")

    def _finish(self, outcome: str) -> None:
        if self.outcome is None:
            self.outcome = outcome


    # -- results --

    def metrics(self) -> dict:
        """The episode's metrics (deterministic for a seed: no wall-clock times here)."""
        events = getattr(self.clip, "events", {}) or {}
        hold_start = events.get("hold_start")
        return {
            "outcome": self.outcome or "running",
            "success": self.outcome == "success",
            "time_to_handover_s": _round(self.success_time),
            "handover_after_hand_arrived_s": _round(None if self.success_time is None or hold_start is None
                                                    else self.success_time - hold_start),
            "release_time_s": _round(self.release_time),
            "min_gripper_hand_distance_m": _round(self.min_hand_distance if np.isfinite(self.min_hand_distance)
                                                  else None),
            "robot_human_contact_steps": self.contact_steps,
            "first_contact": list(self.first_contact) if self.first_contact else None,
            "steps": self.step_index,
            "episode_s": _round(self.step_index * self.dt),
            **self.log.summary(),
        }


def _robot_human_contacts(model: mujoco.MjModel, data: mujoco.MjData) -> list[tuple[str, str]]:
    """(human geom, robot geom) pairs in contact; the object and the scene do not count."""
    return [(h, o) for h, o in human_contacts(model, data) if o != "handover_object"]


def _round(value: float | None, digits: int = 6) -> float | None:
    return None if value is None else round(float(value), digits)

"""Human-to-robot handover: the human reaches out holding an object, the arm takes it and carries it away.

Rules (as the established handover benchmark counts them, PROTOCOLS.md):

- The human holds the object (welded to a mocap body that follows the hand) until the robot has held it
  with both fingers for ``release_after_s``; then the human lets go (the weld is switched off). While the
  robot grips, the human holds the object still (people stop their hand in the transfer phase): otherwise
  the replayed hand, which knows nothing of the robot, would drag the object through the closed fingers.
- Handed over (``time_to_handover_s``): after the human let go, both fingers stay on the object for ``hold_s``.
- Success: with ``carry`` (the default), the robot then carries the object to the goal (``goal_m``, away from
  the human) and holds it within ``goal_tolerance_m`` for ``goal_hold_s`` (``time_to_goal_s``); without
  ``carry``, the handover itself is the success.
- Failure causes: "contact" (any robot geom touches the human's body), "drop" (after the human let go the
  fingers lose the object for ``drop_after_s``, or it falls below ``drop_height_m``), "timeout" (no
  success within ``timeout_s``). Each is a physics outcome of the simulation.
- Reported besides (not failures): ``pre_approach_object_contact_steps``, steps in which the object touched
  the robot before the approach phase (the offered object striking a waiting arm), and the safety metrics
  of :mod:`sim.safety` (separation from the human over every robot and human geom, robot speed near the
  human, time below the ISO/TS 15066 protective separation distance).

Objects: ``object_shape`` "cylinder", "box", "capsule" or "random" (one of the three drawn from the seed), and
a mass drawn uniformly from ``object_mass_kg`` (lo, hi) with the same seed.

Where the object is: upright, its centre ``object_offset_m`` beyond the hand's end joint along the hand
(wrist → hand end), so the human holds it at its near side and the robot grasps its far side. The robot
computes the same point from the predicted wrist and hand end.

How the gripper comes: from the robot's side, horizontal or tilted down by ``approach_pitch_deg``, its fingers
closing horizontally (:meth:`HandoverTask.approach_rotation`); it grasps at :meth:`HandoverTask.grasp_point`,
the object's centre, raised on a tilted approach until the palm clears the object's top (:func:`grasp_raise_m`),
the gripper stopping ``grasp_depth_m`` short of it (the object nearer the fingertips, so the raise is smaller).

The built-in policy and the protocol of your own: :mod:`sim.tasks.handover_policy`.
"""

from __future__ import annotations

import time

import mujoco
import numpy as np

from sim.assets import PANDA, RobotAdapter
from sim.human_replay import same_tree
from sim.retarget import ArmRetargeter
from sim.safety import SafetyMonitor, subtree_geoms
from sim.tasks.forecast_log import ForecastLog
from sim.tasks.handover_config import HandoverConfig
from sim.tasks.handover_metrics import HandoverStep, episode_metrics, step_columns
from sim.tasks.handover_object import (
    Fingers,
    add_handover_object,
    object_touches,
    robot_human_contacts,
    set_object_mass,
)
from sim.tasks.handover_policy import HandoverPolicy, TaskView, check_command, load_policy
from sim.tasks.perceiver import Percept, Sensed, make_perceiver
from sim.tasks.perception import PerceptionConfig, build_perception
from sim.tasks.scene import build_scene
from unimask.data.synthetic import Clip
from unimask.skeleton import Skeleton

__all__ = ["OUTCOMES", "HandoverConfig", "HandoverStep", "HandoverTask", "grasp_raise_m", "palm_clearance_m"]

OUTCOMES = ("success", "contact", "drop", "timeout")
_UP = np.array([0.0, 0.0, 1.0])


def grasp_raise_m(pitch_rad: float, half_width_m: float, half_height_m: float, palm_clearance_m: float) -> float:
    """How far above an upright object's centre the gripper's grasp point goes [m] so that its palm clears the
    object, the gripper tilted down by ``pitch_rad`` from horizontal.

    The palm is a plane across the approach axis ``palm_clearance_m`` behind the grasp point. Tilted, the
    palm comes down towards the object's top edge on the robot's side, which reaches
    ``half_width cos(pitch) + half_height sin(pitch)`` along the axis from the centre (a box or cylinder; a
    capsule's rounded top less); raising the grasp point by h moves the palm away by ``h sin(pitch)``. The
    fingers then close on the object's upper part, never above its top. Horizontal (pitch 0) the palm clears
    the object's side when ``half_width < palm_clearance`` and the grasp point stays at the centre.
    """
    reach = half_width_m * np.cos(pitch_rad) + half_height_m * np.sin(pitch_rad)
    if reach <= palm_clearance_m or np.sin(pitch_rad) < 1e-6:
        return 0.0
    return float(min((reach - palm_clearance_m) / np.sin(pitch_rad), half_height_m))


def palm_clearance_m(model: mujoco.MjModel, data: mujoco.MjData, ee_site: str, robot_geoms: set[int],
                     finger_geoms: set[int], limit_m: float = 0.2) -> float:
    """How far behind the grasp site, along the gripper's axis, its palm is [m]: a ray from the site back
    along its -z (between the fingers) to the first robot geom that is not a finger (``limit_m`` if none)."""
    site = model.site(ee_site).id
    start, backwards = data.site_xpos[site].copy(), -data.site_xmat[site].reshape(3, 3)[:, 2]
    hit = np.zeros(1, dtype=np.int32)
    travelled = 0.0
    while travelled < limit_m:  # step past geoms that are not the palm (a finger grazing the axis, the object)
        distance = mujoco.mj_ray(model, data, start + backwards * travelled, backwards, None, 1, -1, hit)
        if distance < 0 or travelled + distance >= limit_m:
            return limit_m
        travelled += distance
        if int(hit[0]) in robot_geoms and int(hit[0]) not in finger_geoms:
            return travelled
        travelled += 1e-4
    return limit_m


class HandoverTask:
    """One handover episode at a time on the table scene with the 7-DoF arm.

    Args:
        clip: the human's motion (y-up skeleton frame), e.g. ``unimask.data.synthetic.reach_handover``.
        skeleton: the predictor's skeleton: the clip's tree, or Human3.6M's joints by the same names with the
            predictors' bone lengths (a person fitted from keypoints has their own).
        perception: the occlusion models.
        predictor: a baseline ("zero-velocity", "lsq-velocity", "kalman", ...), "oracle" (the true motion),
            "oracle-now" (the true present, held), a shipped checkpoint
            name or a checkpoint file.
        config: rules, object, policy.
        control_hz: control rate [Hz].
        human_position: (x, y) of the human [m]; it faces +x, the arm.
        seed: seeds the occlusion.
        predictor_params: the baseline predictor's parameters (e.g. ``{"window": 6}`` for lsq-velocity).
        predictor_runtime: what runs a checkpoint's network: "torch" or "onnxruntime" (:mod:`unimask.export`).
        robot: the manipulator and the names of its parts (:class:`sim.assets.RobotAdapter`).
        human_yaw_deg: the clip's placement heading about +z [deg].
        robot_faces: (x, y) the robot's ready pose and goal are laid out towards [m]; default ``human_position``.
    """

    default_policy = HandoverPolicy  # the built-in policy, when [handover] policy is ""
    view_class = TaskView  # what a policy reads of the task
    event_time = "time_to_handover"  # the censored time the sweep summarises: "<event_time>_s" per episode
    sweep_plot_keys = (("success_rate", "success_rate"), ("time_to_handover_rmst_s", "time_to_handover_rmst"),
                       ("forecast_mm.400_mean", "forecast_mm.400"))

    def __init__(self, clip: Clip, skeleton: Skeleton, perception: PerceptionConfig | None = None,
                 predictor: str = "h36m-world", config: HandoverConfig | None = None, *,
                 control_hz: float = 25.0, human_position: tuple[float, float] = (0.0, 0.0), seed: int = 0,
                 predictor_params: dict | None = None, robot: RobotAdapter = PANDA,
                 predictor_runtime: str = "torch", human_yaw_deg: float = 0.0,
                 robot_faces: tuple[float, float] | None = None) -> None:
        perception, config = perception or PerceptionConfig(), config or HandoverConfig()
        self.robot = robot
        self.config, self.clip, self.skeleton, self.control_hz = config, clip, skeleton, control_hz
        self.dt = 1.0 / control_hz
        side = config.hand.capitalize()
        self._joints = {name: skeleton.index(name) for name in (f"{side}Hand", f"{side[0]}_Wrist_End")}
        predicted = self._predicted_rows = list(skeleton.predicted)  # a full pose's rows of a predicted one
        self._predicted_joints = {name: predicted.index(j) for name, j in self._joints.items()}
        self.object_shape, self.object_mass_kg = config.draw_object(seed)
        # The human is built on the clip's tree (its own bone lengths); the predictor sees ``skeleton``'s joints.
        scene = build_scene(robot, clip.skeleton, clip, human_position=human_position, human_yaw_deg=human_yaw_deg,
                            extend=self._add_object)
        self.model, self.data, self.replay = scene
        robot.check(self.model)
        robot.configure(self.model)
        self.substeps = max(1, round(self.dt / self.model.opt.timestep))
        self.arm = ArmRetargeter(self.model, self.data, robot.ee_site, velocity_limits=robot.velocity_limits or None,
                                 control_dt=self.dt,
                                 gripper_actuator=(robot.gripper_actuator, *robot.gripper_ctrl)
                                 if robot.gripper_actuator else None,
                                 avoid=[pair for pair in self.avoided_pairs() if pair[2] > 0.0],
                                 track_feedback=robot.track_feedback, max_speed_mps=config.max_speed_mps)
        self._object_body = self.model.body("handover_object").id
        self._object_geom = self.model.geom("handover_object").id
        self.fingers = Fingers(self.model, robot.finger_geoms, self._object_geom)
        self._weld = self.model.equality("handover_grip").id
        self._holder = self.model.body_mocapid[self.model.body("handover_holder").id]
        self._object_qadr = self.model.jnt_qposadr[self.model.body_jntadr[self._object_body]]
        self._robot_base_xy = self.model.body(robot.base_body).pos[:2].copy()
        self.robot_geoms = subtree_geoms(self.model, robot.base_body)
        self._robot_geom_set = set(self.robot_geoms.tolist())
        human_geoms = [g for g in range(self.model.ngeom) if self.model.geom(g).name.startswith("human/")]
        self.safety = SafetyMonitor(self.model, self.data, self.robot_geoms, human_geoms, self.dt, config.ssm)
        self._chest = predicted.index(skeleton.index("Spine1"))
        base = self.model.body(robot.base_body).pos
        self._human_xy = np.asarray(human_position if robot_faces is None else robot_faces, float)
        towards = np.append(self._human_xy - self._robot_base_xy, 0.0)
        towards /= max(np.linalg.norm(towards), 1e-9)
        left = np.cross(_UP, towards)
        self.ready_point = base + towards * config.ready_m[0] + _UP * config.ready_m[1]
        self.goal_point = base + towards * config.goal_m[0] + left * config.goal_m[1] + _UP * config.goal_m[2]
        delay = round(perception.total_delay_s * control_hz) / control_hz
        pipeline = build_perception(perception, self.model, self.data, self.replay.layout, skeleton, self.dt, seed)
        self.perceiver = make_perceiver(predictor, pipeline, skeleton, delay, self.replay, params=predictor_params,
                                        runtime=predictor_runtime)
        self.lookahead_frames = max(1, round(config.lookahead_s * self.perceiver.fps))
        self.ghost_frames = self.lookahead_frames  # the video's prediction ghost: the far end of the plan
        self.seed = seed
        self.policy = (load_policy(config.policy) if config.policy else self.default_policy)(self.view_class(self))
        self.reset(seed)

    # -- scene --

    def _add_object(self, spec: mujoco.MjSpec) -> None:
        cfg = self.config
        add_handover_object(spec, self.object_shape, cfg.object_radius_m, cfg.object_height_m, self.object_mass_kg)

    def avoided_pairs(self) -> list[tuple[np.ndarray, np.ndarray, float]]:
        """What the IK keeps apart, and how far: arm links (not the gripper) and the human; robot and table."""
        model, cfg = self.model, self.config
        robot = subtree_geoms(model, self.robot.base_body)
        moving = robot[model.body_weldid[model.geom_bodyid[robot]] != 0]
        gripper = subtree_geoms(model, model.body(int(model.site_bodyid[model.site(self.robot.ee_site).id])).name)
        arm = np.setdiff1d(moving, gripper)
        human = np.array([g for g in range(model.ngeom) if model.geom(g).name.startswith("human/")], dtype=int)
        table = np.array([g for g in range(model.ngeom) if model.geom(g).name.startswith("table")], dtype=int)
        return [(arm, human, cfg.ik_human_clearance_m), (moving, table, cfg.ik_table_clearance_m)]

    def _facing_robot(self, point: np.ndarray) -> np.ndarray:
        """Upright orientation (w, x, y, z) turned about z so that the object's x axis points at the robot's
        base: the human offers a box square to the gripper, as people do."""
        dx, dy = self._robot_base_xy - point[:2]
        yaw = np.arctan2(dy, dx)
        return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])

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
        self.data.mocap_quat[self._holder] = self._facing_robot(object_now)
        self.data.qpos[self._object_qadr:self._object_qadr + 7] = [*object_now, 1.0, 0.0, 0.0, 0.0]
        self.data.eq_active[self._weld] = 1
        mujoco.mj_forward(self.model, self.data)
        self._start_at_ready_pose()
        self.ready_position = self.data.site(self.robot.ee_site).xpos.copy()
        self._grasp_raise = self._measure_grasp_raise()
        self._setpoint = self.ready_position.copy()
        self.safety.reset()
        self.goal_time: float | None = None
        self._goal_s = 0.0
        self._carry_offset = np.zeros(3)
        self.pre_approach_contact_steps, self.first_pre_approach_contact = 0, None
        self.peak_joint_speed = np.zeros(len(self.arm.arm_dofs))
        self.ik_collision_steps = 0
        self.perceiver.reset(self.seed)
        # The hand's end scored alone too: where the handed object is is what the task depends on.
        self.log = ForecastLog(self.skeleton.predicted, self.control_hz, self.perceiver.fps,
                               hand=list(self._predicted_joints.values())[1])
        self.step_index = 0
        self.outcome: str | None = None
        self.success_time: float | None = None
        self.release_time: float | None = None
        self._touch_s = self._held_s = self._lost_s = 0.0
        self.hold_pose: tuple[np.ndarray, np.ndarray] | None = None
        self.policy.reset()
        self.phase_s = dict.fromkeys(getattr(self.policy, "PHASES", ()), 0.0)
        self.contact_steps, self.first_contact = 0, None
        self._human_contact_count = 0
        self.min_hand_distance = np.inf
        self.offered_true_s: float | None = None  # when the true hand was first offered
        self.setoff_s: float | None = None  # when the policy first left "wait"

    def restart(self, clip: Clip, seed: int) -> bool:
        """Start episode ``seed`` on ``clip`` in this task's compiled scene, as a new ``HandoverTask`` with
        that clip and seed would start it (bit for bit, tested): the object's mass is set in place, the
        human replays the new clip. False, and nothing changed, when that episode needs another scene: an
        object of another shape, or a clip on another skeleton."""
        shape, mass = self.config.draw_object(seed)
        if shape != self.object_shape or not same_tree(self.clip.skeleton, clip.skeleton):
            return False
        cfg = self.config
        set_object_mass(self.model, self.data, shape, cfg.object_radius_m, cfg.object_height_m, mass)
        self.clip, self.object_mass_kg = clip, mass
        self.replay.set_clip(clip)
        self.perceiver.follow_clip(self.replay)
        self.reset(seed)
        return True

    def _start_at_ready_pose(self) -> None:
        """Put the arm (joints and actuator targets) at the ready pose, solved by IK from the home keyframe."""
        self.arm.reset()
        _, quat = self.approach_rotation(np.append(self._human_xy, self.ready_point[2]))
        command = self.arm.solve(self.ready_point, quat, gripper="open", iterations=200, placing=True)
        for name, q in zip(self.arm.arm_joints, command.joint_targets):
            self.data.qpos[self.model.jnt_qposadr[self.model.joint(name).id]] = q
        self.data.ctrl[:] = command.ctrl
        mujoco.mj_forward(self.model, self.data)
        self.arm.reset()

    def _measure_grasp_raise(self) -> float:
        """The grasp point's height above the object's centre for this robot's palm and this object (see
        :func:`grasp_raise_m`; the palm ``grasp_depth_m`` further from the object's axis); 0 for a horizontal
        approach, whatever the palm."""
        cfg = self.config
        if cfg.approach_pitch_deg == 0.0:
            return 0.0
        fingers = {self.model.geom(name).id for name in self.robot.finger_geoms}
        clearance = palm_clearance_m(self.model, self.data, self.robot.ee_site, self._robot_geom_set, fingers)
        return grasp_raise_m(np.radians(cfg.approach_pitch_deg), cfg.object_radius_m, cfg.object_height_m / 2.0,
                             clearance + cfg.grasp_depth_m)

    def grasp_point(self, object_centre: np.ndarray) -> np.ndarray:
        """Where the gripper's grasp point goes on an object centred at ``object_centre`` [m]: the centre,
        raised on a tilted approach so that the palm clears the object's top (:func:`grasp_raise_m`), and
        ``grasp_depth_m`` back along the approach (the object held nearer the fingertips, so the raise is
        smaller)."""
        point = object_centre + _UP * self._grasp_raise
        if self.config.grasp_depth_m:
            point = point + self.approach_rotation(object_centre)[0] * self.config.grasp_depth_m
        return point

    @property
    def done(self) -> bool:
        return self.outcome is not None

    @property
    def steps_total(self) -> int:
        """The most control steps an episode takes (its timeout)."""
        return int(round(self.config.timeout_s * self.control_hz))

    def step_columns(self, record: HandoverStep) -> dict:
        """steps.csv's handover columns for one step."""
        return step_columns(record)

    def status(self, record: HandoverStep) -> str:
        return f"phase {record.phase}   outcome {self.outcome or '-'}"

    @property
    def phase(self) -> str:
        """What the policy is doing (the built-in's phases: wait, reach, approach, close, carry)."""
        return self.policy.phase

    @property
    def predicted_hand(self) -> dict[str, int]:
        """The offering hand's rows (wrist, hand end) in a predicted pose (P, 3), for :meth:`object_point`."""
        return self._predicted_joints

    @property
    def carry_target(self) -> np.ndarray:
        """Where the gripper goes to carry the held object to the goal [m] (valid once ``hold_pose`` is set)."""
        return self.goal_point + self._carry_offset

    @property
    def object_true(self) -> np.ndarray:
        """(3,) where the object truly is now [m]: its body in the simulation at this step's sensing, in the
        human's hand, in the gripper or falling."""
        return self._object_true

    @property
    def human_holds(self) -> bool:
        return bool(self.data.eq_active[self._weld])

    def approach_rotation(self, object_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unit approach direction (object → gripper: towards the robot, and up by ``approach_pitch_deg``)
        and the gripper quaternion (w, x, y, z).

        Gripper frame: z (towards the fingertips) points at the human, tilted down by the pitch; y (finger
        travel) horizontal, so the fingers close on an upright object's sides whatever the pitch.
        """
        towards_robot = np.append(self._robot_base_xy - object_world[:2], 0.0)
        towards_robot /= max(np.linalg.norm(towards_robot), 1e-9)
        pitch = np.radians(self.config.approach_pitch_deg)
        away = towards_robot * np.cos(pitch) + _UP * np.sin(pitch)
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

    def seen_object_point(self, percept: Percept) -> np.ndarray | None:
        """The object's centre from the offering hand's observed joints at this step, None when any is hidden."""
        rows = list(self._joints.values())
        if not percept.visible[rows].all():
            return None
        return self.object_point(percept.observed, self._joints)

    def meeting_point(self, percept: Percept) -> np.ndarray | None:
        """Where the gripper should meet the object (its centre, world [m]), or None while no hand is offered.

        The handover happens where the hand comes to rest: the first frame, of the reconstruction and (when
        anticipating) the forecast up to ``lookahead_s``, at which the hand is offered and the object moves
        slower than ``rest_speed_mps``. When no frame rests (the forecast says the hand is still moving a
        second ahead), the forecast does not say where the hand will stop, so the robot does not guess: the
        present object point if the hand is offered now (what the reactive robot does), else None. Taking
        the last extrapolated frame instead sent velocity extrapolators (whose forecasts never rest) far past
        the real meeting point.
        """
        cfg = self.config
        frames = [percept.now]
        if cfg.anticipation:
            frames += list(percept.future[: self.lookahead_frames])
        points = [self.object_point(pose, self._predicted_joints) for pose in frames]
        for k, (pose, point) in enumerate(zip(frames, points)):
            if not self.offered(pose):
                continue
            # Speed over the step to the next frame (from the previous one at the last frame; 0 for one frame).
            other = points[k + 1] if k + 1 < len(points) else points[max(k - 1, 0)]
            if np.linalg.norm(other - point) * self.perceiver.fps < cfg.rest_speed_mps:
                return point
        return points[0] if self.offered(frames[0]) else None

    def limit_speed(self, target: np.ndarray) -> np.ndarray:
        """Move the gripper's setpoint towards ``target`` by at most ``max_speed_mps`` per control period."""
        step = target - self._setpoint
        norm = np.linalg.norm(step)
        max_step = self.config.max_speed_mps * self.dt
        self._setpoint = self._setpoint + (step * (max_step / norm) if norm > max_step else step)
        return self._setpoint.copy()

    def perceive(self) -> Percept:
        """Pose the human at the current time, move the held object with it, and run perception."""
        return self.accept(self.perceiver.resolve(self.sense()))

    def sense(self) -> Sensed:
        """Perception's first half (:func:`sim.tasks.perceiver.perceive_together` batches the second): pose the
        human, move the held object with it, run the sensor."""
        t = self.step_index * self.dt
        self.replay.set_time(t)
        truth = self.replay.joint_positions_world()
        held_at = self.object_point(truth, self._joints)
        if self.offered_true_s is None and self.offered(truth[self._predicted_rows]):
            self.offered_true_s = t
        if self.human_holds and self._touch_s == 0.0:  # once the robot grips, the human holds the object still
            self.data.mocap_pos[self._holder] = held_at
            self.data.mocap_quat[self._holder] = self._facing_robot(held_at)
        # Where the object is in the simulation now, whoever holds it (steps.csv's object columns).
        self._object_true = self.data.xpos[self._object_body].copy()
        return self.perceiver.sense(t, truth)

    def accept(self, percept: Percept) -> Percept:
        """Log this step's percept (the open-loop forecast error is scored from the log)."""
        self.log.add(percept)
        return percept

    def act(self, ctrl: np.ndarray) -> None:
        """Apply a full ctrl vector, step the physics one control period, then apply the rules."""
        self.data.ctrl[:] = ctrl
        for _ in range(self.substeps):
            mujoco.mj_step(self.model, self.data)
        self._apply_rules(self.step_index * self.dt + self.dt)
        self.step_index += 1

    def step(self, percept: Percept | None = None) -> HandoverStep:
        """One control step with the scenario's policy (the built-in :class:`HandoverPolicy` by default), on
        ``percept`` when it was already perceived (:func:`sim.tasks.perceiver.perceive_together`)."""
        percept = self.perceive() if percept is None else percept
        start = time.perf_counter()
        ee = self.data.site(self.robot.ee_site).xpos.copy()
        target, quat, gripper = check_command(self.policy, self.policy(percept, ee), self.config.policy,
                                              self.step_index + 1, percept.t)
        self.phase_s[self.phase] = self.phase_s.get(self.phase, 0.0) + self.dt  # where the episode's time goes
        if self.setoff_s is None and self.phase != "wait":
            self.setoff_s = percept.t
        command = self.arm.solve(self.limit_speed(target), quat, gripper=gripper)
        self.ik_collision_steps += command.collision_engaged
        plan_ms = (time.perf_counter() - start) * 1e3
        self.act(command.ctrl)
        return HandoverStep(
            percept.t, self.phase, percept, self._object_true.copy(),
            self.object_point(percept.now, self._predicted_joints), command.target_pos_world,
            self.data.site(self.robot.ee_site).xpos.copy(), self.finger_gap(),
            self.fingers_on_object(), self.human_holds, self._human_contact_count, plan_ms, target.copy(),
            self.safety.distance)

    # -- rules --

    def fingers_on_object(self) -> int:
        """How many fingers (bodies, not geoms) touch the object."""
        return self.fingers.on_object(self.data)

    def finger_gap(self) -> float:
        """The gripper's opening [m] (:meth:`Fingers.gap`)."""
        return self.fingers.gap(self.data)

    def fingers_shut(self) -> bool:
        """Closed on nothing: the fingers nearer each other than half the object's width, which a held
        object would not let them come."""
        return self.finger_gap() < self.config.object_radius_m

    def _apply_rules(self, t: float) -> None:
        cfg = self.config
        self.safety.update()
        self.peak_joint_speed = np.maximum(self.peak_joint_speed, np.abs(self.data.qvel[self.arm.arm_dofs]))
        if self.phase in ("wait", "reach") and object_touches(self.data, self._object_geom, self._robot_geom_set):
            self.pre_approach_contact_steps += 1
            self.first_pre_approach_contact = self.first_pre_approach_contact or round(t, 6)
        contacts = robot_human_contacts(self.model, self.data)
        self._human_contact_count = len(contacts)
        ee = self.data.site(self.robot.ee_site).xpos
        hand_end = self.data.xpos[self.replay.layout.body_ids[list(self._joints.values())[1]]]
        self.min_hand_distance = min(self.min_hand_distance, float(np.linalg.norm(ee - hand_end)))
        if contacts:
            self.contact_steps += 1
            self.first_contact = self.first_contact or contacts[0]
            return self._finish("contact")
        both = self.fingers_on_object() == 2
        if self.human_holds:
            self._touch_s = self._touch_s + self.dt if both else 0.0
            if self._touch_s >= cfg.release_after_s - 1e-9:
                self.data.eq_active[self._weld] = 0  # the human lets go
                self.release_time = t
                held_at, held_quat = self.data.site(self.robot.ee_site).xpos.copy(), np.empty(4)
                mujoco.mju_mat2Quat(held_quat, self.data.site(self.robot.ee_site).xmat)
                self.hold_pose = (held_at, held_quat)
                self._carry_offset = held_at - self.data.xpos[self._object_body]
        else:
            self._held_s = self._held_s + self.dt if both else 0.0
            self._lost_s = 0.0 if both else self._lost_s + self.dt
            if self.data.xpos[self._object_body][2] < cfg.drop_height_m or self._lost_s >= cfg.drop_after_s - 1e-9:
                return self._finish("drop")
            if self._held_s >= cfg.hold_s - 1e-9 and self.success_time is None:
                self.success_time = t  # handed over
            at_goal = np.linalg.norm(self.data.xpos[self._object_body] - self.goal_point) <= cfg.goal_tolerance_m
            self._goal_s = self._goal_s + self.dt if (both and at_goal and self.success_time is not None) else 0.0
            if self.success_time is not None and (not cfg.carry or self._goal_s >= cfg.goal_hold_s - 1e-9):
                self.goal_time = t
                return self._finish("success")
        if t >= cfg.timeout_s - 1e-9:
            self._finish("timeout")

    def _finish(self, outcome: str) -> None:
        if self.outcome is None:
            self.outcome = outcome

    # -- results --

    def metrics(self) -> dict:
        """The episode's metrics (deterministic for a seed: no wall-clock times here)."""
        return episode_metrics(self)

"""Teleoperation under latency: an avatar mirrors the human across a communication delay.

The avatar stands ``avatar_offset_m`` beside the human and receives the perceived pose ``latency_s`` late
(plus any perception delay). Without compensation it is driven by the reconstruction of that late frame,
so it trails the human by the latency; with ``compensate`` it is driven by the forecast ``latency_s``
ahead of the late frame, which is the predictor's estimate of the human *now*. Both go through the same
retargeting (:class:`sim.retarget.AvatarRetargeter`: scaling onto the avatar's bones, then mink IK).

The avatar needs joints the predictor does not predict (the hips): :class:`TrunkCompletion` carries them
with the trunk (chest and shoulders) from the last frame that showed them.

The link: ``latency_s`` of base latency, optionally network jitter (each frame's extra delay exponential
with mean ``jitter_s``) behind a jitter buffer of ``jitter_buffer_s`` (frames later than the buffer are
lost; the buffer adds to the latency the forecast must bridge) and packet loss (``packet_loss_p`` per
frame, independent).

Metrics: the avatar's keypoint sites against the true human at the same instant, scaled onto the avatar
the same way (the reference the avatar would reach with no latency and perfect perception), over the
steps after ``warmup_s`` (the start-up transient: the link's delay fills and the avatar settles):

- ``tracking_error_mean_m``: mean over those steps and the error sites of each site's distance (world frame).
- ``tracking_error_p95_m``: the 95th percentile of the same per-site, per-step distances (pooled).
- ``tracking_error_root_relative_mean_m`` / ``_p95_m``: the same with each pose taken relative to its own
  pelvis site (avatar sites minus the avatar's pelvis, reference minus the reference pelvis): the pose
  error without the root's translation, which dominates on a long walk.
- per limb, mean and p95 of its sites; the residual lag, i.e. the time shift that best aligns the avatar
  with the true human (over all steps).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import NamedTuple

import mujoco
import numpy as np

from sim.human import R_WORLD_FROM_SKEL
from sim.human_replay import same_tree
from sim.humanoid import humanoid_file, humanoid_scene_spec
from sim.retarget import AvatarRetargeter
from sim.tasks.common import check_ranges
from sim.tasks.forecast_log import ForecastLog
from sim.tasks.perceiver import Percept, Sensed, make_perceiver
from sim.tasks.perception import PerceptionConfig, build_perception
from sim.tasks.protocol import xyz_columns
from sim.tasks.scene import build_scene
from unimask.data.synthetic import Clip
from unimask.skeleton import Skeleton, fk

__all__ = ["LIMB_SITES", "TeleopConfig", "TeleopStep", "TeleopTask", "TrunkCompletion"]

LIMB_SITES = {
    "trunk": ("pelvis", "head"),
    "left_arm": ("left_hand", "left_elbow"),
    "right_arm": ("right_hand", "right_elbow"),
    "left_leg": ("left_foot", "left_knee"),
    "right_leg": ("right_foot", "right_knee"),
}
_TRUNK_FRAME = ("Spine1", "LeftArm", "RightArm")
_LIMIT_TOLERANCE_RAD = 0.01  # a joint this far past its range counts as a joint-limit violation (0.57 deg)


@dataclass(frozen=True)
class TeleopConfig:
    """Latency, compensation and the avatar's placement.

    Attributes:
        latency_s: communication latency between perception and avatar [s].
        compensate: drive the avatar with the forecast ``latency_s`` ahead (else the late reconstruction).
        avatar_offset_m: (x, y) of the avatar relative to the human [m].
        duration_s: episode length [s] (at most the clip's).
        max_lag_s: residual-lag search range, ± [s].
        warmup_s: steps before this are left out of the tracking metrics [s] (in an episode shorter than
            that, all but the last step).
        jitter_s: mean of the exponential network jitter [s] (0: none).
        jitter_buffer_s: jitter buffer [s]: frames later than this are lost; adds to the latency.
        packet_loss_p: probability that a frame is lost on the link [-].
        avatar_mjcf: a humanoid robot's MJCF file as the avatar ("" for the built-in ``assets/avatar.xml``),
            checked when the config is made (:mod:`sim.humanoid`).
        avatar_keypoints: that robot's keypoint table (:data:`sim.humanoid.HUMANOID_KEYPOINTS`: "g1").
        avatar_kinematic: the avatar takes each retargeted pose exactly (a kinematic reference, as motion
            retargeting tools output) instead of being driven to it by its servos and the pelvis weld; the
            IK's joint limits then hold for the avatar too.
    """

    latency_s: float = 0.2
    compensate: bool = True
    avatar_offset_m: tuple[float, float] = (0.0, 1.2)
    duration_s: float = 10.0
    max_lag_s: float = 0.6
    warmup_s: float = 1.0
    jitter_s: float = 0.0
    jitter_buffer_s: float = 0.0
    packet_loss_p: float = 0.0
    avatar_mjcf: str = ""
    avatar_keypoints: str = "g1"
    avatar_kinematic: bool = False

    def __post_init__(self) -> None:
        if self.avatar_mjcf:
            humanoid_file(self.avatar_mjcf, self.avatar_keypoints)
        elif self.avatar_keypoints != type(self).avatar_keypoints:  # the built-in avatar has its own sites
            raise ValueError(f"avatar_keypoints = {self.avatar_keypoints!r} is the keypoint table of a humanoid given by "
                             "avatar_mjcf; the built-in avatar has its own: give avatar_mjcf = FILE or leave it out")
        check_ranges(self, {"latency_s": (0.0, 1.0, "[s]"), "avatar_offset_m": (-10.0, 10.0, "[m]"),
                            "duration_s": (0.1, 600.0, "[s]"), "max_lag_s": (0.0, 2.0, "[s]"),
                            "warmup_s": (0.0, 60.0, "[s]"), "jitter_s": (0.0, 1.0, "[s]"),
                            "jitter_buffer_s": (0.0, 1.0, "[s]"), "packet_loss_p": (0.0, 0.95, "[-]")})


def _trunk_frame(points: np.ndarray) -> np.ndarray:
    """(3, 3) orthonormal frame of the chest from (Spine1, LeftArm, RightArm) positions (3, 3)."""
    chest, left, right = points
    across = left - right
    up = (left + right) / 2.0 - chest
    x = across / max(np.linalg.norm(across), 1e-9)
    z = up - (up @ x) * x
    z /= max(np.linalg.norm(z), 1e-9)
    return np.column_stack([x, np.cross(z, x), z])


class TrunkCompletion:
    """Joints the predictor does not predict, carried rigidly with the chest frame (Spine1 and shoulders).

    Their offsets in the chest frame come from the last observation that showed them and the frame joints;
    until one does, from the skeleton's rest pose.
    """

    def __init__(self, skeleton: Skeleton) -> None:
        self.skeleton = skeleton
        predicted = list(skeleton.predicted)
        self.missing = np.array([j for j in range(skeleton.num_joints) if j not in predicted])
        self._frame_all = np.array([skeleton.index(n) for n in _TRUNK_FRAME])
        self._frame_predicted = np.array([predicted.index(j) for j in self._frame_all])
        self._predicted = np.array(predicted)
        rest = fk(skeleton, np.broadcast_to(np.eye(3), (skeleton.num_joints, 3, 3)).copy()) @ R_WORLD_FROM_SKEL.T
        self._rest = self._offsets(rest)
        self.reset()

    def reset(self) -> None:
        self.offsets = self._rest.copy()

    def _offsets(self, joints: np.ndarray) -> np.ndarray:
        frame = _trunk_frame(joints[self._frame_all])
        return (joints[self.missing] - joints[self._frame_all[0]]) @ frame

    def update(self, observed: np.ndarray, visible: np.ndarray) -> None:
        """Learn the offsets from an observation (J, 3) when it shows the frame and all missing joints."""
        if visible[self._frame_all].all() and visible[self.missing].all():
            self.offsets = self._offsets(observed)

    def complete(self, predicted_joints: np.ndarray) -> np.ndarray:
        """(J, 3) all joints from the (P, 3) predicted ones."""
        full = np.empty((self.skeleton.num_joints, 3))
        full[self._predicted] = predicted_joints
        frame_points = predicted_joints[self._frame_predicted]
        full[self.missing] = frame_points[0] + self.offsets @ _trunk_frame(frame_points).T
        return full


class TeleopStep(NamedTuple):
    """One control step of teleoperation (world frame, metres)."""

    t: float
    percept: Percept
    avatar_sites: np.ndarray  # (S, 3) error sites after the physics steps
    reference_sites: np.ndarray  # (S, 3) the true human now, scaled onto the avatar
    error_m: float  # mean over the error sites
    plan_ms: float  # completion + IK


class TeleopTask:
    """One teleoperation episode on the scene with the avatar.

    Args:
        clip: the human's motion (y-up skeleton frame); the human is built on ``clip.skeleton``.
        skeleton: the predictor's skeleton (Human3.6M, 32 joints). A clip on another tree (CMU) is mapped
            onto it joint by joint (:func:`unimask.skeleton.joint_map`) after the sensor; the avatar and the
            error reference then use the mapped joints.
        perception: occlusion models; its ``delay_s`` adds to the latency.
        predictor: a baseline ("zero-velocity", "lsq-velocity", "kalman", ...), "oracle" (the true motion),
            "oracle-now" (the true present, held), a shipped checkpoint
            name or a checkpoint file.
        config: latency, compensation, placement.
        control_hz: control rate [Hz].
        human_position: (x, y) of the human [m].
        seed: seeds the occlusion.
        predictor_params: the baseline predictor's parameters (e.g. ``{"window": 6}`` for lsq-velocity).
        predictor_runtime: what runs a checkpoint's network: "torch" or "onnxruntime" (:mod:`unimask.export`).
    """

    event_time = "time_to_handover"  # no event in teleop: its sweep rows have no outcome
    sweep_plot_keys = (("tracking_error_mean_m_mean", "tracking_error_mean_m"), ("residual_lag_s_mean", "residual_lag_s"),
                       ("forecast_mm.400_mean", "forecast_mm.400"))

    def __init__(self, clip: Clip, skeleton: Skeleton, perception: PerceptionConfig | None = None,
                 predictor: str = "h36m-world", config: TeleopConfig | None = None, *, control_hz: float = 25.0,
                 human_position: tuple[float, float] = (0.0, 0.0), seed: int = 0,
                 predictor_params: dict | None = None, predictor_runtime: str = "torch") -> None:
        perception, config = perception or PerceptionConfig(), config or TeleopConfig()
        self.config, self.clip, self.skeleton, self.control_hz = config, clip, skeleton, control_hz
        self.dt = 1.0 / control_hz
        avatar = humanoid_scene_spec(config.avatar_mjcf, config.avatar_keypoints) if config.avatar_mjcf else "avatar"
        self.model, self.data, self.replay = build_scene(avatar, clip.skeleton, clip, human_position=human_position)
        self.substeps = max(1, round(self.dt / self.model.opt.timestep))
        offset = (*config.avatar_offset_m, 0.0)
        # the avatar's root: the body the weld "avatar_root" ties to the anchor
        root = self.model.body(self.model.eq_obj2id[self.model.equality("avatar_root").id]).name
        self.avatar = AvatarRetargeter(self.model, self.data, skeleton=skeleton, offset_world=offset, root_body=root)
        self._anchor = self.model.body("avatar_anchor").mocapid[0]
        self.sites = self.avatar.mapping.error_sites
        self._site_ids = [self.model.site(s).id for s in self.sites]
        self._limb_columns = {limb: [self.sites.index(s) for s in group if s in self.sites]
                              for limb, group in LIMB_SITES.items()}
        joints = [self.model.joint(n).id for n in self.avatar.actuated_joints]
        self._joint_qadr, self._joint_range = self.model.jnt_qposadr[joints], self.model.jnt_range[joints]
        total = _link_perception(perception, config, control_hz)
        pipeline = build_perception(total, self.model, self.data, self.replay.layout, clip.skeleton, self.dt, seed)
        self.perceiver = make_perceiver(predictor, pipeline, skeleton, total.total_delay_s, self.replay,
                                        params=predictor_params, aliases=getattr(clip, "meta", {}).get("joint_map"),
                                        runtime=predictor_runtime)
        self.lead_frames = round(total.total_delay_s * self.perceiver.fps) if config.compensate else 0
        self.ghost_frames = self.lead_frames  # the video's prediction ghost: what drives the avatar
        self.completion = TrunkCompletion(skeleton)
        self.steps_total = int(round(min(config.duration_s, self.replay.duration) * control_hz))
        self.seed = seed
        self.reset(seed)

    def restart(self, clip: Clip, seed: int) -> bool:
        """Start episode ``seed`` on ``clip`` in this task's compiled scene, as a new ``TeleopTask`` with that
        clip and seed would (bit for bit, tested); False, and nothing changed, for a clip on another skeleton
        or with another joint map."""
        aliases = getattr(clip, "meta", {}).get("joint_map")
        if not same_tree(self.clip.skeleton, clip.skeleton) or aliases != getattr(self.clip, "meta", {}).get("joint_map"):
            return False
        self.clip = clip
        self.replay.set_clip(clip)
        self.perceiver.follow_clip(self.replay)
        self.steps_total = int(round(min(self.config.duration_s, self.replay.duration) * self.control_hz))
        self.reset(seed)
        return True

    def reset(self, seed: int | None = None) -> None:
        mujoco.mj_resetData(self.model, self.data)
        self.seed = self.seed if seed is None else seed
        self.replay.set_time(0.0)
        mujoco.mj_forward(self.model, self.data)
        self.avatar.reset()
        self.perceiver.reset(self.seed)
        self.completion.reset()
        self.log = ForecastLog(self.skeleton.predicted, self.control_hz, self.perceiver.fps)
        self.step_index = 0
        self._avatar_track: list[np.ndarray] = []
        self._reference_track: list[np.ndarray] = []
        self._limit_excess: list[float] = []
        self._rest = (self.data.ctrl.copy(), self.data.mocap_pos[self._anchor].copy(),
                      self.data.mocap_quat[self._anchor].copy())
        self._driven = False

    @property
    def done(self) -> bool:
        return self.step_index >= self.steps_total

    def perceive(self) -> Percept:
        """Pose the human at the current time and run perception."""
        return self.accept(self.perceiver.resolve(self.sense()))

    def sense(self) -> Sensed:
        """Perception's first half (:func:`sim.tasks.perceiver.perceive_together` batches the second)."""
        t = self.step_index * self.dt
        self.replay.set_time(t)
        return self.perceiver.sense(t, self.replay.joint_positions_world())

    def accept(self, percept: Percept) -> Percept:
        """Log this step's percept and update the trunk completion with what was seen."""
        self.log.add(percept)
        self.completion.update(percept.observed, percept.visible)
        return percept

    def drive_pose(self, percept: Percept) -> np.ndarray:
        """(J, 3) the pose sent to the avatar: the forecast ``lead_frames`` ahead, or the reconstruction."""
        k = min(self.lead_frames, len(percept.future))
        return self.completion.complete(percept.future[k - 1] if k > 0 else percept.now)

    def reference(self, truth: np.ndarray) -> np.ndarray:
        """(S, 3) the true pose scaled onto the avatar at its offset (what perfect tracking would show)."""
        targets = self.avatar.scaled_targets(self.avatar.keypoint_dict(truth))
        return np.array([targets[s] for s in self.sites])

    def act(self, ctrl: np.ndarray, pelvis_pos: np.ndarray, pelvis_quat: np.ndarray, qpos: np.ndarray | None) -> None:
        """Apply joint targets and the pelvis pose, step one control period (``qpos`` snaps the first step)."""
        self.data.ctrl[:] = ctrl
        self.data.mocap_pos[self._anchor], self.data.mocap_quat[self._anchor] = pelvis_pos, pelvis_quat
        if qpos is not None:
            self.data.qpos[:] = qpos
            mujoco.mj_forward(self.model, self.data)
        for _ in range(self.substeps):
            mujoco.mj_step(self.model, self.data)
        self.step_index += 1

    def step_columns(self, record: TeleopStep) -> dict:
        """steps.csv's teleop columns for one step: the tracking error, per limb, and the pelvis."""
        site_error = np.linalg.norm(record.avatar_sites - record.reference_sites, axis=-1)
        limbs = {f"error_{limb}_m": round(float(site_error[cols].mean()), 6) for limb, cols in self._limb_columns.items()}
        return {"tracking_error_m": round(record.error_m, 6), **limbs,
                **xyz_columns("avatar_pelvis", record.avatar_sites[0]),
                **xyz_columns("reference_pelvis", record.reference_sites[0])}

    def status(self, record: TeleopStep) -> str:
        return f"tracking error {100 * record.error_m:.1f} cm"

    def step(self, percept: Percept | None = None) -> TeleopStep:
        """One control step with the built-in retargeting, on ``percept`` when it was already perceived
        (:func:`sim.tasks.perceiver.perceive_together`)."""
        percept = self.perceive() if percept is None else percept
        if percept.obs_time < 0.0:
            # The link has delivered nothing yet: the avatar holds its rest pose (retargeting the empty pose,
            # every keypoint at one point, drove it against its joint limits).
            self.act(*self._rest, None)
            return self.record(percept, 0.0)
        start = time.perf_counter()
        command = self.avatar.retarget(self.drive_pose(percept))
        plan_ms = (time.perf_counter() - start) * 1e3
        self.act(command.ctrl, command.pelvis_pos_world, command.pelvis_quat_world,
                 None if self._driven else command.qpos)  # the first command snaps the avatar into place
        if self.config.avatar_kinematic:
            self.data.qpos[:], self.data.qvel[:] = command.qpos, 0.0
            mujoco.mj_forward(self.model, self.data)
        self._driven = True
        return self.record(percept, plan_ms)

    def record(self, percept: Percept, plan_ms: float = 0.0) -> TeleopStep:
        """Score the avatar now against the true human of ``percept`` (after the step's physics) and keep it
        for the episode's metrics; an environment whose agent drives the avatar calls it once per step."""
        sites = self.data.site_xpos[self._site_ids].copy()
        reference = self.reference(percept.truth)
        self._avatar_track.append(sites)
        self._reference_track.append(reference)
        q, (lo, hi) = self.data.qpos[self._joint_qadr], self._joint_range.T
        self._limit_excess.append(float(np.maximum(np.maximum(lo - q, q - hi), 0.0).max()))
        error = float(np.linalg.norm(sites - reference, axis=-1).mean())
        return TeleopStep(percept.t, percept, sites, reference, error, plan_ms)

    def residual_lag_s(self) -> float | None:
        """The shift τ [s] (within ± ``max_lag_s``) minimising the error between avatar(t) and human(t − τ)."""
        if len(self._avatar_track) < 2:
            return None
        avatar, reference = np.array(self._avatar_track), np.array(self._reference_track)
        max_shift = min(int(round(self.config.max_lag_s * self.control_hz)), len(avatar) // 2)
        errors = {}
        for shift in range(-max_shift, max_shift + 1):
            a = avatar[max(shift, 0): len(avatar) + min(shift, 0)]
            r = reference[max(-shift, 0): len(reference) - max(shift, 0)]
            errors[shift] = float(np.linalg.norm(a - r, axis=-1).mean())
        return round(min(errors, key=errors.get) / self.control_hz, 6)

    def metrics(self) -> dict:
        """The episode's tracking metrics [m] after the warm-up, residual lag [s], open-loop forecast error."""
        warmup = min(int(round(self.config.warmup_s * self.control_hz)), len(self._avatar_track) - 1)
        if warmup < 0:
            return {"steps": 0}
        avatar, reference = np.array(self._avatar_track)[warmup:], np.array(self._reference_track)[warmup:]
        err = np.linalg.norm(avatar - reference, axis=-1)  # (T, S)
        pelvis = self.sites.index("pelvis")
        relative = np.linalg.norm((avatar - avatar[:, pelvis: pelvis + 1])
                                  - (reference - reference[:, pelvis: pelvis + 1]), axis=-1)
        relative = np.delete(relative, pelvis, axis=1)  # the pelvis itself is zero by construction
        per_limb = {}
        for limb, sites in LIMB_SITES.items():
            cols = [self.sites.index(s) for s in sites if s in self.sites]
            per_limb[limb] = {"mean_m": round(float(err[:, cols].mean()), 6),
                              "p95_m": round(float(np.percentile(err[:, cols], 95)), 6)}
        return {
            "tracking_error_mean_m": round(float(err.mean()), 6),
            "tracking_error_p95_m": round(float(np.percentile(err, 95)), 6),
            "tracking_error_root_relative_mean_m": round(float(relative.mean()), 6),
            "tracking_error_root_relative_p95_m": round(float(np.percentile(relative, 95)), 6),
            "warmup_s": round(warmup * self.dt, 6),
            "tracking_error_per_limb": per_limb,
            "residual_lag_s": self.residual_lag_s(),
            # the simulated avatar's joints beyond their ranges (the IK targets never are: ConfigurationLimit)
            "joint_limit_violation_steps": int(sum(e > _LIMIT_TOLERANCE_RAD for e in self._limit_excess)),
            "max_joint_limit_excess_rad": round(max(self._limit_excess, default=0.0), 6),
            "latency_s": round(self.perceiver.delay_s, 6),
            "compensated": self.config.compensate,
            "steps": self.step_index,
            "episode_s": round(self.step_index * self.dt, 6),
            **self.log.summary(),
        }


def _link_perception(perception: PerceptionConfig, config: TeleopConfig, control_hz: float) -> PerceptionConfig:
    """The perception chain with the teleoperation link folded in: latency and jitter buffer added to the
    delay (rounded to control steps), the link's jitter, and its packet loss combined with frame drops."""
    jitter = config.jitter_s or perception.jitter_s
    buffer = (config.jitter_buffer_s if config.jitter_s else perception.jitter_buffer_s) if jitter else 0.0
    steps = round((perception.delay_s + config.latency_s + buffer) * control_hz)
    drop = 1.0 - (1.0 - perception.frame_drop_p) * (1.0 - config.packet_loss_p)
    return PerceptionConfig(**{**perception.__dict__, "delay_s": max(steps / control_hz - buffer, 0.0),
                               "jitter_s": jitter, "jitter_buffer_s": buffer, "frame_drop_p": drop})

"""One closed-loop control step, stage by stage, on the default scene (table, 7-DoF arm, replayed human).

    clip frame t → human qpos → mj_kinematics → true joints (world, m)
      → occlusion + noise + delay (seeded) → observed joints + visibility
      → StreamingPredictor → reconstruction of now + forecast t+1..t+H
      → policy (here: the gripper follows the predicted hand ``lookahead_s`` ahead)
      → mink IK → arm joint targets → position actuators → mj_step × k

Every stage is timed, so ``unimask-sim bench`` can report where a control step's time goes. The task
layer (handover, teleop) builds its rules and metrics on :class:`ClosedLoop`.

The predictor works in the skeleton's y-up frame (as trained); observations are rotated into it and its
output back into the z-up world: the rotation is the only difference, positions stay in metres.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import NamedTuple

import mujoco
import numpy as np

from sim.assets import load_scene_spec
from sim.human import R_WORLD_FROM_SKEL, HumanReplay, attach_human, human_contacts
from sim.occlusion import Delay, GaussianNoise, LimbBursts, LineOfSight, OcclusionPipeline, limb_groups
from sim.retarget import ArmRetargeter
from sim.tasks.common import make_predictor
from unimask.data.synthetic import make_clip
from unimask.skeleton import h36m_skeleton

__all__ = ["LoopConfig", "ClosedLoop", "StepRecord", "STAGES", "make_predictor"]

STAGES = ("replay", "occlusion", "predictor", "retarget", "physics")


@dataclass(frozen=True)
class LoopConfig:
    """What one closed loop runs.

    Attributes:
        control_hz: control rate [Hz]; physics runs at the model's timestep in between.
        motion: a built-in motion name (``unimask.data.synthetic.BUILTIN_MOTIONS``).
        motion_kwargs: its parameters, e.g. ``{"hand": "right"}``.
        human_position: (x, y) of the human on the floor [m]; the human faces +x (towards the arm).
        predictor: "zero-velocity", "constant-velocity", a shipped checkpoint name, or a checkpoint path.
        burst_p: stationary probability that a limb is hidden (bursty per-limb occlusion).
        burst_s: mean burst length [s].
        line_of_sight: hide joints the "perception" camera cannot see.
        noise_m: Gaussian position noise σ [m].
        delay_s: perception delay [s].
        lookahead_s: how far ahead of now the arm aims on the forecast [s] (0: the reconstruction).
        hand: which of the human's hands the gripper follows ("right" or "left").
        seed: seeds the motion and the occlusion.
    """

    control_hz: float = 25.0
    motion: str = "reach_handover"
    motion_kwargs: dict = field(default_factory=dict)
    human_position: tuple[float, float] = (0.0, 0.0)
    predictor: str = "h36m-world"
    burst_p: float = 0.3
    burst_s: float = 0.4
    line_of_sight: bool = True
    noise_m: float = 0.005
    delay_s: float = 0.0
    lookahead_s: float = 0.4
    hand: str = "right"
    seed: int = 0


class StepRecord(NamedTuple):
    """What one control step saw and did (world frame, metres, seconds)."""

    t: float
    truth: np.ndarray  # (J, 3) all joints
    visible: np.ndarray  # (J,) bool
    now: np.ndarray  # (P, 3) reconstruction of the predicted joints
    future: np.ndarray  # (H, P, 3) forecast
    target: np.ndarray  # (3,) end-effector target
    ee: np.ndarray  # (3,) end-effector position after the physics steps
    contacts: list
    stage_ms: dict


class ClosedLoop:
    """The default scene with one replayed human, perception, predictor and the arm following a hand."""

    def __init__(self, config: LoopConfig = LoopConfig()) -> None:
        self.config = config
        self.skeleton = h36m_skeleton(22)
        spec = load_scene_spec("arm7")
        attach_human(spec, self.skeleton)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.clip = make_clip(config.motion, **{"seed": config.seed, **config.motion_kwargs})
        x, y = config.human_position
        self.replay = HumanReplay(self.model, self.data, self.skeleton, self.clip, position_world=(x, y, 0.0))
        self.arm = ArmRetargeter(self.model, self.data)
        self.dt = 1.0 / config.control_hz
        self.substeps = max(1, round(self.dt / self.model.opt.timestep))
        self.perception = self._perception()
        self.predictor = make_predictor(config.predictor, self.skeleton)
        self.hand_index = list(self.skeleton.predicted).index(self.skeleton.index(f"{config.hand.capitalize()}Hand"))
        self.lookahead_frames = round(config.lookahead_s * self.predictor.fps)
        self.reset()

    def _perception(self) -> OcclusionPipeline:
        cfg = self.config
        stages = []
        if cfg.line_of_sight:
            camera = self.model.cam("perception").pos.copy()
            stages.append(LineOfSight(self.model, self.data, self.replay.layout, camera))
        if cfg.burst_p > 0:
            stages.append(LimbBursts(cfg.burst_p, cfg.burst_s, limb_groups(self.skeleton), self.dt))
        if cfg.noise_m > 0:
            stages.append(GaussianNoise(cfg.noise_m))
        if cfg.delay_s > 0:
            stages.append(Delay(cfg.delay_s, self.dt))
        return OcclusionPipeline(stages, seed=cfg.seed)

    def reset(self) -> None:
        mujoco.mj_resetData(self.model, self.data)
        if self.model.nkey:
            mujoco.mj_resetDataKeyframe(self.model, self.data, 0)
        self.replay.set_time(0.0)
        mujoco.mj_forward(self.model, self.data)
        self.arm.reset()
        self.perception.reset(self.config.seed)
        self.predictor.reset()
        self.step_index = 0

    @property
    def duration(self) -> float:
        return self.replay.duration

    def step(self) -> StepRecord:
        """Advance one control step; returns what happened, with the time per stage [ms]."""
        t = self.step_index * self.dt
        timer = _StageTimer()
        self.replay.set_time(t)
        truth = self.replay.joint_positions_world()
        timer.lap("replay")
        obs = self.perception(t, truth)
        timer.lap("occlusion")
        predicted = list(self.skeleton.predicted)
        self.predictor.observe(obs.positions[predicted] @ R_WORLD_FROM_SKEL, obs.visible[predicted], t)
        now_skel, future_skel, _ = self.predictor.predict()
        now, future = now_skel @ R_WORLD_FROM_SKEL.T, future_skel @ R_WORLD_FROM_SKEL.T
        timer.lap("predictor")
        target = now[self.hand_index] if self.lookahead_frames == 0 else \
            future[min(self.lookahead_frames, len(future)) - 1, self.hand_index]
        command = self.arm.solve(target)
        self.data.ctrl[:] = command.ctrl
        timer.lap("retarget")
        for _ in range(self.substeps):
            mujoco.mj_step(self.model, self.data)
        contacts = human_contacts(self.model, self.data)
        timer.lap("physics")
        self.step_index += 1
        ee = self.data.site("ee").xpos.copy()
        return StepRecord(t, truth, obs.visible, now, future, command.target_pos_world, ee, contacts, timer.ms)


class _StageTimer:
    def __init__(self) -> None:
        self.ms: dict[str, float] = {}
        self._last = time.perf_counter()

    def lap(self, stage: str) -> None:
        now = time.perf_counter()
        self.ms[stage] = (now - self._last) * 1000.0
        self._last = now

"""Gymnasium environments on the testbed's tasks: ``unimask_sim/Handover-v0`` and ``unimask_sim/Teleop-v0``.

Both observe what a real system would: the occluded keypoints and their mask over a short history (world
frame, metres, zeros where hidden), optionally the predictor's reconstruction and forecast, and the
robot's state. Randomness (motion draw, occlusion) comes only from ``self.np_random``, seeded by
``reset(seed=...)``; the same seed gives the same trajectory. Reward terms are reported in ``info``;
episode length limits are left to ``TimeLimit`` (``max_episode_steps`` at registration), while the task's
own end (a handover's success or failure) terminates.

- Handover-v0 — action: the arm's 7 joint targets [rad] and the gripper opening in [0, 1]; reward: minus
  the gripper's distance to the object, +10 on success, −10 on a failure.
- Teleop-v0 — action: the avatar's joint targets [rad] (the pelvis follows the retargeted pose);
  reward: minus the mean keypoint tracking error [m].

Example::

    import gymnasium as gym
    import sim.envs  # registers the environments
    env = gym.make("unimask_sim/Handover-v0", burst_p=0.3)
    obs, info = env.reset(seed=0)
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sim.tasks.common import PerceptionConfig
from sim.tasks.handover import HandoverConfig, HandoverTask
from sim.tasks.teleop import TeleopConfig, TeleopTask
from unimask.data.synthetic import make_clip, reach_handover
from unimask.skeleton import h36m_skeleton

__all__ = ["HandoverEnv", "TeleopEnv", "register_envs"]


class _TestbedEnv(gym.Env):
    """What both environments share: the keypoint history, the mask and the optional prediction."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(self, *, history: int, include_prediction: bool, robot_dim: int, render_mode: str | None) -> None:
        self.skeleton = h36m_skeleton(22)
        self.history, self.include_prediction = history, include_prediction
        self.render_mode = render_mode
        joints, predicted = self.skeleton.num_joints, self.skeleton.num_predicted
        obs = {
            "keypoints": spaces.Box(-np.inf, np.inf, (history, joints, 3), np.float64),
            "mask": spaces.MultiBinary((history, joints)),
            "robot": spaces.Box(-np.inf, np.inf, (robot_dim,), np.float64),
        }
        if include_prediction:
            obs["reconstruction"] = spaces.Box(-np.inf, np.inf, (predicted, 3), np.float64)
            obs["forecast"] = spaces.Box(-np.inf, np.inf, (25, predicted, 3), np.float64)
        self.observation_space = spaces.Dict(obs)
        self._renderer = None

    def _reset_history(self) -> None:
        self._keypoints = np.zeros((self.history, self.skeleton.num_joints, 3))
        self._mask = np.zeros((self.history, self.skeleton.num_joints), np.int8)

    def _push(self, percept) -> None:
        self._keypoints = np.roll(self._keypoints, -1, axis=0)
        self._mask = np.roll(self._mask, -1, axis=0)
        self._keypoints[-1] = np.nan_to_num(percept.observed, nan=0.0)
        self._mask[-1] = percept.visible.astype(np.int8)
        self._percept = percept

    def _get_obs(self) -> dict:
        obs = {"keypoints": self._keypoints.copy(), "mask": self._mask.copy(), "robot": self._robot_state()}
        if self.include_prediction:
            obs["reconstruction"] = self._percept.now.copy()
            obs["forecast"] = self._percept.future[:25].copy()
        return obs

    def _seed_int(self) -> int:
        return int(self.np_random.integers(2**31 - 1))

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        import mujoco

        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.task.model, 240, 320)
        self._renderer.update_scene(self.task.data, camera="overview")
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class HandoverEnv(_TestbedEnv):
    """Handover with the arm under the agent's control (see the module docstring).

    Args:
        predictor: predictor name (as in scenarios).
        burst_p: bursty limb occlusion level [-].
        line_of_sight: hide joints the perception camera cannot see.
        noise_m: keypoint noise σ [m].
        history: observed frames in the observation.
        include_prediction: add the predictor's reconstruction and forecast to the observation.
        randomize: draw the reach's onset, speed and target from the episode's seed.
        render_mode: None or "rgb_array".
    """

    def __init__(self, *, predictor: str = "zero-velocity", burst_p: float = 0.3, line_of_sight: bool = True,
                 noise_m: float = 0.005, history: int = 10, include_prediction: bool = True,
                 randomize: bool = True, render_mode: str | None = None) -> None:
        super().__init__(history=history, include_prediction=include_prediction, robot_dim=9 + 3,
                         render_mode=render_mode)
        self.perception = PerceptionConfig(line_of_sight=line_of_sight, burst_p=burst_p, noise_m=noise_m)
        self.predictor_name, self.randomize = predictor, randomize
        self.task: HandoverTask | None = None
        self._build(reach_handover(duration=13.5, seed=0), 0)
        lo, hi = self._arm_range.T
        self.action_space = spaces.Box(np.append(lo, 0.0).astype(np.float32), np.append(hi, 1.0).astype(np.float32))

    def _build(self, clip, seed: int) -> None:
        self.task = HandoverTask(clip, clip.skeleton, self.perception, self.predictor_name, HandoverConfig(), seed=seed)
        model, arm = self.task.model, self.task.arm
        self._arm_qadr = [model.jnt_qposadr[model.joint(n).id] for n in arm.arm_joints]
        self._grip_qadr = [model.jnt_qposadr[model.joint(n).id] for n in arm.gripper_joints]
        self._arm_range = model.jnt_range[[model.joint(n).id for n in arm.arm_joints]]

    def _robot_state(self) -> np.ndarray:
        data = self.task.data
        ee = data.site(self.task.robot.ee_site).xpos
        return np.concatenate([data.qpos[self._arm_qadr], data.qpos[self._grip_qadr], ee])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        episode_seed = self._seed_int()
        rng = np.random.default_rng(episode_seed)
        kwargs = {"reach_start": float(rng.uniform(0.5, 2.0)), "speed": float(rng.uniform(0.8, 1.25))} \
            if self.randomize else {}
        self._build(reach_handover(duration=13.5, seed=episode_seed, **kwargs), episode_seed)
        self._reset_history()
        self._push(self.task.perceive())
        return self._get_obs(), {"phase": "start"}

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self.action_space.shape or not np.isfinite(action).all():
            raise ValueError(f"action must be {self.action_space.shape} finite numbers, got {action!r}")
        task = self.task
        arm = task.arm
        ctrl = task.data.ctrl.copy()
        model = task.model
        for name, q in zip(arm.arm_joints, action[:7]):
            ctrl[_actuator_of(model, name)] = q
        task.act(arm.with_gripper(ctrl, float(np.clip(action[7], 0.0, 1.0))))
        terminated = task.done
        if not terminated:
            self._push(task.perceive())
        distance = float(np.linalg.norm(task.data.site(task.robot.ee_site).xpos - task._object_true))
        terms = {"distance": -distance, "success": 10.0 if task.outcome == "success" else 0.0,
                 "failure": -10.0 if task.outcome in ("contact", "drop", "timeout") else 0.0}
        info = {"reward_terms": terms, "outcome": task.outcome, "distance_m": distance}
        return self._get_obs(), float(sum(terms.values())), terminated, False, info


class TeleopEnv(_TestbedEnv):
    """Teleoperation with the avatar's joints under the agent's control (see the module docstring).

    Args:
        predictor: predictor name.
        motion: built-in motion the human performs.
        latency_s: communication latency [s].
        burst_p: bursty limb occlusion level [-].
        noise_m: keypoint noise σ [m].
        history: observed frames in the observation.
        include_prediction: add the predictor's output to the observation.
        render_mode: None or "rgb_array".
    """

    def __init__(self, *, predictor: str = "zero-velocity", motion: str = "walk", latency_s: float = 0.2,
                 burst_p: float = 0.0, noise_m: float = 0.005, history: int = 10, include_prediction: bool = True,
                 render_mode: str | None = None) -> None:
        self.motion, self.predictor_name = motion, predictor
        self.perception = PerceptionConfig(line_of_sight=False, burst_p=burst_p, noise_m=noise_m)
        self.teleop = TeleopConfig(latency_s=latency_s, compensate=True, duration_s=10.0)
        self._build(0)
        dim = len(self.task.avatar.actuated_joints)
        super().__init__(history=history, include_prediction=include_prediction, robot_dim=dim,
                         render_mode=render_mode)
        model = self.task.model
        lo, hi = model.jnt_range[[model.joint(n).id for n in self.task.avatar.actuated_joints]].T
        self.action_space = spaces.Box(lo.astype(np.float32), hi.astype(np.float32))

    def _build(self, seed: int) -> None:
        clip = make_clip(self.motion, duration=10.0, seed=seed)
        self.task = TeleopTask(clip, clip.skeleton, self.perception, self.predictor_name, self.teleop, seed=seed)
        model = self.task.model
        self._act_qadr = [model.jnt_qposadr[model.joint(n).id] for n in self.task.avatar.actuated_joints]
        self._act_ids = [_actuator_of(model, n) for n in self.task.avatar.actuated_joints]

    def _robot_state(self) -> np.ndarray:
        return self.task.data.qpos[self._act_qadr].copy()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._build(self._seed_int())
        self._reset_history()
        self._push(self.task.perceive())
        return self._get_obs(), {}

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self.action_space.shape or not np.isfinite(action).all():
            raise ValueError(f"action must be {self.action_space.shape} finite numbers, got {action!r}")
        task = self.task
        command = task.avatar.retarget(task.drive_pose(self._percept))  # the pelvis pose comes from retargeting
        ctrl = task.data.ctrl.copy()
        ctrl[self._act_ids] = action
        task.act(ctrl, command.pelvis_pos_world, command.pelvis_quat_world, None)
        record = task._record(self._percept, 0.0)
        terminated = task.done
        if not terminated:
            self._push(task.perceive())
        terms = {"tracking": -record.error_m}
        return self._get_obs(), float(sum(terms.values())), terminated, False, \
            {"reward_terms": terms, "tracking_error_m": record.error_m}


def _actuator_of(model, joint_name: str) -> int:
    joint = model.joint(joint_name).id
    ids = [a for a in range(model.nu) if int(model.actuator_trnid[a, 0]) == joint]
    if not ids:
        raise ValueError(f"joint {joint_name!r} has no actuator")
    return ids[0]


def register_envs() -> None:
    """Register both environments (idempotent)."""
    for env_id, entry, steps in (("unimask_sim/Handover-v0", "sim.envs:HandoverEnv", 325),
                                 ("unimask_sim/Teleop-v0", "sim.envs:TeleopEnv", 250)):
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry, max_episode_steps=steps)


register_envs()

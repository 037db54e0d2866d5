"""Gymnasium environments on the testbed's tasks: ``unimask_sim/Handover-v0`` and ``unimask_sim/Teleop-v0``.

Importing :mod:`sim` registers them (Gymnasium 1.x loads no plugin entry points), so in a fresh
interpreter or a spawned vector-env worker ``gymnasium.make("sim:unimask_sim/Handover-v0")`` works, and
``import sim; gymnasium.register_envs(sim)`` says so to linters.

Both observe what a real system would, as float32 boxes with finite bounds: the occluded keypoints over a
short history (world frame, metres, zeros where hidden) and their mask, optionally the predictor's
reconstruction and forecast (``predictor``, default the shipped ``h36m-world``), the robot's state and the
time. ``flatten=True`` gives one flat Box (for an ``MlpPolicy``). Randomness comes only from
``self.np_random``, seeded by ``reset(seed=...)``: the same seed gives the same trajectory.

Handover-v0
    Action (arm joints + 1,) in [-1, 1] (8 for the Panda): the arm's joint velocities as fractions of the
    robot's velocity limits (the joint targets integrate them, clipped to the joint ranges, and are slowed
    together so that the gripper moves at most ``max_speed_mps`` = 0.5 m/s), and the gripper (-1 closed,
    +1 open). With a scenario's ``[robot] track_feedback = true`` the targets also track the measured joints:
    each within its lead of its joint, all leads shortened so that no arm geom is driven faster than
    ``max_speed_mps`` (:meth:`sim.arm.ArmRetargeter.lead_bounded`; docs/guides/rl.md, "Limits on the motion").
    Reward, four terms (``info["reward_<term>"]``, summing to the reward; scales in docs/guides/rl.md):

    - ``gripper_object`` and ``object_goal``: potential-based shaping, Φ(s') - Φ(s) for two potentials [m]:
      minus the distance from the gripper to the object, and minus the distance from the object to the goal
      once the human has let go (the cap, 2 m, before). Both are measured to the object's body in the
      simulation, wherever it is (the human's hand, the gripper, falling), and capped at 2 m. A terminal
      state's potential is 0, so over a terminated episode the shaping sums to -Φ(start), the same for every
      outcome of a seed: it guides, but cannot be farmed (Ng, Harada and Russell 1999).
    - ``time``: -3.25 over the whole time limit, in equal parts per step (-0.01 at 25 Hz over 13 s).
    - ``outcome``: +10 on success, -10 on a contact with the human or a drop, 0 otherwise.

    So on one seed a faster success always scores more than a slower one, and over any seeds every success
    (>= 8.75) outscores every timeout (-5.25 … 0.75), and every timeout every contact or drop (<= -6.01).
    ``terminated`` on success, contact or drop; ``truncated`` at the 13 s time limit.
    ``expert_action()`` is the testbed's own policy's action (for imitation).
Teleop-v0
    Action: the avatar's joint targets, [-1, 1] across each joint's range (the pelvis follows the
    retargeted pose). Reward: minus the mean keypoint tracking error [m] (``reward_tracking``); the episode
    is truncated at the clip's end (10 s) and never terminated.

One ``info`` contract for both: reset and every step give the same keys. ``outcome``: None while the
episode runs, else how it ended ("success", "contact", "drop"; "timeout" when truncated, Teleop's clip end
included); the reward's terms ``reward_<term>`` (0 at reset); the measurements they come from, Handover's
``gripper_object_m`` and ``object_goal_m`` [m], Teleop's ``tracking_error_m`` [m] (NaN at reset: the avatar
is not driven yet).

``reset(options=...)`` takes None or {}: the episode is set by the constructor's arguments and the seed,
and any key is refused by name (a vector env's ``reset_mask`` is the vector env's, :mod:`sim.vector`).
``metadata["render_fps"]`` is the control rate. Threads: creating an environment leaves the process's
torch and BLAS threads as they were unless ``threads`` asks (docs/guides/rl.md says why).
"""

from __future__ import annotations

import contextlib
import functools
import logging

import gymnasium as gym
import mujoco
import numpy as np
import threadpoolctl
import torch
from gymnasium import spaces

from sim import offscreen
from sim.tasks.handover import HandoverConfig, HandoverTask
from sim.tasks.perception import PerceptionConfig
from sim.tasks.teleop import TeleopConfig, TeleopTask
from unimask.data.synthetic import make_clip, reach_handover

__all__ = ["HandoverEnv", "TeleopEnv"]

_log = logging.getLogger(__name__)

WORKSPACE_M = 4.0  # positions are clipped to ±this [m] (the scene is a few metres across)
SHAPING_CAP_M = 2.0  # each shaping potential's range [m]
# What the whole time limit costs, spread over its steps (so a scenario's control rate or timeout leaves it
# alone): under 4, so that every timeout (its shaping at least -2) stays above every failure (at most 4 - 10).
EPISODE_TIME_COST = 3.25
FORECAST_FRAMES = 25  # forecast frames observed (1 s at the 25 Hz control rate)
OUTCOME_REWARD = {"success": 10.0, "contact": -10.0, "drop": -10.0, "timeout": 0.0}
TERMINAL_OUTCOMES = ("success", "contact", "drop")
HANDOVER_REWARD_TERMS = ("reward_gripper_object", "reward_object_goal", "reward_time", "reward_outcome")


def _box(shape, low=-WORKSPACE_M, high=WORKSPACE_M) -> spaces.Box:
    return spaces.Box(np.float32(low), np.float32(high), shape, np.float32)


def _check_threads(threads) -> int | None:
    if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
        raise ValueError(f"threads must be None (leave the process's threads) or an integer >= 1, got {threads!r}")
    return threads


@contextlib.contextmanager
def _process_threads_kept():
    """Build tasks inside this. Building a scene limits the process to one torch and one BLAS thread
    (:func:`sim.tasks.scene.limit_threads`, the runner's choice for its control loop); an environment lives
    in its user's process, often a trainer's, so it puts both back as they were."""
    torch_threads = torch.get_num_threads()
    try:
        with threadpoolctl.threadpool_limits(limits=None):  # leaving it restores every library's threads
            yield
    finally:
        torch.set_num_threads(torch_threads)


def _set_process_threads(threads: int) -> None:
    """torch's intra-op threads and numpy's BLAS threads to ``threads``, process-wide, as asked."""
    torch.set_num_threads(threads)
    threadpoolctl.threadpool_limits(threads, user_api="blas")
    _say_threads_set(threads)


@functools.cache
def _say_threads_set(threads: int) -> None:  # once per process and value
    _log.info("sim.envs: this process now runs torch and BLAS on %d thread(s) (the environment's threads=%d)",
              threads, threads)


class _TestbedEnv(gym.Env):
    """What both environments share: the keypoint history, the mask, the prediction, time, rendering."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(self, *, history: int, include_prediction: bool, robot_space: spaces.Box, flatten: bool,
                 render_mode: str | None, steps_total: int, threads: int | None) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if threads is not None:
            _set_process_threads(threads)
        self.metadata = {**type(self).metadata, "render_fps": self.task.control_hz}
        self.skeleton = self.task.skeleton  # the predictor's: its joints are observed, its predicted ones forecast
        self.history, self.include_prediction, self.flatten = history, include_prediction, flatten
        self.render_mode, self.steps_total = render_mode, steps_total
        joints, predicted = self.skeleton.num_joints, self.skeleton.num_predicted
        obs = {"keypoints": _box((history, joints * 3)), "mask": _box((history, joints), 0.0, 1.0),
               "robot": robot_space, "time": _box((1,), 0.0, 1.0)}
        if include_prediction:
            obs["reconstruction"] = _box((predicted * 3,))
            obs["forecast"] = _box((FORECAST_FRAMES, predicted * 3))
        self.dict_space = spaces.Dict(obs)
        self.observation_space = spaces.flatten_space(self.dict_space) if flatten else self.dict_space
        self._renderer = None

    def _reset_history(self) -> None:
        self._episode = "running"
        self._keypoints = np.zeros((self.history, self.skeleton.num_joints * 3), np.float32)
        self._mask = np.zeros((self.history, self.skeleton.num_joints), np.float32)

    def _push(self, percept) -> None:
        self._keypoints = np.roll(self._keypoints, -1, axis=0)
        self._mask = np.roll(self._mask, -1, axis=0)
        self._keypoints[-1] = np.nan_to_num(percept.observed, nan=0.0).ravel()
        self._mask[-1] = percept.visible
        self._percept = percept

    def _get_obs(self):
        obs = {"keypoints": self._keypoints.copy(), "mask": self._mask.copy(), "robot": self._robot_state(),
               "time": np.array([min(self.task.step_index / self.steps_total, 1.0)])}
        if self.include_prediction:
            obs["reconstruction"] = self._percept.now.ravel()
            obs["forecast"] = self._percept.future[:FORECAST_FRAMES].reshape(FORECAST_FRAMES, -1)
        obs = {k: np.clip(np.asarray(v, np.float32), self.dict_space[k].low, self.dict_space[k].high)
               for k, v in obs.items()}
        return spaces.flatten(self.dict_space, obs) if self.flatten else obs

    def _seed_int(self) -> int:
        return int(self.np_random.integers(2**31 - 1))

    @classmethod
    def check_reset_options(cls, options) -> None:
        """ValueError unless ``options`` is None or an empty dict: the episode is set by the constructor's
        arguments and the seed, so every key is refused by name rather than ignored."""
        if options is None:
            return
        if not isinstance(options, dict):
            raise ValueError(f"{cls.__name__}.reset: options must be a dict or None, got {type(options).__name__} "
                             f"{options!r}")
        if options:
            raise ValueError(f"{cls.__name__}.reset: unknown option {', '.join(map(repr, options))}; it takes none "
                             "(None or {}): set the episode with the constructor's arguments and reset(seed=...)")

    def _check_live(self) -> None:
        """Gymnasium leaves a step after the episode's end undefined; here it is an error, so that an agent is
        never paid twice for one outcome: step() before reset(), after termination or truncation (call
        reset()), or after close()."""
        episode = getattr(self, "_episode", "new")
        if episode != "running":
            raise RuntimeError({"new": "step() before reset(): call reset() first",
                                "ended": "step() after the episode ended (terminated or truncated): call reset()",
                                "closed": "step() after close(): make a new environment"}[episode])

    def _end_if(self, over: bool) -> None:
        if over:
            self._episode = "ended"

    def step(self, action):
        self.act(action)
        return self.observe(None if self.task.done else self.task.perceive())

    def _check_action(self, action) -> np.ndarray:
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self.action_space.shape or not np.isfinite(action).all():
            raise ValueError(f"action must be {self.action_space.shape} finite numbers in [-1, 1], got {action!r}")
        return np.clip(action, -1.0, 1.0)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            try:
                self._renderer = offscreen.renderer(self.task.model, 240, 320)
            except Exception as exc:  # no OpenGL context: say what to do, once, instead of crashing later
                self.render_mode = None
                raise RuntimeError(f"rendering needs an OpenGL context and none could be made ({exc}); set "
                                   "MUJOCO_GL=egl or MUJOCO_GL=osmesa before mujoco is first imported") from None
        self._renderer.update_scene(self.task.data, camera=self._view())
        return self._renderer.render()

    def _view(self):
        """The scene's fixed overview camera (the handover happens in front of the table)."""
        return "overview"

    def close(self) -> None:
        self._drop_renderer()
        self._episode = "closed"

    def _drop_renderer(self) -> None:
        """Close the renderer (it is bound to one scene; a reset builds a new one, rendered by a new renderer)."""
        if getattr(self, "_renderer", None) is not None:
            self._renderer.close()
        self._renderer = None


class HandoverEnv(_TestbedEnv):
    """Handover with the arm under the agent's control (see the module docstring).

    Args:
        predictor: predictor name (as in scenarios); its output is in the observation.
        burst_p: bursty limb occlusion level [-].
        line_of_sight: hide joints the perception camera cannot see.
        noise_m: keypoint noise σ [m].
        history: observed frames in the observation.
        include_prediction: add the predictor's reconstruction and forecast to the observation.
        randomize: draw the reach's onset, speed and target from the episode's seed.
        flatten: one flat Box observation instead of a Dict.
        render_mode: None or "rgb_array".
        scenario: a handover scenario file (e.g. "scenarios/handover.toml"): its motion distribution,
            perception, predictor, object and robot replace the five task options above, and
            ``reset(seed=s)`` starts the very episode ``unimask-sim run SCENARIO --seed s`` runs (the same
            reach, object and sensor noise), so an agent is scored on the benchmark's episodes.
        predictor_runtime: what runs a checkpoint predictor's network, "torch" or "onnxruntime" (a
            scenario's own ``predictor.runtime`` replaces it).
        threads: None leaves the process's torch and BLAS threads as they were; an integer sets both,
            process-wide (1 suits one environment process per core; docs/guides/rl.md).
    """

    def __init__(self, *, predictor: str = "h36m-world", burst_p: float = 0.3, line_of_sight: bool = True,
                 noise_m: float = 0.005, history: int = 10, include_prediction: bool = True,
                 randomize: bool = True, flatten: bool = False, render_mode: str | None = None,
                 scenario: str | None = None, predictor_runtime: str = "torch", threads: int | None = None) -> None:
        threads = _check_threads(threads)
        self.predictor_runtime = predictor_runtime
        self._scenario = _handover_scenario(scenario) if scenario else None
        self._scenes: dict[str, HandoverTask] = {}  # object shape → the task whose scene holds that object
        if self._scenario is not None:
            self.config, self.perception = self._scenario.handover, self._scenario.perception
            self.predictor_name, self.randomize = self._scenario.predictor.name, True
            self._build_episode(self._scenario.scenario.seed)
        else:
            self.config = HandoverConfig()
            self.perception = PerceptionConfig(line_of_sight=line_of_sight, burst_p=burst_p, noise_m=noise_m)
            self.predictor_name, self.randomize = predictor, randomize
            self._build(reach_handover(duration=13.5, seed=0), 0)
        arm = len(self.task.arm.arm_joints)  # 7 for the Panda; a robot by path may have another count
        robot = spaces.Box(np.float32(-WORKSPACE_M), np.float32(WORKSPACE_M), (arm + arm + 1 + 3,), np.float32)
        super().__init__(history=history, include_prediction=include_prediction, robot_space=robot,
                         flatten=flatten, render_mode=render_mode, steps_total=self.task.steps_total, threads=threads)
        self.action_space = spaces.Box(-1.0, 1.0, (arm + 1,), np.float32)

    def _build(self, clip, seed: int) -> None:
        if not self._restart(clip, seed):
            with _process_threads_kept():
                task = HandoverTask(clip, clip.skeleton, self.perception, self.predictor_name, self.config, seed=seed,
                                    predictor_runtime=self.predictor_runtime)
            self._use(task)

    def _build_episode(self, seed: int) -> None:
        """The scenario's episode ``seed``, exactly as the runner builds it."""
        from sim.scenario import build_task, make_motion

        if not self._restart(make_motion(self._scenario, seed), seed):
            with _process_threads_kept():
                task = build_task(self._scenario, seed)
            self._use(task)

    def _restart(self, clip, seed: int) -> bool:
        """Play episode ``seed`` in a scene compiled before (one per object shape: the scene holds the
        object), as :meth:`HandoverTask.restart` allows; False when none fits."""
        task = self._scenes.get(self.config.draw_object(seed)[0])
        if task is None or not task.restart(clip, seed):
            return False
        self._use(task)
        return True

    def _use(self, task: HandoverTask) -> None:
        """Act on ``task`` from now on (another scene: a renderer of the old one is closed)."""
        if task is not getattr(self, "task", None):
            self._drop_renderer()
        self.task = task
        self._scenes[task.object_shape] = task
        model, arm = self.task.model, self.task.arm
        joints = [model.joint(n).id for n in arm.arm_joints]
        self._arm_qadr = model.jnt_qposadr[joints]
        self._arm_act = [_actuator_of(model, n) for n in arm.arm_joints]
        fingers = [model.joint(n).id for n in arm.gripper_joints]
        self._grip_qadr, self._grip_open = model.jnt_qposadr[fingers], model.jnt_range[fingers, 1]
        self._arm_range = model.jnt_range[joints]
        self._velocity_limits = np.asarray(self.task.robot.velocity_limits or [2.0] * len(joints), dtype=float)
        self._q_target = self.task.data.qpos[self._arm_qadr].copy()
        self._object_body = model.body("handover_object").id

    def _robot_state(self) -> np.ndarray:
        data = self.task.data
        lo, hi = self._arm_range.T
        q = 2.0 * (data.qpos[self._arm_qadr] - lo) / (hi - lo) - 1.0
        qvel = data.qvel[self.task.arm.arm_dofs] / self._velocity_limits
        opening = np.mean(data.qpos[self._grip_qadr] / self._grip_open)  # 0 shut … 1 fully open
        return np.concatenate([q, qvel, [opening], data.site(self.task.robot.ee_site).xpos])

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        """Start an episode.

        Args:
            seed: seeds ``self.np_random``, from which the episode is drawn (with ``randomize``, the reach's
                onset and speed; with ``scenario``, the scenario's episode ``seed`` itself); None goes on
                drawing from the generator.
            options: None or {}. Handover-v0 takes no reset options: any key is refused by name (ValueError),
                not ignored. A vector env's ``{"reset_mask": mask}`` is the vector env's own.

        Returns:
            (observation, info); the info has the keys of every step's (the module docstring), its reward
            terms 0.
        """
        self.check_reset_options(options)
        super().reset(seed=seed)
        if self._scenario is not None:  # the benchmark's episode of that seed
            self._build_episode(seed if seed is not None else self._seed_int())
        else:
            episode_seed = self._seed_int()
            rng = np.random.default_rng(episode_seed)
            kwargs = {"reach_start": float(rng.uniform(0.5, 2.0)), "speed": float(rng.uniform(0.8, 1.25))} \
                if self.randomize else {}
            self._build(reach_handover(duration=13.5, seed=episode_seed, **kwargs), episode_seed)
        self._reset_history()
        self._push(self.task.perceive())
        self._potentials = self._shaping_potentials()
        return self._get_obs(), self._info(dict.fromkeys(HANDOVER_REWARD_TERMS, 0.0))

    def _distances(self) -> tuple[float, float]:
        """(gripper–object, object–goal) [m] now, to the object's body in the simulation wherever it is: in
        the human's hand, in the gripper or falling."""
        data = self.task.data
        object_world = data.xpos[self._object_body]
        return (float(np.linalg.norm(data.site(self.task.robot.ee_site).xpos - object_world)),
                float(np.linalg.norm(object_world - self.task.goal_point)))

    def _shaping_potentials(self) -> tuple[float, float]:
        """(Φ gripper–object, Φ object–goal) [m] (the module docstring): 0 in a terminal state, so that the
        shaping over a terminated episode is the same for every outcome of a seed."""
        if self.task.outcome in TERMINAL_OUTCOMES:
            return 0.0, 0.0
        gripper_object, object_goal = self._distances()
        carried = SHAPING_CAP_M if self.task.human_holds else min(object_goal, SHAPING_CAP_M)
        return -min(gripper_object, SHAPING_CAP_M), -carried

    def _info(self, terms: dict) -> dict:
        gripper_object, object_goal = self._distances()
        return {"outcome": self.task.outcome, "gripper_object_m": gripper_object, "object_goal_m": object_goal, **terms}

    def _joint_step(self, velocity_fraction: np.ndarray) -> np.ndarray:
        """The joint targets' change this step: the velocity limits honoured, then the gripper's speed."""
        task = self.task
        dq = velocity_fraction * self._velocity_limits / task.control_hz
        jac = np.zeros((3, task.model.nv))
        mujoco.mj_jacSite(task.model, task.data, jac, None, task.model.site(task.robot.ee_site).id)
        travel = np.linalg.norm(jac[:, task.arm.arm_dofs] @ dq)
        limit = self.config.max_speed_mps / task.control_hz
        return dq * (limit / travel) if travel > limit else dq

    def act(self, action) -> None:
        """The action's half of a step: the joint targets and the gripper, then the physics."""
        self._check_live()
        action = self._check_action(action)
        task = self.task
        lo, hi = self._arm_range.T
        self._q_target = np.clip(self._q_target + self._joint_step(action[:-1]), lo, hi)
        if task.robot.track_feedback:  # the targets lead the measured joints by at most the servos' lag at the limits
            self._q_target = task.arm.lead_bounded(self._q_target, self.config.max_speed_mps)
        ctrl = task.data.ctrl.copy()
        ctrl[self._arm_act] = self._q_target
        task.act(task.arm.with_gripper(ctrl, float((action[-1] + 1.0) / 2.0)))

    def observe(self, percept):
        """The observation's half: this step's percept (None once the task is over) → the step's result."""
        task = self.task
        if percept is not None:
            self._push(percept)
        potentials = self._shaping_potentials()
        shaping = np.subtract(potentials, self._potentials)
        self._potentials = potentials
        values = (*shaping, -EPISODE_TIME_COST / task.steps_total, OUTCOME_REWARD.get(task.outcome, 0.0))
        terms = {name: float(value) for name, value in zip(HANDOVER_REWARD_TERMS, values)}
        terminated = task.outcome in TERMINAL_OUTCOMES
        truncated = task.outcome == "timeout"
        self._end_if(terminated or truncated)
        return self._get_obs(), float(sum(terms.values())), terminated, truncated, self._info(terms)

    def expert_action(self) -> np.ndarray:
        """The action of the testbed's own handover policy now (its phases, forecast and IK), in this
        environment's action space; calling it advances that policy's state, as a step of it would."""
        task = self.task
        ee = task.data.site(task.robot.ee_site).xpos.copy()
        target, quat, gripper = task.policy(self._percept, ee)
        command = task.arm.solve(task.limit_speed(target), quat, gripper=gripper)
        per_step = self._velocity_limits / task.control_hz
        fraction = {"open": 1.0, "closed": 0.0}[gripper] if isinstance(gripper, str) else float(gripper)
        arm = np.clip((command.joint_targets - self._q_target) / per_step, -1.0, 1.0)
        return np.append(arm, 2.0 * fraction - 1.0).astype(np.float32)


class TeleopEnv(_TestbedEnv):
    """Teleoperation with the avatar's joints under the agent's control (see the module docstring).

    Args:
        predictor: predictor name; its output is in the observation.
        motion: built-in motion the human performs.
        latency_s: communication latency [s].
        burst_p: bursty limb occlusion level [-].
        noise_m: keypoint noise σ [m].
        history: observed frames in the observation.
        include_prediction: add the predictor's output to the observation.
        flatten: one flat Box observation instead of a Dict.
        render_mode: None or "rgb_array".
        predictor_runtime: what runs a checkpoint predictor's network, "torch" or "onnxruntime".
        threads: None leaves the process's torch and BLAS threads as they were; an integer sets both,
            process-wide (as Handover-v0's).
    """

    def _view(self):
        """A camera that follows the human (the walk leaves the fixed overview within seconds)."""
        camera = mujoco.MjvCamera()
        camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        camera.trackbodyid = int(self.task.replay.layout.body_ids[0])
        camera.distance, camera.azimuth, camera.elevation = 4.0, 135.0, -15.0
        return camera

    def __init__(self, *, predictor: str = "h36m-world", motion: str = "walk", latency_s: float = 0.2,
                 burst_p: float = 0.0, noise_m: float = 0.005, history: int = 10, include_prediction: bool = True,
                 flatten: bool = False, render_mode: str | None = None, predictor_runtime: str = "torch",
                 threads: int | None = None) -> None:
        threads = _check_threads(threads)
        self.motion, self.predictor_name, self.predictor_runtime = motion, predictor, predictor_runtime
        self.perception = PerceptionConfig(line_of_sight=False, burst_p=burst_p, noise_m=noise_m)
        self.teleop = TeleopConfig(latency_s=latency_s, compensate=True, duration_s=10.0)
        self._build(0)
        dim = len(self.task.avatar.actuated_joints)
        super().__init__(history=history, include_prediction=include_prediction, robot_space=_box((dim,), -1, 1),
                         flatten=flatten, render_mode=render_mode, steps_total=self.task.steps_total, threads=threads)
        self.action_space = spaces.Box(-1.0, 1.0, (dim,), np.float32)

    def _build(self, seed: int) -> None:
        """Episode ``seed``: in the scene compiled before when the clip allows (:meth:`TeleopTask.restart`)."""
        clip = make_clip(self.motion, duration=10.0, seed=seed)
        if getattr(self, "task", None) is not None and self.task.restart(clip, seed):
            return
        with _process_threads_kept():
            self.task = TeleopTask(clip, clip.skeleton, self.perception, self.predictor_name, self.teleop, seed=seed,
                                   predictor_runtime=self.predictor_runtime)
        self._drop_renderer()
        model = self.task.model
        joints = [model.joint(n).id for n in self.task.avatar.actuated_joints]
        self._act_qadr = model.jnt_qposadr[joints]
        self._act_ids = [_actuator_of(model, n) for n in self.task.avatar.actuated_joints]
        self._range = model.jnt_range[joints]

    def _robot_state(self) -> np.ndarray:
        lo, hi = self._range.T
        return 2.0 * (self.task.data.qpos[self._act_qadr] - lo) / (hi - lo) - 1.0

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        """Start an episode.

        Args:
            seed: seeds ``self.np_random``, from which the clip's seed is drawn; None goes on drawing.
            options: None or {}. Teleop-v0 takes no reset options: any key is refused by name (ValueError).

        Returns:
            (observation, info); the info has the keys of every step's, ``tracking_error_m`` NaN (the avatar
            is not driven yet) and ``reward_tracking`` 0.
        """
        self.check_reset_options(options)
        super().reset(seed=seed)
        self._build(self._seed_int())
        self._reset_history()
        self._push(self.task.perceive())
        return self._get_obs(), self._info(float("nan"), 0.0)

    def _info(self, tracking_error_m: float, reward: float) -> dict:
        outcome = "timeout" if self.task.done else None  # the clip's end truncates
        return {"outcome": outcome, "tracking_error_m": tracking_error_m, "reward_tracking": reward}

    def act(self, action) -> None:
        """The action's half of a step: the avatar's joint targets, then the physics."""
        self._check_live()
        action = self._check_action(action)
        task = self.task
        command = task.avatar.retarget(task.drive_pose(self._percept))  # the pelvis pose comes from retargeting
        lo, hi = self._range.T
        ctrl = task.data.ctrl.copy()
        ctrl[self._act_ids] = lo + (action + 1.0) / 2.0 * (hi - lo)
        task.act(ctrl, command.pelvis_pos_world, command.pelvis_quat_world, None)
        self._error_m = task.record(self._percept).error_m

    def observe(self, percept):
        """The observation's half: this step's percept (None once the clip is over) → the step's result."""
        if percept is not None:
            self._push(percept)
        self._end_if(self.task.done)
        return self._get_obs(), -self._error_m, False, self.task.done, self._info(self._error_m, -self._error_m)


def _actuator_of(model, joint_name: str) -> int:
    joint = model.joint(joint_name).id
    ids = [a for a in range(model.nu) if int(model.actuator_trnid[a, 0]) == joint]
    if not ids:
        raise ValueError(f"joint {joint_name!r} has no actuator")
    return ids[0]


def _handover_scenario(path: str):
    """A handover scenario file, loaded and checked (ValueError naming the file when it is not one)."""
    from sim.scenario import load_scenario

    scenario, _ = load_scenario(path)
    if scenario.scenario.task != "handover":
        raise ValueError(f"{path}: a {scenario.scenario.task} scenario; Handover-v0 needs task = \"handover\"")
    return scenario

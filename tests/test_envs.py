"""Gymnasium environments as an RL user meets them: registration, spaces, determinism, vector envs,
terminated vs truncated, the agent's speed limit (the reward's ordering: tests/test_env_reward.py; reset
options, info, reset_mask, threads: tests/test_env_contracts.py)."""

import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sim

HANDOVER, TELEOP = "sim:unimask_sim/Handover-v0", "sim:unimask_sim/Teleop-v0"
FAST = {"predictor": "zero-velocity"}  # the environments' mechanics do not depend on the predictor


def _episode(env, policy, seed=0):
    obs, _ = env.reset(seed=seed)
    total = 0.0
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(env, obs))
        total += reward
        if terminated or truncated:
            return total, terminated, truncated, info


def test_registered_by_importing_the_package_in_a_fresh_interpreter():
    code = ("import gymnasium as gym; env = gym.make('sim:unimask_sim/Handover-v0', predictor='zero-velocity'); "
            "obs, _ = env.reset(seed=0); print(sorted(obs))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "keypoints" in proc.stdout
    gym.register_envs(sim)  # the documented no-op that tells linters the import is used


@pytest.mark.parametrize("env_id", [HANDOVER, TELEOP])
def test_check_env_bounded_float32_spaces_and_seeded_determinism(env_id):
    env = gym.make(env_id, **FAST)
    check_env(env.unwrapped, skip_render_check=True)
    for space in env.observation_space.values():
        assert space.dtype == np.float32 and np.isfinite(space.low).all() and np.isfinite(space.high).all()
    assert env.action_space.dtype == np.float32 and env.action_space.low.min() == -1 and env.action_space.high.max() == 1
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(6)]

    def rollout():
        obs, _ = env.reset(seed=11)
        out = [obs["keypoints"]]
        for a in actions:
            obs, reward, terminated, truncated, info = env.step(a)
            out.append(obs["keypoints"])
            terms = [v for k, v in info.items() if k.startswith("reward_")]
            assert terms and np.isclose(reward, sum(terms))
            assert obs in env.observation_space
        return out

    first, second = rollout(), rollout()
    assert all(np.array_equal(a, b) for a, b in zip(first, second))
    with pytest.raises(ValueError, match="action must be"):
        env.unwrapped.step(np.zeros(3))
    env.close()


def test_flat_observations_for_an_mlp_policy():
    env = gym.make(HANDOVER, flatten=True, **FAST)
    obs, _ = env.reset(seed=0)
    assert obs.ndim == 1 and obs.shape == env.observation_space.shape and obs in env.observation_space
    obs, *_ = env.step(env.action_space.sample())
    assert obs in env.observation_space


def test_the_agent_is_held_to_the_gripper_speed_and_joint_velocity_limits():
    env = gym.make(HANDOVER, **FAST)
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    ee, joint_speed = [obs["robot"][-3:]], []
    for _ in range(40):
        obs, *_ = env.step(rng.uniform(-1, 1, 8).astype(np.float32))
        ee.append(obs["robot"][-3:])
        joint_speed.append(np.abs(obs["robot"][7:14]).max())  # joint speed / its limit
    gripper_speed = np.linalg.norm(np.diff(ee, axis=0), axis=1) * 25.0
    assert gripper_speed.max() <= 0.5 * 1.05 and max(joint_speed) <= 1.05


def test_teleop_is_truncated_at_the_clips_end_never_terminated():
    env = gym.make(TELEOP, **FAST)
    total, terminated, truncated, info = _episode(env, lambda e, obs: np.zeros(e.action_space.shape, np.float32))
    assert truncated and not terminated and total < 0 and info["reward_tracking"] < 0


@pytest.mark.parametrize("env_id", [HANDOVER, TELEOP])
def test_vector_env_equals_single_envs(env_id):
    """``gymnasium.make_vec`` steps N independently seeded environments together; each one's observations
    and rewards equal those of the same environment run alone with the same seed and actions."""
    seeds, steps = [0, 1, 2], 6
    vector = gym.make_vec(env_id, num_envs=len(seeds), vectorization_mode="sync", **FAST)
    rng = np.random.default_rng(0)
    space = vector.single_action_space
    actions = [rng.uniform(-0.5, 0.5, (len(seeds), *space.shape)).astype(space.dtype) for _ in range(steps)]
    obs, _ = vector.reset(seed=seeds)
    trace, rewards = [obs], []
    for action in actions:
        obs, reward, _, _, _ = vector.step(action)
        trace.append(obs)
        rewards.append(reward)
    vector.close()
    for i, seed in enumerate(seeds):
        single = gym.make(env_id, **FAST)
        obs, _ = single.reset(seed=seed)
        for key in obs:
            np.testing.assert_array_equal(obs[key], trace[0][key][i])
        for k, action in enumerate(actions):
            obs, reward, terminated, truncated, _ = single.step(action[i])
            for key in obs:
                np.testing.assert_array_equal(obs[key], trace[k + 1][key][i])
            assert reward == rewards[k][i]
        single.close()


def test_spawned_async_workers_find_the_environment():
    vector = gym.make_vec(TELEOP, num_envs=2, vectorization_mode="async", vector_kwargs={"context": "spawn"},
                          **FAST)
    obs, _ = vector.reset(seed=[0, 1])
    obs, reward, *_ = vector.step(np.zeros((2, *vector.single_action_space.shape), np.float32))
    assert reward.shape == (2,) and obs["keypoints"].shape[0] == 2
    vector.close()


def test_sb3_ppo_learns_without_errors():
    sb3 = pytest.importorskip("stable_baselines3", reason="stable-baselines3 is optional (pip install stable-baselines3)")
    env = gym.make(HANDOVER, flatten=True, **FAST)
    model = sb3.PPO("MlpPolicy", env, n_steps=64, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=128)
    action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
    assert env.action_space.contains(action.astype(np.float32))


@pytest.mark.parametrize("env_id", [HANDOVER, TELEOP])
def test_batched_vector_env_calls_the_model_once_per_step_and_equals_single_envs(env_id, monkeypatch):
    """The batched vector env (vector_entry_point) with the shipped model: one predictor call per step for
    all environments, and each environment's trajectory equals it run alone (the prediction in the
    observation up to the batched arithmetic's rounding)."""
    from unimask.online import ModelPredictor

    calls = []
    original = ModelPredictor.__call__
    monkeypatch.setattr(ModelPredictor, "__call__", lambda self, x, v: calls.append(x.shape[0]) or original(self, x, v))
    seeds, steps = [3, 4, 5], 5
    vector = gym.make_vec(env_id, num_envs=len(seeds), vectorization_mode="vector_entry_point")
    space = vector.single_action_space
    rng = np.random.default_rng(1)
    actions = [rng.uniform(-1, 1, (len(seeds), *space.shape)).astype(space.dtype) for _ in range(steps)]
    obs, _ = vector.reset(seed=seeds)
    calls.clear()
    trace, rewards = [obs], []
    for action in actions:
        obs, reward, *_ = vector.step(action)
        trace.append(obs)
        rewards.append(reward)
    assert calls == [len(seeds)] * steps  # one batched call per control step
    for i, seed in enumerate(seeds):
        single = gym.make(env_id)
        obs, _ = single.reset(seed=seed)
        for k, action in enumerate([None, *actions]):
            if action is not None:
                obs, reward, *_ = single.step(action[i])
                # Teleop's reward follows the prediction, which the batched model rounds differently from
                # batch 1 (seen: 9e-10 apart); 1e-5 is far below any reward difference a policy could act on.
                assert reward == pytest.approx(rewards[k - 1][i], rel=0, abs=1e-5)
            for key in obs:
                # The float32 network at batch 3 and at batch 1 rounds differently (seen: 1.03e-5 m apart on a
                # predicted joint under load); 1e-4 m is a fiftieth of the sensor's 5 mm noise.
                np.testing.assert_allclose(obs[key], trace[k][key][i], atol=1e-4, rtol=0)


def test_batched_vector_env_autoresets_on_the_next_step():
    vector = gym.make_vec(HANDOVER, num_envs=2, vectorization_mode="vector_entry_point", **FAST)
    vector.reset(seed=[0, 1])
    strike = np.tile(np.array([0, 1, 0, 1, 0, 0, 0, 1], np.float32), (2, 1))  # drives both into the human
    for _ in range(200):
        obs, reward, terminated, truncated, info = vector.step(strike)
        if terminated.any():
            break
    assert terminated.any() and set(info["outcome"][terminated]) <= {"contact", "drop", "success"}
    obs, reward, terminated_next, truncated_next, _ = vector.step(strike)
    assert not terminated_next[terminated].any() and (reward[terminated] == 0).all()  # reset, not stepped
    assert (obs["time"][terminated] == 0).all()


def test_rgb_rendering_headless_and_the_teleop_camera_follows_the_walker(offscreen_gl):
    env = gym.make(TELEOP, render_mode="rgb_array", **FAST)
    env.reset(seed=0)
    for _ in range(150):  # ~6 s of walking: far out of the fixed overview camera's frame by now
        env.step(np.zeros(env.action_space.shape, np.float32))
    frame = env.render()
    assert frame.shape == (240, 320, 3)
    centre = frame[60:200, 100:220].astype(float)
    # The tracked human is in the middle of the picture: coloured limbs, not just the grey floor.
    assert (np.abs(centre[..., 0] - centre[..., 2]) > 60).mean() > 0.01
    env.close()


def test_a_scenario_env_starts_the_benchmarks_episode_of_each_seed():
    """Handover-v0 on scenarios/handover.toml: reset(seed=s) is the episode `unimask-sim run --seed s` runs
    (same reach, object and mass, same perception seed), so an agent is scored on the benchmark's episodes."""
    from sim.scenario import build_task, load_scenario

    path = str(Path(__file__).resolve().parents[1] / "scenarios" / "handover.toml")
    env = gym.make(HANDOVER, scenario=path)
    scenario, _ = load_scenario(path)
    for seed in (3, 7):
        env.reset(seed=seed)
        task, reference = env.unwrapped.task, build_task(scenario, seed)
        assert task.object_mass_kg == reference.object_mass_kg and task.object_shape == reference.object_shape
        np.testing.assert_array_equal(task.clip.positions(), reference.clip.positions())
        assert task.seed == reference.seed == seed  # the perception's noise and occlusion draws too
    obs, *_ = env.step(env.unwrapped.expert_action())
    assert env.observation_space.contains(obs)
    with pytest.raises(ValueError, match="teleop_latency.toml: a teleop scenario; Handover-v0 needs"):
        gym.make(HANDOVER, scenario=path.replace("handover.toml", "teleop_latency.toml"))


def test_an_env_reuses_its_compiled_scenes_and_plays_each_episode_bit_for_bit():
    """A reset plays the seed's episode in a scene compiled before when the object's shape allows (the mass
    set in place, the clip swapped): the model equals a freshly compiled one, and 60 steps of the expert's
    actions (perception, predictor, IK, physics) give the observations and rewards of a fresh env."""
    from sim.scenario import build_task, load_scenario

    path = str(Path(__file__).resolve().parents[1] / "scenarios" / "handover.toml")
    env = gym.make(HANDOVER, scenario=path)
    scenario, _ = load_scenario(path)
    seeds = (3, 7, 0, 5, 3)
    tasks = []
    for seed in seeds:
        fresh_env = gym.make(HANDOVER, scenario=path)
        obs, _ = env.reset(seed=seed)
        fresh_obs, _ = fresh_env.reset(seed=seed)
        task = env.unwrapped.task
        tasks.append(task)
        fresh_model = build_task(scenario, seed).model
        for name in ("body_mass", "body_inertia", "body_invweight0", "dof_M0", "dof_invweight0", "body_subtreemass"):
            np.testing.assert_array_equal(getattr(task.model, name), getattr(fresh_model, name), err_msg=name)
        for _ in range(60):
            for key in obs:
                np.testing.assert_array_equal(obs[key], fresh_obs[key], err_msg=key)
            obs, reward, *_ = env.step(env.unwrapped.expert_action())
            fresh_obs, fresh_reward, *_ = fresh_env.step(fresh_env.unwrapped.expert_action())
            assert reward == fresh_reward
    assert any(a is b for a, b in zip(tasks, tasks[1:])) or tasks[0] is tasks[-1]  # a scene was reused


def test_teleop_reuses_its_scene_and_plays_each_episode_bit_for_bit():
    """Teleop-v0 swaps the clip on reset instead of compiling the scene again; each episode's observations
    and rewards equal a fresh env's, over two resets of other seeds."""
    env = gym.make(TELEOP)
    rng = np.random.default_rng(0)
    first = None
    for seed in (4, 9):
        obs, _ = env.reset(seed=seed)
        first = first or env.unwrapped.task
        fresh = gym.make(TELEOP)
        fresh_obs, _ = fresh.reset(seed=seed)
        for _ in range(30):
            for key in obs:
                np.testing.assert_array_equal(obs[key], fresh_obs[key], err_msg=key)
            action = rng.uniform(-1.0, 1.0, env.action_space.shape).astype(np.float32)
            (obs, reward, *_), (fresh_obs, fresh_reward, *_) = env.step(action), fresh.step(action)
            assert reward == fresh_reward
    assert env.unwrapped.task is first  # one scene for both episodes


def test_rendering_follows_each_reset_to_its_new_scene(offscreen_gl):
    env = gym.make(HANDOVER, render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    env.reset(seed=1)  # a new scene: the renderer of the old one must not draw the new data
    second = env.render()
    fresh = gym.make(HANDOVER, render_mode="rgb_array")
    fresh.reset(seed=1)
    # A stale renderer (the old scene's model) draws the first scene again, or nothing: the frame after the
    # reset must be the one a fresh environment draws for that seed (to one level of rasterisation rounding),
    # and not the first one (2 % of its pixels differ).
    assert first.shape == second.shape == (240, 320, 3) and second.std() > 1.0
    assert np.abs(second.astype(int) - fresh.render()).max() <= 1 and (first != second).mean() > 0.005
    env.close()
    fresh.close()


@pytest.mark.parametrize("env_id", [HANDOVER, TELEOP])
def test_sharded_vector_env_equals_the_batched_one(env_id):
    """workers=2: the environments split over two processes, each batching its share; the same observations
    (up to the batched arithmetic's rounding), rewards, ends and infos as one batched process."""
    kwargs = {"num_envs": 3, "vectorization_mode": "vector_entry_point", "predictor": "h36m-world-fast"}
    sharded, batched = gym.make_vec(env_id, workers=2, **kwargs), gym.make_vec(env_id, **kwargs)
    assert sharded.single_observation_space == batched.single_observation_space
    rng = np.random.default_rng(2)
    try:
        results = [sharded.reset(seed=[7, 8, 9]), batched.reset(seed=[7, 8, 9])]
        for _ in range(4):
            action = rng.uniform(-1, 1, (3, *batched.single_action_space.shape)).astype(np.float32)
            got, want = sharded.step(action), batched.step(action)
            # Batches of 2 + 1 and of 3 round differently in the float32 network: 1e-4 m is a fiftieth of the
            # sensor's noise; teleop's reward follows the prediction.
            for key in want[0]:
                np.testing.assert_allclose(got[0][key], want[0][key], atol=1e-4, rtol=0)
            np.testing.assert_allclose(got[1], want[1], atol=1e-5, rtol=0)
            for k in (2, 3):
                np.testing.assert_array_equal(got[k], want[k])
            assert got[4].keys() == want[4].keys()
            for key, value in want[4].items():
                if value.dtype.kind in "fc":
                    np.testing.assert_allclose(got[4][key], value, atol=1e-4, rtol=0)
                else:
                    np.testing.assert_array_equal(got[4][key], value)
        assert results[0][0].keys() == results[1][0].keys()
    finally:
        sharded.close()
        batched.close()
    with pytest.raises(ValueError, match="workers must be in 1 … num_envs"):
        gym.make_vec(env_id, workers=4, **kwargs)

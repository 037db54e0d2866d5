"""Joint targets that track the arm (``[robot] track_feedback``, issue 34 item 1): with the key on, the
targets lead the measured joints by at most :attr:`ArmRetargeter.target_lead` and the measured speeds
stay within the limits under random, held and extreme actions; with it off, the targets are open loop, as
before. The measurements behind the numbers: docs/guides/rl.md, "Limits on the motion"."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from sim.arm import ArmRetargeter
from sim.assets import PANDA, load_scene_spec
from sim.envs import HandoverEnv
from sim.scenario import load_scenario
from unimask.config import ConfigError

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "handover.toml"
STEPS, SEEDS = 60, (0, 1, 2, 3)
# Speed tolerance on the gripper: the cap bounds the velocity the servos drive towards (lead / τ); the
# arm's inertia and the coupling between its joints can carry it a little past that for a moment.
GRIPPER_TOLERANCE = 1.05


def _scenario_file(directory: Path, track_feedback: bool | None) -> str:
    """scenarios/handover.toml with the zero-velocity predictor (the arm's motion does not depend on it)."""
    text = SCENARIO.read_text().replace('name = "h36m-world"', 'name = "zero-velocity"')
    if track_feedback is not None:
        text += f"\n[robot]\ntrack_feedback = {str(track_feedback).lower()}\n"
    path = directory / f"handover_{track_feedback}.toml"
    path.write_text(text)
    return str(path)


@pytest.fixture(scope="module")
def tracking_env(tmp_path_factory) -> HandoverEnv:
    return HandoverEnv(scenario=_scenario_file(tmp_path_factory.mktemp("lead"), True))


def _actions(kind: str, rng: np.random.Generator, steps: int, size: int) -> np.ndarray:
    """(steps, size): uniform each step, uniform held for 10 steps, or ±1 on every axis held for 10 steps."""
    if kind == "random":
        return rng.uniform(-1.0, 1.0, (steps, size))
    held = rng.uniform(-1.0, 1.0, (steps // 10 + 1, size)) if kind == "held" else \
        rng.choice([-1.0, 1.0], (steps // 10 + 1, size))
    return np.repeat(held, 10, axis=0)[:steps]


def _episode_peaks(env: HandoverEnv, kind: str, seed: int, monkeypatch) -> dict[str, float]:
    """One episode's peaks: each target's lead over its joint as the physics starts (/ target_lead) and after
    it (/ target_lead + one period at the limit), joint speed / limit, gripper and finger speeds [m/s]."""
    env.reset(seed=seed)
    task, arm = env.task, env.task.arm
    limits, lead = np.asarray(task.robot.velocity_limits), arm.target_lead
    fingers = task.model.jnt_dofadr[[task.model.joint(n).id for n in arm.gripper_joints]]
    peaks = dict.fromkeys(("commanded", "after", "joint", "gripper", "finger"), 0.0)

    def lead_now(scale: np.ndarray) -> float:
        return float((np.abs(env._q_target - task.data.qpos[env._arm_qadr]) / scale).max())

    physics = task.act
    with monkeypatch.context() as patch:
        patch.setattr(task, "act", lambda ctrl: (peaks.update(commanded=max(peaks["commanded"], lead_now(lead))),
                                                 physics(ctrl)))
        ee = task.data.site(task.robot.ee_site).xpos.copy()
        for action in _actions(kind, np.random.default_rng(seed), STEPS, env.action_space.shape[0]):
            *_, terminated, truncated, _ = env.step(action.astype(np.float32))
            ee_now = task.data.site(task.robot.ee_site).xpos.copy()
            now = {"after": lead_now(lead + limits / task.control_hz),
                   "joint": float((np.abs(task.data.qvel[arm.arm_dofs]) / limits).max()),
                   "gripper": float(np.linalg.norm(ee_now - ee)) * task.control_hz,
                   "finger": float(np.abs(task.data.qvel[fingers]).max())}
            peaks.update({key: max(peaks[key], value) for key, value in now.items()})
            ee = ee_now
            if terminated or truncated:
                break
    return {**peaks, "near_human": task.safety.max_speed_near}


@pytest.mark.parametrize("kind", ["random", "held", "extreme"])
def test_tracking_targets_hold_the_joint_and_gripper_limits(tracking_env, kind, monkeypatch) -> None:
    max_speed = tracking_env.config.max_speed_mps
    for seed in SEEDS:
        peaks = _episode_peaks(tracking_env, kind, seed, monkeypatch)
        assert peaks["commanded"] <= 1.0 + 1e-9, (seed, peaks)
        # After the physics, a joint is at most its lead plus one period at its limit from its target.
        assert peaks["after"] <= 1.0, (seed, peaks)
        assert peaks["joint"] <= 1.0, (seed, peaks)  # no tolerance: the peak measured over 20 seeds is 0.69
        assert peaks["gripper"] <= max_speed * GRIPPER_TOLERANCE, (seed, peaks)
        # Any geom near the human: the arm's cap, plus the fingers' own opening or closing, which no arm
        # target moves.
        assert peaks["near_human"] <= max_speed * GRIPPER_TOLERANCE + peaks["finger"], (seed, peaks)


def test_tracking_is_a_robot_key_refused_where_the_robot_declares_no_velocity_limits(tmp_path) -> None:
    scenario, _ = load_scenario(SCENARIO, {"robot.track_feedback": True})
    assert scenario.robot.adapter.track_feedback and scenario.robot.adapter.velocity_limits
    assert not load_scenario(SCENARIO)[0].robot.adapter.track_feedback  # off by default
    with pytest.raises(ConfigError, match="track_feedback needs the arm's velocity_limits"):
        load_scenario(SCENARIO, {"robot.name": "arm7", "robot.track_feedback": True})


def _panda_scene() -> tuple[mujoco.MjModel, mujoco.MjData]:
    model = load_scene_spec("panda").compile()
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    mujoco.mj_forward(model, data)
    return model, data


def _far_targets(steps: int):
    return (np.array([0.5 + 0.3 * np.sin(k / 5), 0.3 * np.cos(k / 4), 1.1]) for k in range(steps))


@pytest.mark.parametrize("track_feedback", [False, True])
def test_a_blocked_arm_lets_open_loop_targets_run_away_and_tracking_ones_stay_within_the_lead(track_feedback) -> None:
    """The joints held still (no physics), as an arm stopped by a contact or a stop would be: open-loop targets
    run far ahead of them (issue 34 measured 2.03 rad); tracking ones stay within the lead."""
    model, data = _panda_scene()
    arm = ArmRetargeter(model, data, PANDA.ee_site, velocity_limits=PANDA.velocity_limits, control_dt=0.04,
                        track_feedback=track_feedback, max_speed_mps=0.5)
    measured = data.qpos[model.jnt_qposadr[[model.joint(n).id for n in arm.arm_joints]]].copy()
    leads = [np.abs(arm.solve(target).joint_targets - measured) for target in _far_targets(30)]
    if track_feedback:
        assert np.all(np.array(leads) <= arm.target_lead + 1e-12)
    else:
        assert (np.array(leads) > 3 * arm.target_lead).any()


def test_tracking_off_commands_what_the_open_loop_retargeter_did() -> None:
    """The key off leaves the retargeter as it was: the ctrl recorded before tracking existed (commit 71ecd26),
    the Panda following a moving target for 30 control periods in physics."""
    model, data = _panda_scene()
    arm = ArmRetargeter(model, data, PANDA.ee_site, velocity_limits=PANDA.velocity_limits, control_dt=0.04)
    for target in _far_targets(30):
        command = arm.solve(target, gripper="open")
        data.ctrl[:] = command.ctrl
        for _ in range(20):
            mujoco.mj_step(model, data)
    recorded = [-0.39297073098953184, 0.6529463524616673, 0.1631795477335039, -1.4592093994659558,
                -0.23425129241499737, 3.0092027073965077, -0.0727972188400569, 0.04]
    np.testing.assert_allclose(command.ctrl, recorded, rtol=0, atol=1e-9)


def test_tracking_off_in_the_env_gives_the_same_ctrl_as_no_robot_key(tmp_path) -> None:
    """``track_feedback = false`` written out and the key left out drive the arm identically."""
    ctrls = []
    for key in (None, False):
        env = HandoverEnv(scenario=_scenario_file(tmp_path, key))
        env.reset(seed=3)
        for action in _actions("held", np.random.default_rng(3), 30, env.action_space.shape[0]):
            env.step(action.astype(np.float32))
        ctrls.append(env.task.data.ctrl.copy())
    np.testing.assert_array_equal(*ctrls)


def test_the_handover_task_builds_its_arm_with_the_scenario_key():
    from sim.scenario import build_task

    scenario, _ = load_scenario(SCENARIO, {"robot.track_feedback": True})
    task = build_task(scenario, 0)
    assert task.arm.track_feedback and task.arm.max_speed_mps == scenario.handover.max_speed_mps
    assert not build_task(load_scenario(SCENARIO)[0], 0).arm.track_feedback

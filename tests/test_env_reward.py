"""Handover-v0's reward means the task (issue 34, item 2): each shaping term measured to the object's body at
every phase, a faster success worth more than a slower one on the same seed, and success > timeout >
contact or drop, on recorded episodes (the testbed's own policy, held, delayed, let go, striking) and on
constructed ones (an outcome forced at a chosen step)."""

from __future__ import annotations

import numpy as np
import pytest

from sim.envs import EPISODE_TIME_COST, OUTCOME_REWARD, SHAPING_CAP_M, HandoverEnv

HOLD_OPEN = np.array([0, 0, 0, 0, 0, 0, 0, 1], np.float32)
HOLD_SHUT = np.array([0, 0, 0, 0, 0, 0, 0, -1], np.float32)
STRIKE = np.array([0, 1, 0, 1, 0, 0, 0, 1], np.float32)  # shoulder and elbow forward, into the human


def _episode(env, policy, seed: int) -> dict:
    """Run one episode with ``policy(env, step)``; its return, length, outcome and infos."""
    _, info = env.reset(seed=seed)
    infos, total = [info], 0.0
    while True:
        _, reward, terminated, truncated, info = env.step(policy(env, len(infos) - 1))
        infos.append(info)
        total += reward
        if terminated or truncated:
            return {"return": total, "steps": len(infos) - 1, "outcome": info["outcome"], "infos": infos,
                    "terminated": terminated}


def _start_potential(reset_info: dict) -> float:
    """Φ at reset: the human holds the object, so the goal's potential is at its cap."""
    return -min(reset_info["gripper_object_m"], SHAPING_CAP_M) - SHAPING_CAP_M


def _expert(env, step):
    return env.unwrapped.expert_action()


def _expert_after(delay_steps: int):
    return lambda env, step: HOLD_OPEN if step < delay_steps else env.unwrapped.expert_action()


def _let_go_when_handed(env, step):
    """The testbed's policy until the human lets go, then the gripper opens: a drop."""
    return HOLD_OPEN if not env.unwrapped.task.human_holds else env.unwrapped.expert_action()


def test_the_shaping_is_measured_to_the_objects_body_at_every_phase():
    """Through the wait, the reach, the grasp and the carry the gripper–object distance is to the object's
    body in the simulation: once the human lets go it stays with the gripper (it followed the withdrawing
    hand, up to 0.89 m, before), and the goal's distance shrinks to the goal tolerance."""
    env = HandoverEnv(predictor="oracle")  # the built-in policy hands over surely with perfect foresight
    _, info = env.reset(seed=0)
    task, rows = env.task, []
    while True:
        ee, held = task.data.site(task.robot.ee_site).xpos.copy(), task.human_holds
        object_world = task.data.body("handover_object").xpos.copy()
        rows.append((info, ee, object_world, held))
        _, _, terminated, truncated, info = env.step(env.expert_action())
        if terminated or truncated:
            break
    assert info["outcome"] == "success"
    for info, ee, object_world, _ in rows:
        assert info["gripper_object_m"] == pytest.approx(np.linalg.norm(ee - object_world), abs=1e-12)
        assert info["object_goal_m"] == pytest.approx(np.linalg.norm(object_world - task.goal_point), abs=1e-12)
    carried = [info for info, *_, held in rows if not held]
    assert len(carried) > 20 and max(i["gripper_object_m"] for i in carried) < 0.03
    assert all(i["reward_object_goal"] == 0.0 for i, *_, held in rows[1:] if held)  # no goal term before
    assert carried[-1]["object_goal_m"] < task.config.goal_tolerance_m + 0.01


def test_recorded_episodes_rank_faster_success_slower_success_timeout_and_failures():
    """One seed, six episodes: the testbed's policy; the same 60 steps late; paused 15 steps in the carry;
    holding still to the time limit; letting the object go once handed (a drop); striking the human."""
    env = HandoverEnv(predictor="oracle")
    paused_from: dict[str, int] = {}

    def paused(env, step):
        if not env.unwrapped.task.human_holds and step < paused_from.setdefault("step", step) + 15:
            return HOLD_SHUT
        return env.unwrapped.expert_action()

    runs = {name: _episode(env, policy, seed=0) for name, policy in (
        ("fast", _expert), ("late", _expert_after(60)), ("paused", paused), ("timeout", lambda e, s: HOLD_OPEN),
        ("drop", _let_go_when_handed), ("contact", lambda e, s: STRIKE))}
    assert {name: run["outcome"] for name, run in runs.items()} == {
        "fast": "success", "late": "success", "paused": "success", "timeout": "timeout", "drop": "drop",
        "contact": "contact"}
    assert runs["fast"]["steps"] < min(runs["late"]["steps"], runs["paused"]["steps"])
    score = {name: run["return"] for name, run in runs.items()}
    assert score["fast"] > max(score["late"], score["paused"])
    assert min(score["late"], score["paused"]) > score["timeout"] > max(score["drop"], score["contact"])
    per_step = EPISODE_TIME_COST / env.task.steps_total
    for name, run in runs.items():  # a terminated episode's shaping is -Φ(start), whatever happened
        if run["terminated"]:
            expected = -_start_potential(run["infos"][0]) + OUTCOME_REWARD[run["outcome"]] - per_step * run["steps"]
            assert run["return"] == pytest.approx(expected, abs=1e-9), name
    assert runs["timeout"]["steps"] == env.task.steps_total and not runs["timeout"]["terminated"]


def _forced(outcome: str, at_step: int):
    """Hold still, and end the episode with ``outcome`` on step ``at_step`` (as the task's rules would)."""
    def policy(env, step):
        if step == at_step - 1:
            env.unwrapped.task.outcome = outcome
        return HOLD_OPEN
    return policy


def test_constructed_episodes_keep_the_ordering_over_seeds_and_pay_for_every_step():
    """Outcomes forced at chosen steps, three seeds: every success above every timeout above every contact or
    drop; on each seed a success one step sooner is worth exactly one step's cost more."""
    env = HandoverEnv(predictor="zero-velocity")
    per_step = EPISODE_TIME_COST / env.task.steps_total
    returns: dict[str, list[float]] = {"success": [], "timeout": [], "failure": []}
    for seed in range(3):
        sooner, later = (_episode(env, _forced("success", k), seed) for k in (1, 40))
        assert sooner["return"] - later["return"] == pytest.approx(39 * per_step, abs=1e-9)
        returns["success"] += [sooner["return"], later["return"]]
        returns["timeout"].append(_episode(env, _forced("timeout", 40), seed)["return"])
        returns["failure"] += [_episode(env, _forced(outcome, 20), seed)["return"] for outcome in ("contact", "drop")]
    assert min(returns["success"]) > max(returns["timeout"]) and min(returns["timeout"]) > max(returns["failure"])
    assert min(returns["success"]) >= 8.75 and max(returns["failure"]) <= -6.01  # the documented bounds

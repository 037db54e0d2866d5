"""What a handover reports: each control step's record (:class:`HandoverStep`, the columns it adds to
``steps.csv``) and the episode's metrics (outcome and times, the time to handover restricted to the timeout
for failures, the safety summary, the arm's peak joint speeds and the open-loop forecast error)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from sim.tasks.perceiver import Percept
from sim.tasks.protocol import xyz_columns

__all__ = ["HandoverStep", "episode_metrics", "shared_metrics", "step_columns"]


class HandoverStep(NamedTuple):
    """One control step of a handover (world frame, metres, seconds)."""

    t: float
    phase: str
    percept: Percept
    object_true: np.ndarray  # (3,)
    object_estimate: np.ndarray  # (3,) from the reconstruction
    target: np.ndarray  # (3,) end-effector target
    ee: np.ndarray  # (3,) after the physics steps
    gripper: float  # opening [m]: the gap between the fingers
    fingers_on_object: int  # 0, 1 or 2
    human_holds: bool
    human_contacts: int
    plan_ms: float  # policy + IK
    aim: np.ndarray  # (3,) where the policy heads (the meeting point, before the speed limit)
    separation_m: float  # closest robot–human distance after the physics steps


def step_columns(record: HandoverStep) -> dict:
    """steps.csv's handover columns for one step."""
    return {"phase": record.phase, **xyz_columns("ee", record.ee), **xyz_columns("target", record.target),
            **xyz_columns("aim", record.aim), **xyz_columns("object", record.object_true),
            "gripper_m": round(record.gripper, 6), "fingers_on_object": record.fingers_on_object,
            "human_holds": int(record.human_holds), "robot_human_contacts": record.human_contacts,
            "separation_m": round(record.separation_m, 6)}


def _joint_speed_summary(task) -> dict:
    """Peak arm joint speed [rad/s] (at the control steps) and, where the robot declares limits, the
    largest peak as a fraction of its joint's limit."""
    limits = np.asarray(task.robot.velocity_limits, dtype=float)
    fraction = float((task.peak_joint_speed / limits).max()) if len(limits) == len(task.arm.arm_dofs) else None
    return {"peak_joint_speed_rad_s": _round(float(task.peak_joint_speed.max())),
            "peak_joint_speed_fraction": _round(fraction)}


def episode_metrics(task) -> dict:
    """A :class:`~sim.tasks.handover.HandoverTask`'s episode metrics, read from its public state
    (deterministic for a seed: no wall-clock times here)."""
    events = getattr(task.clip, "events", {}) or {}
    hold_start = events.get("hold_start")
    timeout = task.config.timeout_s
    return {
        **shared_metrics(task),
        **_reach_description(task.clip),
        "time_to_handover_s": _round(task.success_time),
        # Failures count as the timeout, so that every episode has a value: the restricted time.
        "time_to_handover_restricted_s": _round(timeout if task.success_time is None else task.success_time),
        "time_to_goal_s": _round(task.goal_time if task.outcome == "success" else None),
        "time_to_success_restricted_s": _round(task.goal_time if task.outcome == "success" else timeout),
        "pre_approach_object_contact_steps": task.pre_approach_contact_steps,
        "first_pre_approach_contact_s": task.first_pre_approach_contact,
        "handover_after_hand_arrived_s": _round(None if task.success_time is None or hold_start is None
                                                else task.success_time - hold_start),
        "release_time_s": _round(task.release_time),
        "min_gripper_hand_distance_m": _round(task.min_hand_distance if np.isfinite(task.min_hand_distance)
                                              else None),
        # What prediction buys here: setting off before the hand is held out (negative delay: anticipated).
        "offered_s": _round(task.offered_true_s), "setoff_s": _round(task.setoff_s),
        "setoff_delay_s": _round(None if task.setoff_s is None or task.offered_true_s is None
                                 else task.setoff_s - task.offered_true_s),
    }


def shared_metrics(task) -> dict:
    """What both handover directions report alike: outcome, object, safety, the arm's joint speeds, contacts,
    length, time per policy phase and the open-loop forecast errors."""
    return {
        "robot": task.robot.robot,
        "policy": task.config.policy or "built-in",
        "outcome": task.outcome or "running",
        "success": task.outcome == "success",
        "object_shape": task.object_shape,
        "object_mass_kg": _round(task.object_mass_kg),
        **task.safety.summary(),
        **_joint_speed_summary(task),
        # control steps at which an IK collision pair (arm-human, robot-table) was within detection range
        "ik_collision_engaged_steps": task.ik_collision_steps,
        "robot_human_contact_steps": task.contact_steps,
        "first_contact": list(task.first_contact) if task.first_contact else None,
        "steps": task.step_index,
        "episode_s": _round(task.step_index * task.dt),
        "phase_s": {phase: _round(seconds) for phase, seconds in task.phase_s.items()},  # the policy's time per phase
        **task.log.summary(),
    }


def _round(value: float | None, digits: int = 6) -> float | None:
    return None if value is None else round(float(value), digits)


def _reach_description(clip) -> dict:
    """How the human's reach was drawn (``reach_kind``: direct, hesitant, withdrawn; ``reach_speed``), for
    breaking results down by motion; empty for a recorded clip."""
    meta = getattr(clip, "meta", None) or {}
    if "speed" not in meta:
        return {}
    kind = "withdrawn" if meta.get("withdraw") and meta.get("hesitation") else \
        "hesitant" if meta.get("hesitation") else "direct"
    return {"reach_kind": kind, "reach_speed": _round(meta["speed"])}

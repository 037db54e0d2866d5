"""The robot's side of a handover: a policy maps what the robot perceives to where its gripper goes.

A policy is any class constructed with its view of the task (``Policy(task)``, ``task`` a
:class:`TaskView`) that has

- ``reset()``: called at the start of every episode;
- ``__call__(percept, ee)`` → ``(target, quat, gripper)``: the gripper's target position (3,) [m, world],
  its orientation quaternion (w, x, y, z) and ``"open"`` or ``"closed"``, once per control step; the task
  then limits the target's speed (``max_speed_mps``) and solves the arm's IK;
- ``phase``: a short name of what it is doing, recorded in every step (``steps.csv``, plots, video), and
  summed per episode (``phase_s`` in ``metrics.json``: the seconds spent in each; a class attribute
  ``PHASES`` lists the phases every episode reports, zero when unvisited).

``[handover] policy = "package.module:Class"`` runs one in a scenario (the built-in one by default). What a
policy may read of the task, :attr:`TaskView.READS`: ``task.config`` (:class:`HandoverConfig`),
``task.control_hz``, ``task.dt``, ``task.object_point``, ``task.seen_object_point``, ``task.approach_rotation``,
``task.grasp_point``, ``task.offered``, ``task.meeting_point``, ``task.fingers_shut``, ``task.fingers_on_object``,
``task.hold_pose`` (None until the human lets go), ``task.carry_target``, ``task.ready_position``,
``task.predicted_hand`` (the hand's rows in a predicted pose). The truth (where the object really is) is not
on that list, and the view refuses anything else by name.
"""

from __future__ import annotations

import numpy as np

from sim.plugins import load_class
from sim.tasks.perceiver import Percept

__all__ = ["HandoverPolicy", "TaskView", "load_policy", "check_command", "rest_velocity"]

GRIPPER_COMMANDS = ("open", "closed")


class HandoverPolicy:
    """The built-in policy: five phases, the gripper approaching from the robot's side (horizontally, or tilted
    down by ``approach_pitch_deg``) with its fingers closing sideways on the object's grasp point
    (``task.grasp_point``: its centre, raised on a tilted approach so that the palm clears its top). It owns
    its phase and its grasp target; the task owns the rules (when the human lets go, contacts, drops, the
    goal: :mod:`sim.tasks.handover`).

    - "wait": hold the ready pose (``ready_m``: close to the robot's base, out of the human's reach path) until
      the hand is offered (its end ``offer_distance_m`` in front of the chest,
      towards the robot) now or, anticipating, in any forecast frame up to ``lookahead_s`` ahead;
    - "reach": go to the pre-grasp point ``pregrasp_m`` back along the approach from the object's grasp point
      at the *meeting point*, where the offered hand comes to rest. Without anticipation that is where the
      object is now; with it, the first forecast frame up to ``lookahead_s`` at which the object is slower
      than ``rest_speed_mps`` (when none is, where the object is now: the forecast does not say where the
      hand will stop). With ``replan_m`` > 0 the meeting point is kept until a new one is that far from it
      (a forecast's first resting frame can jump between steps); with ``settle_s`` > 0 it is the object's
      present estimate once that has been at rest for ``settle_s`` (the hand has arrived);
    - "approach": once at the pre-grasp point of the object's current estimate, move in onto it;
    - "close": within ``grasp_distance_m`` (and, with ``close_rest_s``, once the perceived object has been at
      rest that long: :func:`rest_velocity` below ``rest_speed_mps``), close the gripper and hold still; a miss
      (fingers shut on nothing) opens the gripper and goes back to "reach";
    - "carry": once the human has let go, take the object to the goal and hold it there.

    The gripper's setpoint moves at most ``max_speed_mps`` (a collaborative robot's speed limit near people):
    that is what makes a head start, from knowing early where the hand will stop, worth something.
    """

    PHASES = ("wait", "reach", "approach", "close", "carry")  # every episode reports its seconds in each

    def __init__(self, task) -> None:
        self.task = task
        self.reset()

    def reset(self) -> None:
        self.phase = "wait"
        self._grasp_target: np.ndarray | None = None
        self._seen: list[np.ndarray] = []
        self._meeting = KeptTarget()
        self._last_seen: np.ndarray | None = None

    def __call__(self, percept: Percept, ee: np.ndarray) -> tuple[np.ndarray, np.ndarray, str]:
        task, cfg = self.task, self.task.config
        object_now = self._object_now(percept)
        away, quat = task.approach_rotation(object_now)
        grasp_now = task.grasp_point(object_now)
        # The object's estimates over the last close_rest_s: the gripper closes only on an object at rest (closing
        # on a moving hand, the fingers catch the object's edge and tilt it in the hand's grip).
        close_window, settle_window = (max(1, round(s * task.control_hz)) for s in (cfg.close_rest_s, cfg.settle_s))
        self._seen = (self._seen + [object_now])[-(max(close_window, settle_window) + 1):]
        at_rest = cfg.close_rest_s == 0.0 or self._at_rest(close_window)
        if task.hold_pose is not None:  # the human let go: the robot has the object
            position, held_quat = task.hold_pose
            if not cfg.carry:
                return position, held_quat, "closed"
            self.phase = "carry"
            return task.carry_target, held_quat, "closed"
        if self.phase == "close":
            if not (task.fingers_shut() and task.fingers_on_object() == 0):
                return self._grasp_target, quat, "closed"
            self.phase, self._grasp_target = "wait", None  # a miss: open and start over
        offered_now = task.offered(percept.now)
        meeting = task.meeting_point(percept)
        if meeting is not None and offered_now and cfg.settle_s and self._at_rest(settle_window):
            meeting = object_now  # the hand has arrived: where it is, not where a forecast says it will stop
        meeting = None if meeting is None else task.grasp_point(meeting)
        if meeting is None:
            self.phase, self._meeting.value = "wait", None  # nothing offered (yet, or any more)
        elif self.phase == "wait":
            self.phase = "reach"
        distance = np.linalg.norm(ee - grasp_now)
        if self.phase == "approach" and (distance > 2.0 * cfg.pregrasp_m or not offered_now):
            self.phase = "reach"  # the hand moved away
        pregrasp_now = grasp_now + away * cfg.pregrasp_m
        if self.phase == "reach" and offered_now and np.linalg.norm(ee - pregrasp_now) < cfg.approach_tolerance_m:
            self.phase = "approach"
        if self.phase == "approach" and distance < cfg.grasp_distance_m and at_rest:
            # Commit: close where the object is now and stay there, rather than chase a noisy estimate.
            self.phase, self._grasp_target = "close", grasp_now
            return grasp_now, quat, "closed"
        if self.phase == "approach":
            return grasp_now, quat, "open"
        if self.phase == "reach":
            return self._meeting(meeting, cfg.replan_m) + away * cfg.pregrasp_m, quat, "open"
        return task.ready_position, quat, "open"

    def _object_now(self, percept: Percept) -> np.ndarray:
        """The object's position now: from the predicted pose, or (``hidden_hand = "last_seen"``) from the
        hand's last observation while its joints are hidden (a hand held out still is where it was last seen;
        a reconstruction drifts)."""
        task = self.task
        if task.config.hidden_hand == "last_seen":
            seen = task.seen_object_point(percept)
            self._last_seen = self._last_seen if seen is None else seen
            if self._last_seen is not None:
                return self._last_seen
        return task.object_point(percept.now, task.predicted_hand)

    def _at_rest(self, window: int) -> bool:
        """The object's last ``window`` + 1 estimates at rest: their least-squares speed below
        ``rest_speed_mps``."""
        seen = self._seen[-(window + 1):]
        return len(seen) > window and bool(np.linalg.norm(rest_velocity(np.array(seen), self.task.dt))
                                           < self.task.config.rest_speed_mps)


class TaskView:
    """What a policy sees of its task: the names below, read through to the task at each use, and nothing
    else. A policy is constructed with one (``Policy(view)``), so reading the truth (where the object
    really is, the replayed human) or changing the task's state fails at once, naming what it may read."""

    READS = ("config", "control_hz", "dt", "ready_position", "hold_pose", "carry_target", "predicted_hand",
             "object_point", "seen_object_point", "approach_rotation", "grasp_point", "offered", "meeting_point",
             "fingers_shut", "fingers_on_object")

    def __init__(self, task) -> None:
        object.__setattr__(self, "_task", task)

    def __getattr__(self, name: str):
        if name in type(self).READS:
            return getattr(self._task, name)
        raise AttributeError(f"a policy's view of the task has no {name!r}; it reads "
                             f"{', '.join(type(self).READS)} (sim.tasks.handover_policy.{type(self).__name__})")

    def __setattr__(self, name: str, value) -> None:
        raise AttributeError(f"a policy's view of the task is read-only (setting {name!r})")


class KeptTarget:
    """Hysteresis for a policy's target: the last one kept until a new one is ``distance`` away from it."""

    def __init__(self) -> None:
        self.value: np.ndarray | None = None

    def __call__(self, target: np.ndarray, distance: float) -> np.ndarray:
        if self.value is None or np.linalg.norm(target - self.value) >= distance:
            self.value = np.array(target, dtype=float)
        return self.value


def rest_velocity(points: np.ndarray, dt: float) -> np.ndarray:
    """The least-squares velocity [m/s] of evenly spaced points (K, 3), ``dt`` [s] apart: the slope of a line
    fitted through them, which averages out per-frame noise that frame-to-frame differences amplify."""
    k = np.arange(len(points)) * dt
    k = k - k.mean()
    return (k @ (points - points.mean(axis=0))) / max(float(k @ k), 1e-12)


def load_policy(spec: str) -> type:
    """The policy class named by ``spec`` ("" for the built-in, else "package.module:Class").

    Raises:
        ValueError: naming the spec and what is missing (module, class, or a method of the protocol).
    """
    if not spec:
        return HandoverPolicy
    return load_class(spec, "handover.policy", ("reset", "__call__"),
                      "reset() and __call__(percept, ee) -> (target, quat, gripper), see sim.tasks.handover_policy")


def check_command(policy, command, spec: str, step: int, t: float) -> tuple[np.ndarray, np.ndarray, str]:
    """A policy's output checked: (target (3,) finite [m], unit quaternion (4,), "open" | "closed"). An error
    names the policy as the scenario does (``spec``, ``handover.policy``; "" for the built-in), the control
    ``step`` (1 = the episode's first) and its time ``t`` [s]."""
    name = f"handover.policy {spec!r}" if spec else f"the built-in policy {type(policy).__name__}"
    where = f"{name} at step {step} (t = {t:.3f} s)"
    try:
        target, quat, gripper = command
    except (TypeError, ValueError):
        raise ValueError(f"{where} returned {command!r}; expected (target, quat, gripper)") from None
    target, quat = np.asarray(target, dtype=float), np.asarray(quat, dtype=float)
    if target.shape != (3,) or not np.isfinite(target).all():
        raise ValueError(f"{where}: target must be 3 finite numbers [m], got {target!r}")
    if quat.shape != (4,) or not np.isfinite(quat).all() or abs(np.linalg.norm(quat) - 1.0) > 1e-3:
        raise ValueError(f"{where}: quat must be a unit quaternion (w, x, y, z), got {quat!r}")
    if gripper not in GRIPPER_COMMANDS:
        raise ValueError(f"{where}: gripper must be 'open' or 'closed', got {gripper!r}")
    if not isinstance(getattr(policy, "phase", None), str):
        raise ValueError(f"{where}: needs a str attribute 'phase' (what it is doing, for the records)")
    return target, quat, gripper

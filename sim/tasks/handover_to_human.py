"""Robot-to-human handover: the robot holds the object out, a recorded receiver walks in and takes it.

The scene, the object, the perception, the predictor, the safety metrics and the statistics are the
human-to-robot handover's (:mod:`sim.tasks.handover`); what differs is who holds the object first and the
success rule. The setting is the Dynamic Human-to-Human Handover Dataset's own: the receiver walks in at
about 0.84 m/s and takes the object without stopping, so the robot must bring it to where the hand will be.

Rules (``[handover]`` keys):

- The robot holds the object at its gripper from the start (welded there, as the human's grip is in the
  other direction) and moves it where its policy says, within ``max_speed_mps``.
- The receiver's hand is on the object while the object's centre is within ``take_distance_m`` of where that
  hand holds an object (``object_offset_m`` beyond the hand's end, along the hand: :meth:`object_point`).
  On it for ``take_s`` takes the object: the robot lets go, the object follows the hand (``time_to_transfer_s``).
- Success: the object taken, then ``after_take_s`` with no robot contact.
- Failures: "contact" (any robot geom touches the human's body, before or after the transfer, except the
  receiving hand touching the gripper that holds the object out, which is part of taking it and counted as
  ``hand_gripper_contact_steps``), "missed" (the
  receiver's recorded take ends, or ``timeout_s`` passes, with the object not taken: the replayed hand passed
  where the object was not). The replayed receiver does not react to the robot, as in Handover-Sim: it reaches
  where the recorded object was coming from, and walks on.
- Reported: ``miss_distance_m`` (the closest the object's centre came to the receiving hand's holding point),
  the safety metrics, and the predictors' open-loop error.
"""

from __future__ import annotations

import mujoco
import numpy as np

from sim.safety import subtree_geoms
from sim.tasks.handover import HandoverTask
from sim.tasks.handover_metrics import HandoverStep, _round, shared_metrics
from sim.tasks.handover_object import robot_human_contacts
from sim.tasks.handover_policy import KeptTarget, TaskView
from sim.tasks.perceiver import Percept

__all__ = ["GivingPolicy", "HandoverToHumanTask", "OUTCOMES_TO_HUMAN"]

OUTCOMES_TO_HUMAN = ("success", "contact", "missed")


class GivingPolicy:
    """The built-in robot-to-human policy: "wait" holding the object at the ready pose until the receiving
    hand (now, or anticipating, in the forecast up to ``lookahead_s``) comes within ``reach_m`` of the base;
    "bring" the object to the meeting point (:meth:`HandoverToHumanTask.meeting_frame`); "retreat" to the
    ready pose once the receiver has it.

    With a predictor that gives a spread and ``commit_sigma_m`` > 0, the target is hedged: the policy goes the
    share w = c^2 / (c^2 + sigma^2) of the way from where reacting would go (the hand's point now when in
    reach, else the ready pose) to the forecast meeting point, sigma being the hand's forecast spread at that
    frame. A sure forecast is followed; an unsure one falls back to reacting, so an uninformative predictor
    (a wide spread) acts as reacting does. With ``hedge_sigmas`` = k > 0 instead, the target stays within the
    forecast's likely region: the point of the ball of radius k sigma about the forecast point nearest
    reacting's target (reacting's target itself when the ball holds it). ``replan_m`` keeps the target until
    the new one moves that far."""

    PHASES = ("wait", "bring", "retreat")

    def __init__(self, task) -> None:
        self.task = task
        self.reset()

    def reset(self) -> None:
        self.phase = "wait"
        self._target = KeptTarget()
        self.commitment: float | None = None  # w of the last hedged step (1: the forecast followed)
        self.decision: tuple[int, np.ndarray] | None = None  # (frame, forecast point) when the target changed
        self._previous: np.ndarray | None = None

    def __call__(self, percept: Percept, ee: np.ndarray) -> tuple[np.ndarray, np.ndarray, str]:
        task = self.task
        _, quat = task.approach_rotation(task.ready_position)
        if task.taken:
            self.phase = "retreat"
            return task.ready_position, quat, "open"
        found = task.meeting_frame(percept)
        self.phase = "wait" if found is None else "bring"
        target = task.ready_position if found is None else self._hedged(percept, *found)
        kept = self._target(target, task.config.replan_m)
        moved = self._previous is None or np.linalg.norm(kept - self._previous) > 1e-6
        self.decision = found if found is not None and moved else None
        self._previous = kept
        return kept, quat, "open"

    def _hedged(self, percept: Percept, frame: int, point: np.ndarray) -> np.ndarray:
        cfg = self.task.config
        sigma = self.task.hand_spread(percept, frame)
        if not (cfg.commit_sigma_m or cfg.hedge_sigmas) or sigma is None:
            return point
        reacting = self.task.reacting_point(percept)
        if cfg.commit_sigma_m:
            self.commitment = cfg.commit_sigma_m**2 / (cfg.commit_sigma_m**2 + sigma**2)
        else:  # the likely region's point nearest reacting's target: at most k sigma from the forecast
            gap = float(np.linalg.norm(reacting - point))
            self.commitment = 1.0 - min(1.0, cfg.hedge_sigmas * sigma / gap) if gap > 1e-9 else 1.0
        return reacting + self.commitment * (point - reacting)


class GivingView(TaskView):
    """What a robot-to-human policy reads: :class:`TaskView`'s names and the receiver's side of the task."""

    READS = (*TaskView.READS, "taken", "meeting_frame", "hand_spread", "reacting_point")


class HandoverToHumanTask(HandoverTask):
    """One robot-to-human handover at a time; the arguments are :class:`HandoverTask`'s, with the receiver's
    clip as ``clip`` (the built-in policy is :class:`GivingPolicy`; ``[handover] policy`` names your own)."""

    event_time = "time_to_transfer"
    sweep_plot_keys = (("success_rate", "success_rate"), ("time_to_transfer_rmst_s", "time_to_transfer_rmst"),
                       ("forecast_mm.400_mean", "forecast_mm.400"))

    default_policy = GivingPolicy
    view_class = GivingView

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        side = self.config.hand.capitalize()
        self._hand_bodies = {f"{side}Hand", f"{side}HandThumb", f"{side}HandThumb_Site", f"{side[0]}_Wrist_End",
                             f"{side[0]}_Wrist_End_Site"}
        ee_body = self.model.body(int(self.model.site_bodyid[self.model.site(self.robot.ee_site).id])).name
        self._gripper_geoms = {self.model.geom(g).name for g in subtree_geoms(self.model, ee_body)}

    @property
    def steps_total(self) -> int:
        """The most control steps an episode takes: the take's end or the timeout, whichever is first."""
        return int(round(min(self.config.timeout_s, self.clip.duration) * self.control_hz))

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self.taken, self.take_time, self._near_s = False, None, 0.0
        self.hand_gripper_contact_steps = 0
        self.min_miss_distance = np.inf
        self._decisions: list[tuple[float, int, np.ndarray]] = []  # (t, forecast frame, forecast meeting point)
        self._hand_in_reach_s = None
        self.abandoned_starts, self._last_phase = 0, "wait"
        self._hold_at_gripper()
        mujoco.mj_forward(self.model, self.data)

    def _hold_at_gripper(self) -> None:
        """The object's holder at the gripper's grasp point (the robot holds the object there)."""
        ee = self.data.site(self.robot.ee_site).xpos.copy()
        self.data.mocap_pos[self._holder] = ee
        self.data.mocap_quat[self._holder] = self._facing_robot(ee)
        self.data.qpos[self._object_qadr:self._object_qadr + 3] = ee

    def _is_hand_on_gripper(self, pair: tuple[str, str]) -> bool:
        """The receiving hand on the gripper that holds the object out: part of taking it, not a collision."""
        human, robot = pair
        return human.rsplit("/", 1)[-1] in self._hand_bodies and robot in self._gripper_geoms

    def meeting_frame(self, percept: Percept) -> tuple[int, np.ndarray] | None:
        """(frame, point): where to bring the object (world [m]) and the forecast frame it belongs to (0: now),
        or None to wait. Of the receiving hand's holding points now and (anticipating) in the forecast up to
        ``lookahead_s``, those within ``reach_m`` of the base; the first the object can reach at
        ``max_speed_mps`` by that frame's time (an interception), else the last of them (head towards where
        the hand is going). Without anticipation: the hand's point now, when in reach."""
        cfg = self.config
        frames = [percept.now] + (list(percept.future[: self.lookahead_frames]) if cfg.anticipation else [])
        in_reach = [(k, p) for k, p in enumerate(self.object_point(f, self._predicted_joints) for f in frames)
                    if self._in_reach(p)]
        for k, point in in_reach:
            if np.linalg.norm(point - self._setpoint) <= cfg.max_speed_mps * k / self.perceiver.fps + cfg.take_distance_m:
                return k, point
        return in_reach[-1] if in_reach else None

    def meeting_point(self, percept: Percept) -> np.ndarray | None:
        """The point of :meth:`meeting_frame`, or None to wait."""
        found = self.meeting_frame(percept)
        return None if found is None else found[1]

    def reacting_point(self, percept: Percept) -> np.ndarray:
        """Where reacting brings the object: the receiving hand's holding point now when within ``reach_m``
        of the base, else the ready pose."""
        point = self.object_point(percept.now, self._predicted_joints)
        return point if self._in_reach(point) else self.ready_position

    def _in_reach(self, point: np.ndarray) -> bool:
        """Within ``reach_m`` of the robot's base: where the built-in policy brings the object."""
        return bool(np.linalg.norm(point - self.data.body(self.robot.base_body).xpos) <= self.config.reach_m)

    def hand_spread(self, percept: Percept, frame: int) -> float | None:
        """The forecast's spread of the receiving hand's end at forecast ``frame`` (the root of the summed
        per-axis variances [m]); 0 now, None when the predictor gives no spread."""
        if percept.future_std is None:
            return None
        if frame == 0:
            return 0.0
        end = self._predicted_joints[list(self._joints)[1]]
        return float(np.linalg.norm(percept.future_std[frame - 1, end]))

    def sense(self):
        t = self.step_index * self.dt
        self.replay.set_time(t)
        truth = self.replay.joint_positions_world()
        self._hand_point = self.object_point(truth, self._joints)  # where the receiving hand holds an object
        if self.taken:  # the receiver has it
            self.data.mocap_pos[self._holder] = self._hand_point
        else:
            self._hold_at_gripper()
        self._object_true = self.data.xpos[self._object_body].copy()
        return self.perceiver.sense(t, truth)

    def step(self, percept: Percept | None = None) -> HandoverStep:
        record = super().step(percept)
        self._track_decisions(record.t)
        return record._replace(human_holds=self.taken)

    def _track_decisions(self, t: float) -> None:
        """What the policy decided and when, for the metrics of what the task uses: when the true hand came in
        reach, starts abandoned (back to "wait" before the transfer), and each new target's forecast meeting
        point (a policy that exposes ``decision``, as the built-in). The set-off is the base task's
        ``setoff_s``, recorded in :meth:`HandoverTask.step` for both directions."""
        if self._hand_in_reach_s is None and self._in_reach(self._hand_point):
            self._hand_in_reach_s = t
        phase = self.phase
        self.abandoned_starts += self._last_phase == "bring" and phase == "wait" and not self.taken
        self._last_phase = phase
        decision = getattr(self.policy, "decision", None)
        if decision is not None and not self.taken:
            self._decisions.append((t, int(decision[0]), np.array(decision[1], dtype=float)))

    def _decision_metrics(self) -> dict:
        """The forecast meeting point's error [m] against where the true hand's holding point was at that
        frame's time, over the policy's decisions (mean) and at the first (set-off); the set-off delay [s]
        after the true hand came in reach (negative: the robot set off before, anticipating)."""
        errors = []
        now = self.step_index * self.dt
        for t, frame, point in self._decisions:
            self.replay.set_time(t + frame / self.perceiver.fps)
            errors.append(float(np.linalg.norm(point - self.object_point(self.replay.joint_positions_world(),
                                                                           self._joints))))
        self.replay.set_time(now)
        delay = (None if self.setoff_s is None or self._hand_in_reach_s is None
                 else self.setoff_s - self._hand_in_reach_s)
        return {"decisions": len(errors), "meeting_error_m": _round(np.mean(errors) if errors else None),
                "meeting_error_at_setoff_m": _round(errors[0] if errors else None),
                "hand_in_reach_s": _round(self._hand_in_reach_s), "setoff_s": _round(self.setoff_s),
                "setoff_delay_s": _round(delay), "abandoned_starts": self.abandoned_starts}

    def _apply_rules(self, t: float) -> None:
        cfg = self.config
        self.safety.update()
        self.peak_joint_speed = np.maximum(self.peak_joint_speed, np.abs(self.data.qvel[self.arm.arm_dofs]))
        touching = robot_human_contacts(self.model, self.data)
        contacts = [pair for pair in touching if not self._is_hand_on_gripper(pair)]
        self.hand_gripper_contact_steps += len(contacts) < len(touching)
        self._human_contact_count = len(contacts)
        if contacts:
            self.contact_steps += 1
            self.first_contact = self.first_contact or contacts[0]
            return self._finish("contact")
        if not self.taken:
            miss = float(np.linalg.norm(self.data.xpos[self._object_body] - self._hand_point))
            self.min_miss_distance = min(self.min_miss_distance, miss)
            self._near_s = self._near_s + self.dt if miss <= cfg.take_distance_m else 0.0
            if self._near_s >= cfg.take_s - 1e-9:
                self.taken, self.take_time = True, t
        elif t >= self.take_time + cfg.after_take_s - 1e-9:
            return self._finish("success")
        if t >= self.steps_total * self.dt - 1e-9:
            self._finish("success" if self.taken else "missed")

    def metrics(self) -> dict:
        """The episode's metrics (deterministic for a seed)."""
        limit = self.steps_total * self.dt
        return {
            **shared_metrics(self),
            "time_to_transfer_s": _round(self.take_time),
            # A failure counts as the episode's limit, so that every episode has a value (censored).
            "time_to_transfer_restricted_s": _round(self.take_time if self.outcome == "success" else limit),
            "contact_before_s": _round(self.clip.events.get("contact")),
            "miss_distance_m": _round(self.min_miss_distance if np.isfinite(self.min_miss_distance) else None),
            "hand_gripper_contact_steps": self.hand_gripper_contact_steps,
            **self._decision_metrics(),
        }

"""A robot policy of your own in the handover: go straight for the hand, no pre-grasp point.

Run it in any handover scenario (from the repository root):

    PYTHONPATH=docs/examples unimask-sim run scenarios/handover.toml \
        --set 'handover.policy="custom_policy:Policy"'

or put ``policy = "custom_policy:Policy"`` under ``[handover]``; sweep it against the built-in with
``--set 'sweep.grid={"handover.policy" = ["", "custom_policy:Policy"]}'``. The protocol
(sim.tasks.handover_policy): ``Policy(task)`` (``task``: its read-only view), ``reset()`` once per episode,
``__call__(percept, ee)`` once per control step returning (gripper target [m], quaternion (w, x, y, z),
"open" | "closed"), and a ``phase`` string for the records. The task limits the target's speed, solves the
IK and applies the rules.
"""

import numpy as np


class Policy:
    """Wait until the perceived hand is offered now (no forecast), then move the open gripper straight at
    the perceived object, close when it is within the grasp distance, and carry the object once the human
    lets go. Simpler than the built-in (no meeting point, no pre-grasp point from the robot's side)."""

    def __init__(self, task) -> None:
        self.task = task
        self.reset()

    def reset(self) -> None:
        self.phase = "wait"
        self.closed_at = None

    def __call__(self, percept, ee: np.ndarray):
        task = self.task
        target = task.object_point(percept.now, task.predicted_hand)
        _, quat = task.approach_rotation(target)
        if task.hold_pose is not None:  # the human let go: the robot holds the object
            self.phase = "carry"
            return (task.carry_target if task.config.carry else task.hold_pose[0]), task.hold_pose[1], "closed"
        if self.closed_at is not None:
            if task.fingers_shut() and task.fingers_on_object() == 0:  # closed on nothing: try again
                self.closed_at = None
            else:
                return self.closed_at, quat, "closed"
        if not task.offered(percept.now):
            self.phase = "wait"
            return task.ready_position, quat, "open"
        if np.linalg.norm(ee - target) < task.config.grasp_distance_m:
            self.phase, self.closed_at = "close", target
            return target, quat, "closed"
        self.phase = "reach"
        return target, quat, "open"

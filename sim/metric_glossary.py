"""What each reported metric means, in plain words, and which question it answers (outcome, time, safety,
forecast), for ``report.html`` (:mod:`sim.html_report`) and anyone reading ``metrics.json``.

A metric is looked up by its name in ``metrics.json`` (a nested one by its head: ``forecast_mm.400`` is
``forecast_mm`` at 400 ms); :func:`describe` gives (group, meaning), with "other" and "" for names not here.
"""

from __future__ import annotations

__all__ = ["GROUPS", "GLOSSARY", "describe"]

GROUPS = ("outcome", "time", "safety", "forecast", "policy", "episode", "other")

GLOSSARY: dict[str, tuple[str, str]] = {
    # outcome
    "outcome": ("outcome", "how the episode ended: success, or the failure that ended it"),
    "success": ("outcome", "whether the task was done (1) or not (0)"),
    "first_contact": ("outcome", "the robot body that first touched the human, if any"),
    "miss_distance_m": ("outcome", "robot to human: the closest the object came to where the receiving hand "
                                   "holds it [m]"),
    # time
    "time_to_handover_s": ("time", "from the start until the human let go of the object, successes only [s]"),
    "time_to_handover_restricted_s": ("time", "the time to the handover, with failures counted at the timeout "
                                              "(the restricted time a mean over all episodes is fair on) [s]"),
    "time_to_success_restricted_s": ("time", "the time to success (object at the goal and held), failures at "
                                             "the timeout [s]"),
    "time_to_goal_s": ("time", "until the object was at the goal, successes only [s]"),
    "time_to_transfer_s": ("time", "robot to human: until the receiver took the object, successes only [s]"),
    "time_to_transfer_restricted_s": ("time", "robot to human: the time to the transfer, failures at the "
                                              "timeout [s]"),
    "handover_after_hand_arrived_s": ("time", "how long after the hand came to rest the handover happened [s]"),
    "release_time_s": ("time", "when the human let go [s]"),
    "phase_s": ("time", "the seconds the robot's policy spent in each of its phases: where the time goes"),
    "hand_in_reach_s": ("time", "robot to human: when the true receiving hand first came within the robot's "
                                "reach [s]"),
    "offered_s": ("time", "human to robot: when the true hand was first held out to the robot [s]"),
    "setoff_s": ("time", "when the robot first left its waiting pose for the hand [s]"),
    "setoff_delay_s": ("time", "set-off minus the moment the true hand was held out (human to robot) or came in "
                               "reach (robot to human): negative, the robot anticipated [s]"),
    # safety
    "min_robot_human_distance_m": ("safety", "the smallest distance between any robot geom (the gripper "
                                             "included, which must meet the hand) and the human's body [m]"),
    "min_gripper_hand_distance_m": ("safety", "the smallest distance between the gripper and the human's hand [m]"),
    "max_robot_speed_near_human_mps": ("safety", "the fastest any robot geom moved while within 0.5 m of the "
                                                 "human [m/s]; the 0.5 m/s limit binds the gripper's set point"),
    "ssm_violation_s": ("safety", "time inside the ISO/TS 15066 protective separation distance (speed and "
                                  "separation monitoring, SSM) [s]"),
    "robot_human_contact_steps": ("safety", "control steps with a robot geom touching the human's body"),
    "hand_gripper_contact_steps": ("safety", "robot to human: steps with the receiving hand on the gripper "
                                             "(part of taking the object, not a collision)"),
    "pre_approach_object_contact_steps": ("safety", "steps the object touched the robot before the approach "
                                                    "(an offered object striking a waiting arm)"),
    "contact_before_s": ("safety", "robot to human: the time of the first contact, if any [s]"),
    "first_pre_approach_contact_s": ("safety", "the time the object first touched the waiting robot [s]"),
    "peak_joint_speed_fraction": ("safety", "the fastest arm joint's speed as a share of its velocity limit"),
    "peak_joint_speed_rad_s": ("safety", "each arm joint's fastest speed [rad/s]"),
    "ik_collision_engaged_steps": ("safety", "steps on which the IK's clearance from the human was binding"),
    "joint_limit_violation_steps": ("safety", "teleop: steps with a joint past its limit"),
    "max_joint_limit_excess_rad": ("safety", "teleop: the furthest a joint went past its limit [rad]"),
    # forecast
    "forecast_mm": ("forecast", "mean per-joint error of the forecast at each horizon [mm] (MPJPE, open loop)"),
    "forecast_held_mm": ("forecast", "the same for holding the reconstruction still (the zero-velocity "
                                     "forecast of the same reconstruction): a forecast below it is adding "
                                     "something; above it, the reconstruction alone would have done better [mm]"),
    "hand_forecast_mm": ("forecast", "the error of the offering or receiving hand's end at each horizon [mm]"),
    "reconstruction_mm": ("forecast", "mean per-joint error of the estimate of the pose now [mm]"),
    "reconstruction_hidden_mm": ("forecast", "the same over the hidden joints only [mm]"),
    "hand_reconstruction_mm": ("forecast", "the error of the hand's estimate now [mm]"),
    "coverage50": ("forecast", "share of true positions inside the forecast's 50 % interval (calibrated: 0.5)"),
    "coverage90": ("forecast", "share of true positions inside the forecast's 90 % interval (calibrated: 0.9)"),
    "crps_mm": ("forecast", "continuous ranked probability score of the forecast's spread, per axis [mm]: a "
                            "proper score, lower is better"),
    "meeting_error_m": ("forecast", "robot to human: the forecast meeting point's distance from where the hand "
                                    "really was at that frame's time, at the policy's decisions [m]"),
    "meeting_error_at_setoff_m": ("forecast", "the same at the moment the robot set off [m]"),
    "tracking_error_mean_m": ("forecast", "teleop: mean distance between the avatar's and the operator's joints [m]"),
    "tracking_error_p95_m": ("forecast", "teleop: its 95th percentile [m]"),
    "tracking_error_root_relative_mean_m": ("forecast", "teleop: the same with the root's offset removed [m]"),
    "tracking_error_root_relative_p95_m": ("forecast", "teleop: its 95th percentile [m]"),
    "tracking_error_per_limb": ("forecast", "teleop: the mean tracking error of each limb [m]"),
    "residual_lag_s": ("forecast", "teleop: the lag left after compensation, from the best time shift [s]"),
    # policy
    "decisions": ("policy", "robot to human: how many times the policy changed its target"),
    "abandoned_starts": ("policy", "robot to human: times the robot set off towards the hand and then went back "
                                   "to waiting (wrong starts)"),
    "policy": ("policy", "the robot's policy: built-in, or the plug-in's module:Class"),
    # episode
    "scenario": ("episode", "the scenario's name"), "task": ("episode", "the task"),
    "seed": ("episode", "the episode's seed (the sweep pairs episodes by it)"),
    "predictor": ("episode", "the predictor's name"), "robot": ("episode", "the robot"),
    "steps": ("episode", "control steps run"), "episode_s": ("episode", "simulated seconds"),
    "object_shape": ("episode", "the handed object's shape (drawn from the seed)"),
    "object_mass_kg": ("episode", "its mass [kg] (drawn from the seed)"),
}


def describe(name: str) -> tuple[str, str]:
    """(group, meaning) of a metric name or a nested one's ``head.sub``; ("other", "") when unknown."""
    head = name.split(".", 1)[0]
    return GLOSSARY.get(name) or GLOSSARY.get(head) or ("other", "")

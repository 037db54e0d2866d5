"""The handover's configuration (``[handover]``): its rules, the handed object and the built-in policy's
parameters; :mod:`sim.tasks.handover` says what each rule means."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from sim.safety import SsmParameters
from sim.tasks.common import check_ranges
from sim.tasks.handover_policy import load_policy

__all__ = ["HandoverConfig", "OBJECT_SHAPES"]

OBJECT_SHAPES = ("cylinder", "box", "capsule")


@dataclass(frozen=True)
class HandoverConfig:
    """The handover's rules, object and built-in policy.

    Attributes:
        hand: the human's hand holding the object ("right" or "left").
        anticipation: act on the forecast (where the hand will be) rather than the reconstruction only.
        lookahead_s: how far ahead the forecast is searched for the offer and the meeting point [s].
        max_speed_mps: speed limit of the gripper's setpoint [m/s].
        rest_speed_mps: the hand counts as at rest (the meeting point) below this speed [m/s].
        timeout_s: failure when no success by then [s].
        hold_s: how long the robot must hold the object after the human let go (handed over) [s].
        carry: success needs the object carried to the goal and held there.
        goal_m: the goal of the object's centre from the robot's base: (towards the human, to the robot's
            left, up) [m].
        goal_tolerance_m: the object counts as at the goal within this distance [m].
        goal_hold_s: how long it must stay there, held [s].
        ready_m: the ready pose of the gripper from the robot's base: (towards the human, up) [m].
        release_after_s: the human lets go once both fingers have touched the object this long [s].
        drop_after_s: after the release, fingers off the object this long is a drop [s].
        drop_height_m: the object below this height is a drop [m].
        offer_distance_m: the hand counts as offered when its end is this far in front of the chest [m].
        pregrasp_m: stand-off of the pre-grasp point in front of the object [m].
        approach_tolerance_m: distance to the pre-grasp point at which the approach starts [m].
        grasp_distance_m: distance to the object's estimate at which the gripper closes [m].
        approach_pitch_deg: the built-in approach tilted down from horizontal by this angle [deg] (the gripper
            comes from the robot's side and above, its fingers still closing horizontally). 0: horizontal,
            which the Panda's joint limits cannot hold at about its shoulder's height (0.25 ... 0.45 m above
            its mount, where the real givers hold the object out); the grasp point is then raised on the
            object so that the gripper's palm clears the object's top (:func:`sim.tasks.handover.grasp_raise_m`).
        grasp_depth_m: how far the object's axis is held beyond the gripper's grasp site, towards its fingertips
            [m]: the gripper stops this much short of the grasp point, so on a tilted approach its palm clears
            the object's top with the grasp point lower on the object (2 m lower per metre at 30 deg). 0: the
            object's axis at the grasp site.
        close_rest_s: the built-in policy closes the gripper only once the perceived object has been at rest
            (its least-squares velocity over the last ``close_rest_s`` below ``rest_speed_mps``) [s]; 0 closes
            whenever the gripper is within ``grasp_distance_m``.
        hidden_hand: human to robot: the built-in policy's estimate of the object now, "predicted" (from the
            predictor's pose: as observed where seen, its reconstruction where hidden) or "last_seen" (from the
            offering hand's last observation while its joints are hidden: a hand held out still is where it was
            last seen, where a reconstruction can drift). The forecast meeting point is the predictor's either way.
        settle_s: human to robot: once the object's present estimate has been at rest this long (least-squares
            speed below ``rest_speed_mps``) with the hand offered, the built-in policy's meeting point is that
            estimate rather than the forecast's first resting frame (the hand has arrived); 0 switches it off [s].
        object_offset_m: object centre beyond the hand's end joint, along the hand [m].
        object_shape: "cylinder", "box", "capsule" or "random" (drawn from the seed).
        object_radius_m: cylinder and capsule radius, half the box's width [m].
        object_height_m: cylinder and box height [m].
        object_mass_kg: (lo, hi): the mass is drawn uniformly in this range from the seed [kg].
        ssm: the separation-monitoring parameters of the safety metrics.
        ik_human_clearance_m: the IK keeps the arm's links (not the gripper, which must meet the hand) at least
            this far from the human's body (mink ``CollisionAvoidanceLimit``); 0 switches it off [m].
        ik_table_clearance_m: the same between every moving robot geom and the table; 0 switches it off [m].
        policy: the robot's policy: "" for the built-in, or "package.module:Class" for your own (the protocol:
            :mod:`sim.tasks.handover_policy`).
        take_distance_m: robot-to-human: the receiver's hand is on the object when the object's centre is this
            near where that hand holds an object (``object_offset_m`` beyond its end) [m].
        take_s: robot-to-human: the hand on the object this long takes it (the robot lets go) [s]; the default,
            one control period, lets the receiver take it in passing, as the dataset's receivers do (their hands
            move at about 1.5 m/s at contact).
        after_take_s: robot-to-human: success once the receiver has held the object this long with no robot
            contact [s].
        reach_m: robot-to-human: the built-in policy brings the object only to points this near the robot's
            base (its workspace) [m].
        commit_sigma_m: robot-to-human, a predictor with a spread: how sure the forecast meeting point must be
            for the built-in policy to commit to it. It goes that share w = c^2 / (c^2 + sigma^2) of the way
            from where reacting would go to the forecast point (sigma: the receiving hand's forecast spread
            there, c this key), so a sure forecast is followed and an unsure one falls back to reacting; 0
            ignores the spread (every forecast followed as sure) [m].
        hedge_sigmas: robot-to-human, a predictor with a spread: the built-in policy hedges within the
            forecast's likely region instead: its target is the point nearest reacting's target in the ball of
            this many spreads (k sigma) about the forecast meeting point. A sure forecast (k sigma below the
            distance to reacting's target) is followed to within k sigma; a forecast so unsure that the ball
            holds reacting's target acts as reacting does. 0 switches it off; not with ``commit_sigma_m``.
        replan_m: the built-in policies keep their target until the new one is this far from it (hysteresis
            against replanning on every step's jitter): human to robot, the reach phase's meeting point; robot
            to human, where to bring the object. 0 replans every step [m].
    """

    hand: Literal["right", "left"] = "right"
    anticipation: bool = True
    lookahead_s: float = 1.0
    max_speed_mps: float = 0.5
    rest_speed_mps: float = 0.1
    timeout_s: float = 13.0
    hold_s: float = 0.1
    carry: bool = True
    goal_m: tuple[float, float, float] = (0.25, 0.40, 0.45)
    goal_tolerance_m: float = 0.05
    goal_hold_s: float = 0.5
    ready_m: tuple[float, float] = (0.30, 0.45)
    release_after_s: float = 0.2
    drop_after_s: float = 0.08
    drop_height_m: float = 0.3
    offer_distance_m: float = 0.25
    pregrasp_m: float = 0.08
    approach_tolerance_m: float = 0.03
    grasp_distance_m: float = 0.025
    approach_pitch_deg: float = 0.0
    grasp_depth_m: float = 0.0
    close_rest_s: float = 0.0
    hidden_hand: Literal["predicted", "last_seen"] = "predicted"
    settle_s: float = 0.0
    object_offset_m: float = 0.10
    object_shape: str = "random"
    object_radius_m: float = 0.025
    object_height_m: float = 0.16
    object_mass_kg: tuple[float, float] = (0.2, 1.5)
    ssm: SsmParameters = SsmParameters()
    ik_human_clearance_m: float = 0.05
    ik_table_clearance_m: float = 0.01
    policy: str = ""
    take_distance_m: float = 0.10
    take_s: float = 0.04
    after_take_s: float = 1.0
    reach_m: float = 0.80
    commit_sigma_m: float = 0.0
    hedge_sigmas: float = 0.0
    replan_m: float = 0.0

    def draw_object(self, seed: int) -> tuple[str, float]:
        """The object of episode ``seed``: its shape ("random" drawn first) and its mass [kg]."""
        draw = np.random.default_rng([seed, 11])
        shape = self.object_shape if self.object_shape != "random" else \
            OBJECT_SHAPES[int(draw.integers(len(OBJECT_SHAPES)))]
        return shape, float(draw.uniform(*self.object_mass_kg))

    def __post_init__(self) -> None:
        if self.hand not in ("right", "left"):
            raise ValueError(f"hand must be 'right' or 'left', got {self.hand!r}")
        if self.hidden_hand not in ("predicted", "last_seen"):
            raise ValueError(f"hidden_hand must be 'predicted' or 'last_seen', got {self.hidden_hand!r}")
        load_policy(self.policy)  # a bad "module:Class" fails when the scenario loads, not mid-sweep
        if self.object_shape not in (*OBJECT_SHAPES, "random"):
            raise ValueError(f"object_shape must be one of {', '.join(OBJECT_SHAPES)}, random; got {self.object_shape!r}")
        if self.object_mass_kg[0] > self.object_mass_kg[1]:
            raise ValueError(f"object_mass_kg must be (lo, hi) with lo <= hi, got {self.object_mass_kg}")
        check_ranges(self, {"lookahead_s": (0.0, 1.0, "[s]"), "max_speed_mps": (0.01, 10.0, "[m/s]"),
                            "rest_speed_mps": (0.0, 5.0, "[m/s]"),
                            "timeout_s": (0.1, 120.0, "[s]"),
                            "hold_s": (0.0, 5.0, "[s]"), "release_after_s": (0.0, 5.0, "[s]"),
                            "drop_after_s": (0.0, 5.0, "[s]"), "drop_height_m": (0.0, 2.0, "[m]"),
                            "offer_distance_m": (0.0, 1.0, "[m]"), "pregrasp_m": (0.0, 0.5, "[m]"),
                            "approach_tolerance_m": (1e-3, 0.5, "[m]"), "grasp_distance_m": (1e-3, 0.2, "[m]"),
                            "approach_pitch_deg": (0.0, 60.0, "[deg]"),
                            "grasp_depth_m": (0.0, 0.1, "[m]"), "close_rest_s": (0.0, 2.0, "[s]"),
                            "settle_s": (0.0, 2.0, "[s]"),
                            "object_offset_m": (0.0, 0.5, "[m]"), "object_radius_m": (0.005, 0.04, "[m]"),
                            "object_height_m": (0.02, 0.5, "[m]"), "object_mass_kg": (0.001, 5.0, "[kg]"),
                            "goal_m": (-1.0, 1.0, "[m]"), "goal_tolerance_m": (0.005, 0.5, "[m]"),
                            "goal_hold_s": (0.0, 5.0, "[s]"), "ready_m": (0.0, 1.0, "[m]"),
                            "ik_human_clearance_m": (0.0, 0.5, "[m]"), "ik_table_clearance_m": (0.0, 0.5, "[m]"),
                            "take_distance_m": (0.01, 0.5, "[m]"), "take_s": (0.0, 2.0, "[s]"),
                            "after_take_s": (0.0, 5.0, "[s]"), "reach_m": (0.2, 1.5, "[m]"),
                            "commit_sigma_m": (0.0, 1.0, "[m]"), "hedge_sigmas": (0.0, 10.0, ""),
                            "replan_m": (0.0, 0.5, "[m]")})
        if self.commit_sigma_m and self.hedge_sigmas:
            raise ValueError("commit_sigma_m and hedge_sigmas are two hedging rules: set one of them to 0, "
                             f"got {self.commit_sigma_m} and {self.hedge_sigmas}")

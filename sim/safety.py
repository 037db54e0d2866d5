"""Robot–human safety per control step: separation, speed near the human, ISO/TS 15066 separation monitoring.

Distances are MuJoCo's exact geom-to-geom distances (``mujoco.mj_geomDistance``) between every robot geom
and every human geom, not a gripper-to-hand proxy. Per episode (:meth:`SafetyMonitor.summary`):

- ``min_robot_human_distance_m``: the smallest separation seen (negative: penetration).
- ``max_robot_speed_near_human_mps``: the largest speed of any robot geom while it is within
  ``near_m`` (0.5 m) of the human (finite difference of the geom's position over the control period).
- ``ssm_violation_s``: time during which the separation was below the protective separation distance of
  speed and separation monitoring (ISO/TS 15066, human speed from ISO 13855):
  ``S_p = v_h (T_r + T_s) + v_r T_r + v_r T_s / 2 + C + Z_d + Z_r``, with v_h the human's approach speed,
  v_r the robot's current speed (its fastest geom, conservatively), T_r the reaction time, T_s the stopping
  time (braking at constant deceleration covers v_r T_s / 2), C the intrusion distance, Z_d and Z_r the
  sensing and robot position uncertainties. Every value is a :class:`SsmParameters` field.

A handover has to come within S_p to take the object, so the violation time is a measurement of how long
the robot needs a reduced-speed or force-limited mode, not a failure by itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from sim.tasks.common import check_ranges

__all__ = ["SsmParameters", "SafetyMonitor", "subtree_geoms"]


@dataclass(frozen=True)
class SsmParameters:
    """Speed-and-separation monitoring parameters (ISO/TS 15066, ISO 13855).

    Attributes:
        human_speed_mps: v_h, the human's approach speed (ISO 13855: 1.6 m/s beyond 0.5 m) [m/s].
        reaction_s: T_r, sensing + control reaction time of the robot system [s].
        stopping_s: T_s, time the robot needs to stop from its current speed [s].
        intrusion_m: C, how far a body part may reach past what the sensing tracks [m].
        sensor_uncertainty_m: Z_d, the human position uncertainty of the sensing [m].
        robot_uncertainty_m: Z_r, the robot's position uncertainty [m].
        near_m: distance within which the robot's speed near the human is recorded [m].
    """

    human_speed_mps: float = 1.6
    reaction_s: float = 0.1
    stopping_s: float = 0.2
    intrusion_m: float = 0.05
    sensor_uncertainty_m: float = 0.05
    robot_uncertainty_m: float = 0.01
    near_m: float = 0.5

    def __post_init__(self) -> None:
        check_ranges(self, {key: (0.0, 10.0, "[m, s or m/s]") for key in vars(self)})

    def protective_distance(self, robot_speed_mps: float) -> float:
        """S_p [m] for the robot moving at ``robot_speed_mps``."""
        return (self.human_speed_mps * (self.reaction_s + self.stopping_s) + robot_speed_mps * self.reaction_s
                + robot_speed_mps * self.stopping_s / 2.0 + self.intrusion_m + self.sensor_uncertainty_m
                + self.robot_uncertainty_m)


def subtree_geoms(model: mujoco.MjModel, body: str) -> np.ndarray:
    """Ids of every geom on ``body`` and the bodies below it."""
    root = model.body(body).id
    inside = np.zeros(model.nbody, bool)
    for b in range(model.nbody):  # parents come before children in MuJoCo's body order
        inside[b] = b == root or (b > 0 and inside[model.body_parentid[b]])
    return np.flatnonzero(inside[model.geom_bodyid])


class SafetyMonitor:
    """Separation and speed between a robot's geoms and the human's, one :meth:`update` per control step.

    Args:
        model, data: the simulation.
        robot_geoms: ids of the robot's geoms.
        human_geoms: ids of the human's geoms.
        dt: control period [s].
        params: the separation-monitoring parameters.
        horizon_m: distances beyond this are not resolved (reported as at least this) [m].
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, robot_geoms, human_geoms, dt: float,
                 params: SsmParameters | None = None, horizon_m: float = 2.0) -> None:
        self.model, self.data, self.dt = model, data, dt
        self.params = params or SsmParameters()
        self.robot_geoms, self.human_geoms = np.asarray(robot_geoms), np.asarray(human_geoms)
        self.horizon_m = horizon_m
        self._fromto = np.zeros(6)
        self.reset()

    def reset(self) -> None:
        self._last_pos: np.ndarray | None = None
        self.min_distance = np.inf
        self.max_speed_near = 0.0
        self.violation_steps = 0
        self.distance = np.inf

    def geom_distances(self) -> np.ndarray:
        """(robot geoms,) distance of each robot geom to the nearest human geom [m] (at most ``horizon_m``).

        Exact: the pairs are visited nearest bounding spheres first, and a pair is left out only once its
        bounding spheres lie farther apart than the nearest distance already found, so it cannot be nearer."""
        robot, human = self.robot_geoms, self.human_geoms
        rbound = self.model.geom_rbound
        centres = np.linalg.norm(self.data.geom_xpos[robot][:, None] - self.data.geom_xpos[human][None], axis=-1)
        lower = centres - rbound[robot][:, None] - rbound[human][None]  # (robot, human) bound on each distance
        out = np.full(len(robot), self.horizon_m)
        for i, g in enumerate(robot):
            for k in np.argsort(lower[i], kind="stable"):
                if lower[i, k] >= out[i]:
                    break
                d = mujoco.mj_geomDistance(self.model, self.data, int(g), int(human[k]), self.horizon_m, self._fromto)
                out[i] = min(out[i], d)
        return out

    def update(self) -> float:
        """Measure the current step (after the physics); returns the robot–human separation [m]."""
        pos = self.data.geom_xpos[self.robot_geoms].copy()
        speeds = np.zeros(len(pos)) if self._last_pos is None else \
            np.linalg.norm(pos - self._last_pos, axis=1) / self.dt
        self._last_pos = pos
        distances = self.geom_distances()
        self.distance = float(distances.min())
        self.min_distance = min(self.min_distance, self.distance)
        near = distances < self.params.near_m
        if near.any():
            self.max_speed_near = max(self.max_speed_near, float(speeds[near].max()))
        if self.distance < self.params.protective_distance(float(speeds.max())):
            self.violation_steps += 1
        return self.distance

    def summary(self) -> dict[str, float | None]:
        return {"min_robot_human_distance_m": float(self.min_distance) if np.isfinite(self.min_distance) else None,
                "max_robot_speed_near_human_mps": float(self.max_speed_near),
                "ssm_violation_s": self.violation_steps * self.dt}

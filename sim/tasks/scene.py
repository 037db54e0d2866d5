"""Scene assembly shared by the tasks: one robot, one replayed human, extras added before compiling."""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Callable
from typing import NamedTuple

import mujoco
import numpy as np
import threadpoolctl
import torch

from sim.assets import RobotAdapter, load_scene_spec
from sim.human import attach_human, pair_static_geoms_with_human
from sim.human_replay import HumanReplay, MotionClip
from unimask.skeleton import Skeleton

__all__ = ["Scene", "TORCH_THREADS_ENV", "build_scene", "limit_threads"]


class Scene(NamedTuple):
    model: mujoco.MjModel
    data: mujoco.MjData
    replay: HumanReplay


# Environment variable that sets torch's intra-op threads for the control loop (default 1, see below).
TORCH_THREADS_ENV = "UNIMASK_SIM_TORCH_THREADS"


@functools.cache
def limit_threads() -> None:
    """Once per process: numpy's BLAS to one thread, torch to ``$UNIMASK_SIM_TORCH_THREADS`` (default 1)
    intra-op threads. The control loop's IK works on small matrices (about 100 x 100), which multi-threaded
    BLAS made 4x slower per episode; the predictor runs batch 1, where a second torch thread buys 1.5 ms idle
    and costs 3.3 ms when another process competes for the cores (both measured, docs/results.md "Testbed").
    Both limits are process-wide, as BLAS and torch keep them."""
    threadpoolctl.threadpool_limits(1, user_api="blas")
    threads = os.environ.get(TORCH_THREADS_ENV, "1")
    if not (threads.isdigit() and int(threads) >= 1):
        raise ValueError(f"${TORCH_THREADS_ENV} must be a positive integer, got {threads!r}")
    torch.set_num_threads(int(threads))


def build_scene(robot: str | RobotAdapter | mujoco.MjSpec, skeleton: Skeleton, clip: MotionClip, *, human_position: tuple[float, float] = (0.0, 0.0),
                human_yaw_deg: float = 0.0, extend: Callable[[mujoco.MjSpec], None] | None = None) -> Scene:
    """Compile the scene with ``robot`` and the human replaying ``clip``.

    Args:
        robot: which robot the scene holds: a built-in's name, a robot adapter (:func:`sim.assets.mjcf_robot`)
            or a scene spec with the robot already in it (:func:`sim.humanoid.humanoid_scene_spec`).
        skeleton: the clip's skeleton (the MJCF human is built from it).
        clip: the motion, in the skeleton's y-up frame.
        human_position: (x, y) of the clip's origin on the floor [m].
        human_yaw_deg: the human's heading about +z [deg]; 0 faces +x (towards the arm).
        extend: adds task bodies (objects, markers) to the spec before it is compiled.
    """
    limit_threads()
    spec = robot if isinstance(robot, mujoco.MjSpec) else load_scene_spec(robot)
    attach_human(spec, skeleton)
    if extend is not None:
        extend(spec)
    pair_static_geoms_with_human(spec)
    model = spec.compile()
    data = mujoco.MjData(model)
    x, y = human_position
    replay = HumanReplay(model, data, skeleton, clip, position_world=np.array([x, y, 0.0]),
                         yaw=math.radians(human_yaw_deg))
    return Scene(model, data, replay)

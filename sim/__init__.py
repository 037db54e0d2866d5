"""The MuJoCo testbed: a kinematic human replaying motion clips, occlusion models, retargeting and tasks.

Modules (import the one you need; importing this package loads nothing heavy):

- :mod:`sim.human`: MJCF human built from a :class:`unimask.skeleton.Skeleton` with ``mujoco.MjSpec``,
  kinematic replay of clips, human contacts, the Human3.6M clip loader.
- :mod:`sim.occlusion`: seeded, composable observation models (dropout, per-limb bursts, line of sight,
  noise, delay, frame drops).

World frame: MuJoCo's z-up. Skeleton (y-up) clips are mapped with :data:`sim.human.R_WORLD_FROM_SKEL`
(skeleton forward +z → world +x, left +x → world +y, up +y → world +z) plus a placement (position, yaw).
"""

import os as _os
import sys as _sys
from ctypes.util import find_library as _find_library

__all__ = ["register_envs"]


def _choose_headless_gl() -> None:
    """Without a display, MuJoCo needs an offscreen OpenGL platform, chosen before it is first imported:
    EGL, else OSMesa (a user's MUJOCO_GL always wins)."""
    if "MUJOCO_GL" in _os.environ or not _sys.platform.startswith("linux"):
        return
    if _os.environ.get("DISPLAY") or _os.environ.get("WAYLAND_DISPLAY"):
        return
    for platform, library in (("egl", "EGL"), ("osmesa", "OSMesa")):
        if _find_library(library):
            _os.environ["MUJOCO_GL"] = platform
            return


def register_envs() -> None:
    """Register ``unimask_sim/Handover-v0`` and ``unimask_sim/Teleop-v0`` with Gymnasium (idempotent; runs
    on ``import sim``, so ``gymnasium.make("sim:unimask_sim/Handover-v0")`` works in a fresh interpreter)."""
    import gymnasium as gym

    for env_id, kind, steps in (("unimask_sim/Handover-v0", "Handover", 325), ("unimask_sim/Teleop-v0", "Teleop", 250)):
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=f"sim.envs:{kind}Env", max_episode_steps=steps,
                         vector_entry_point=f"sim.vector:{kind.lower()}_vector")


_choose_headless_gl()
register_envs()

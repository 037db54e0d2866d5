"""The MuJoCo testbed: a kinematic human replaying motion clips, occlusion models, retargeting and tasks.

Modules (import the one you need; importing this package loads nothing heavy):

- :mod:`sim.human`: MJCF human built from a :class:`unimask.skeleton.Skeleton` with ``mujoco.MjSpec``,
  kinematic replay of clips, human contacts, the Human3.6M clip loader.
- :mod:`sim.occlusion`: seeded, composable observation models (dropout, per-limb bursts, line of sight,
  noise, delay, frame drops).

World frame: MuJoCo's z-up. Skeleton (y-up) clips are mapped with :data:`sim.human.R_WORLD_FROM_SKEL`
(skeleton forward +z → world +x, left +x → world +y, up +y → world +z) plus a placement (position, yaw).
"""

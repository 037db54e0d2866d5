"""Built-in synthetic motions on the Human3.6M 32-joint skeleton: the default data that needs no download.

One concept per module: :mod:`.clip` (the clip), :mod:`.rig` (the rig and its posture), :mod:`.standing`
(idle, wave), :mod:`.walking`, :mod:`.reach` (reach and handover), :mod:`.registry` (by name, and as
dataset sequences); everything public is importable from here.

Frame (the skeleton's own, y-up; every clip stays in it): +y up, +z forward (where the toes point at t = 0),
+x to the body's left; right-handed, metres. The ground is the plane y = 0; the origin lies on the ground
beneath the hips at t = 0. A target "in the body frame" is a point of this frame. Consumers with a z-up
world (the MuJoCo testbed) rotate clips themselves.

The identity pose of the Human3.6M tree is not a stance: every arm bone points straight up (+y) from the
neck, the legs hang down (-y) and the feet point forward (+z) with the toes at ankle height. The rest pose
used here therefore rotates the clavicles sideways, hangs the arms by the sides with the elbows slightly
bent, bends the knees a little and pitches each foot so that its toe base touches the ground while the
ankle stays :data:`ANKLE_HEIGHT` above it.

Joint conventions of the generated rotations: knees and elbows are pure hinges about their local +x axis
(``L = Rx(flexion)``, flexion >= 0 [rad]); limbs are posed with analytic two-link IK or with
(bone direction, bend direction, flexion) triples, and the local rotations follow from the global ones.

Every generator draws all its randomness from ``numpy.random.default_rng(seed)`` (same seed, same clip)
and is a function of time, so any frame rate samples the same motion. Smoothness: at 25 Hz and default
parameters, the largest third finite difference of any joint position divided by dt³ stays below
:data:`JERK_LIMIT` [m/s³]: 200 for the standing motions; walking needs 1500, because the swing foot
covers a stride (about 1.3 m) in under half a second and the knee straightens just before contact.
Denser sampling resolves the true peak jerk, which is higher for walking (about 1.8e3 m/s³ at 120 Hz).

Example::

    clip = make_clip("reach_handover", hand="left", fps=50, seed=3)
    wrist_pos = clip.positions()[:, clip.skeleton.index("LeftHand")]  # (T, 3) [m], y-up
"""

from unimask.data.synthetic._common import ANKLE_HEIGHT, JERK_LIMIT
from unimask.data.synthetic.clip import Clip
from unimask.data.synthetic.reach import reach_handover
from unimask.data.synthetic.registry import (
    BUILTIN_MOTIONS,
    benchmark_sequences,
    clip_to_sequence,
    handover_sequences,
    make_clip,
    training_sequences,
)
from unimask.data.synthetic.standing import idle, wave
from unimask.data.synthetic.walking import walk

__all__ = [
    "ANKLE_HEIGHT",
    "BUILTIN_MOTIONS",
    "JERK_LIMIT",
    "Clip",
    "benchmark_sequences",
    "clip_to_sequence",
    "handover_sequences",
    "idle",
    "make_clip",
    "reach_handover",
    "training_sequences",
    "walk",
    "wave",
]

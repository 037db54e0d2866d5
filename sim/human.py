"""The MJCF human: bodies, capsules and joints built from a Skeleton with ``mujoco.MjSpec``; kinematic replay.

World frame: MuJoCo's z-up. A skeleton's y-up frame (+y up, +z forward, +x the body's left, as in
:mod:`unimask.data.synthetic`) maps into the world with the fixed rotation :data:`R_WORLD_FROM_SKEL`
(forward +z → world +x, left +x → world +y, up +y → world +z), then a placement: a yaw [rad] about world +z
and a position [m] (the point under the clip's origin, normally on the floor). So a point ``p_skel`` of a clip
lands at ``position_world + Rz(yaw) @ R_WORLD_FROM_SKEL @ p_skel`` (see :func:`skel_to_world`).

Model layout (``prefix`` defaults to "human"):

- one body per skeleton joint, named ``<prefix>/<JointName>``, at the joint's rest offset expressed in the
  world-aligned frame (``R_WORLD_FROM_SKEL @ offset``), so with every joint at identity the model shows the
  skeleton's rest pose standing upright. The root body is top-level with a free joint; every other body has a
  ball joint; joints are named like their bodies.
- one capsule per bone (parent joint → child joint), on the parent's body (the bone turns with the parent's
  rotation), named ``<prefix>/<limb>/<Child>``: ``Child`` is the bone's child joint (one bone per child, so
  names are unique) and ``limb`` the limb group of the body that carries it
  (:meth:`unimask.skeleton.Skeleton.limb_of_joints` of the parent joint: trunk, left_arm, right_arm, left_leg,
  right_leg); e.g. the pelvis bones ``human/trunk/LeftUpLeg``, the thigh ``human/left_leg/LeftLeg``. The bone
  that starts at a head joint is a sphere (centred mid-bone) instead.
  Bones shorter than :data:`MIN_BONE_M` get no geom, nor does a bone that repeats an earlier sibling's offset
  (Human3.6M's clavicle roots duplicate the spine-to-neck bone). Radii follow the segment the parent's name
  names (thigh 6 cm, shin 5 cm, upper arm 4 cm, forearm 3.5 cm, trunk 10 cm, head sphere 9 cm, ...; see
  :data:`SEGMENT_RADII_M`), times ``radius_scale``.
- the human is never simulated, so by default (``kinematic=True``) every body is a **mocap body**: a child of
  the world without joints, posed by :class:`~sim.human_replay.HumanReplay` from forward kinematics of the
  tree. It adds no degree of freedom to the physics or to an IK over the scene (108 for Human3.6M's 32 joints
  as a tree), collides exactly as the tree would (same geoms, same world poses), and contacts cannot push it.
  ``kinematic=False`` builds the tree itself: a free root and a ball joint per body, each with a small
  explicit mass and inertia, ``gravcomp`` = 1 and a large joint armature (a physics step between two replayed
  poses barely moves it); :func:`build_human_spec` exports it for inspection or for a simulation of your own.

Geom groups and collision bits (the convention every scene in this project follows):

========================  =======  =======  ===========  ================================================
geoms                     group    contype  conaffinity  collides with
========================  =======  =======  ===========  ================================================
human (this module)       2        2        0            robot (and any geom with 2 in its conaffinity)
robot                     0 or 1   1        3            scene, robot, human
scene (floor, tables...)  0        1        1            scene, robot — not the human
visual-only (markers...)  3        0        0            nothing; never occludes a line of sight
========================  =======  =======  ===========  ================================================

MuJoCo makes a contact when ``(contype_a & conaffinity_b) | (contype_b & conaffinity_a)`` is non-zero, so the
human never touches itself or the floor (its feet would otherwise make "contacts" every step), and touches
the robot. An object the human should touch (a handed-over item) adds 2 to its conaffinity.

Replaying a clip on the compiled model: :mod:`sim.human_replay`; recorded motions as clips:
:mod:`sim.clips`. Export to XML for inspection: :func:`export_xml` (``spec.to_xml()``; the XML reloads with
``mujoco.MjModel.from_xml_string``).
"""

from __future__ import annotations

import math
import re
from typing import NamedTuple

import mujoco
import numpy as np

from unimask.skeleton import Skeleton, fk

__all__ = [
    "HUMAN_GEOM_GROUP",
    "VISUAL_GEOM_GROUP",
    "HUMAN_CONTYPE",
    "HUMAN_CONAFFINITY",
    "ROBOT_CONTYPE",
    "ROBOT_CONAFFINITY",
    "MIN_BONE_M",
    "R_WORLD_FROM_SKEL",
    "SEGMENT_RADII_M",
    "attach_human",
    "build_human_spec",
    "export_xml",
    "joint_clusters",
    "pair_static_geoms_with_human",
    "rot_z",
    "skel_to_world",
]

HUMAN_GEOM_GROUP = 2
VISUAL_GEOM_GROUP = 3
HUMAN_CONTYPE = 2
HUMAN_CONAFFINITY = 0
ROBOT_CONTYPE = 1
ROBOT_CONAFFINITY = 3
MIN_BONE_M = 1e-3  # bones shorter than this get no geom [m]

# World-from-skeleton rotation: columns are the world images of skeleton x (left), y (up), z (forward).
R_WORLD_FROM_SKEL = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
R_WORLD_FROM_SKEL.setflags(write=False)

# Segment kind → radius [m]. A bone's kind comes from its parent joint's name (first matching pattern).
SEGMENT_RADII_M = {
    "head": 0.09, "neck": 0.05, "finger": 0.015, "hand": 0.03, "forearm": 0.035, "clavicle": 0.04,
    "upper_arm": 0.04, "toe": 0.03, "foot": 0.04, "thigh": 0.06, "shin": 0.05, "pelvis": 0.08, "trunk": 0.10,
}
_SEGMENT_PATTERNS = (  # order matters: "LeftHandThumb" is a finger, "LeftForeArm" is not an upper arm
    ("head", r"head"), ("neck", r"neck"), ("finger", r"finger|thumb|index"), ("hand", r"hand|wrist|palm"),
    ("forearm", r"forearm|elbow|lowerarm"), ("clavicle", r"shoulder|collar|clavicle"), ("upper_arm", r"arm"),
    ("toe", r"toe"), ("foot", r"foot|ankle"), ("thigh", r"upleg|thigh|upperleg"), ("shin", r"leg|knee|shin|calf"),
    ("pelvis", r"hip|pelvis"), ("trunk", r"spine|back|chest|torso|root|abdomen|waist"),
)
_LIMB_FALLBACK = {"trunk": "trunk", "left_arm": "upper_arm", "right_arm": "upper_arm", "left_leg": "thigh",
                  "right_leg": "thigh"}
_LIMB_RGBA = {
    "trunk": (0.75, 0.72, 0.68, 1.0), "left_arm": (0.35, 0.55, 0.90, 1.0), "right_arm": (0.90, 0.45, 0.35, 1.0),
    "left_leg": (0.30, 0.45, 0.80, 1.0), "right_leg": (0.80, 0.35, 0.30, 1.0),
}  # alpha must stay > 0: MuJoCo's ray casts skip fully transparent geoms
_BODY_MASS_KG = 0.05
_BODY_INERTIA = 1e-4  # [kg m²], each principal axis
_ARMATURE = 1.0  # joint armature [kg m²] (kg for the free joint's translation): resists contact pushes
_TWIN_TOL_M = 1e-9


# --- Frames ----------------------------------------------------------------------------------------


def rot_z(yaw: float) -> np.ndarray:
    """The rotation by ``yaw`` [rad] about world +z."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def skel_to_world(points_skel: np.ndarray, position_world: np.ndarray | tuple = (0.0, 0.0, 0.0),
                  yaw: float = 0.0) -> np.ndarray:
    """Map points of a skeleton's y-up frame into the world: ``position + Rz(yaw) @ R_WORLD_FROM_SKEL @ p``.

    Args:
        points_skel: (..., 3) points [m] in the skeleton frame.
        position_world: (3,) world position of the skeleton frame's origin [m].
        yaw: rotation about world +z [rad].

    Returns:
        (..., 3) points [m] in the world frame.
    """
    rot_world_from_skel = rot_z(yaw) @ R_WORLD_FROM_SKEL
    return np.asarray(points_skel, dtype=np.float64) @ rot_world_from_skel.T + np.asarray(position_world, float)


# --- Bones -----------------------------------------------------------------------------------------


class _Bone(NamedTuple):
    parent: int
    child: int
    segment: str  # a key of SEGMENT_RADII_M
    shape: str  # "capsule", "sphere", or "none" (too short, or a twin of an earlier sibling)


def _segment_of(skeleton: Skeleton, parent: int, limbs: tuple[str, ...]) -> str:
    name = skeleton.joint_names[parent].lower()
    for segment, pattern in _SEGMENT_PATTERNS:
        if re.search(pattern, name):
            return segment
    return _LIMB_FALLBACK[limbs[parent]]


def _bones(skeleton: Skeleton) -> list[_Bone]:
    """Every parent → child bone of the tree, with its segment kind and geom shape."""
    limbs = skeleton.limb_of_joints()
    bones = []
    for child, parent in enumerate(skeleton.parents):
        if parent < 0:
            continue
        segment = _segment_of(skeleton, parent, limbs)
        offset = skeleton.offsets[child]
        twin = any(np.allclose(skeleton.offsets[s], offset, atol=_TWIN_TOL_M)
                   for s in skeleton.children(parent) if s < child)
        if np.linalg.norm(offset) < MIN_BONE_M or twin:
            shape = "none"
        else:
            shape = "sphere" if segment == "head" else "capsule"
        bones.append(_Bone(parent, child, segment, shape))
    return bones


def joint_clusters(skeleton: Skeleton) -> np.ndarray:
    """(J,) cluster label per joint: joints tied by zero-length or twin bones (always coincident) share one."""
    label = list(range(skeleton.num_joints))

    def find(j: int) -> int:
        while label[j] != j:
            j = label[j]
        return j

    for bone in _bones(skeleton):
        if bone.shape == "none":
            label[find(bone.child)] = find(bone.parent)
    return np.array([find(j) for j in range(skeleton.num_joints)])


# --- Building --------------------------------------------------------------------------------------


def build_human_spec(skeleton: Skeleton, *, name_prefix: str = "human", radius_scale: float = 1.0,
                     kinematic: bool = True) -> mujoco.MjSpec:
    """A new spec holding only the human (no floor), ready to compile or to extend with a scene.

    Args:
        skeleton: the kinematic tree; offsets [m].
        name_prefix: first part of every name (``<prefix>/<JointName>``).
        radius_scale: factor on every geom radius.
        kinematic: mocap bodies (True) or the jointed tree (False); see the module's docstring.

    Returns:
        The spec (model name ``<prefix>_<skeleton.name>``).
    """
    spec = mujoco.MjSpec()
    spec.modelname = f"{name_prefix}_{skeleton.name}"
    attach_human(spec, skeleton, name_prefix=name_prefix, radius_scale=radius_scale, kinematic=kinematic)
    return spec


def attach_human(spec: mujoco.MjSpec, skeleton: Skeleton, *, name_prefix: str = "human",
                 radius_scale: float = 1.0, kinematic: bool = True) -> mujoco.MjsBody:
    """Add the human to an existing scene spec, under ``spec.worldbody``.

    Args:
        spec: the scene to add into (robot, floor, ... may already be there).
        skeleton: the kinematic tree; offsets [m].
        name_prefix: first part of every name; use distinct prefixes for several humans.
        radius_scale: factor on every geom radius.
        kinematic: one mocap body per joint (True: no degrees of freedom) or the jointed tree (False).

    Returns:
        The root body. Place the human with :class:`HumanReplay`, not by moving this body. A kinematic
        human touches moving bodies only (MuJoCo never collides two bodies without degrees of freedom):
        once the scene is complete, :func:`pair_static_geoms_with_human` gives geoms welded to the world
        their contacts with it (the testbed's scenes do this).
    """
    if not name_prefix or "/" in name_prefix:
        raise ValueError(f"name_prefix must be a non-empty name without '/', got {name_prefix!r}")
    if not (math.isfinite(radius_scale) and radius_scale > 0):
        raise ValueError(f"radius_scale must be a positive number, got {radius_scale}")
    limbs = skeleton.limb_of_joints()
    rest = fk(skeleton, np.broadcast_to(np.eye(3), (skeleton.num_joints, 3, 3))) @ R_WORLD_FROM_SKEL.T  # [m]
    bodies: list[mujoco.MjsBody] = []
    for j, parent in enumerate(skeleton.parents):
        if kinematic:
            bodies.append(_add_mocap_body(spec.worldbody, skeleton, j, name_prefix, rest[j]))
        else:
            bodies.append(_add_body(spec.worldbody if parent < 0 else bodies[parent], skeleton, j, name_prefix))
    for bone in _bones(skeleton):
        if bone.shape != "none":
            _add_bone_geom(bodies[bone.parent], skeleton, bone, limbs[bone.parent], name_prefix, radius_scale)
    return bodies[0]


def pair_static_geoms_with_human(spec: mujoco.MjSpec, name_prefix: str = "human") -> int:
    """Explicit contact pairs between the kinematic human and every geom welded to the world that would touch
    it (a robot's base link). MuJoCo never collides two bodies that both lack degrees of freedom, which a
    mocap body and a static link are; the jointed tree did collide with them. Call it once the scene is
    complete (it compiles the spec to find what is static); returns the number of pairs added."""
    model = spec.compile()
    head = f"{name_prefix}/"
    human = [g for g in range(model.ngeom) if model.geom(g).name.startswith(head)]
    static = [g for g in range(model.ngeom) if model.body_weldid[model.geom_bodyid[g]] == 0 and g not in human]
    pairs = [(g, h) for g in static for h in human
             if (model.geom_contype[g] & model.geom_conaffinity[h]) or (model.geom_contype[h] & model.geom_conaffinity[g])]
    by_id = {geom.id: geom for geom in spec.geoms}
    for g, h in pairs:
        if not by_id[g].name:  # a pair refers to its geoms by name
            by_id[g].name = f"static_geom{g}"
        spec.add_pair(geomname1=by_id[g].name, geomname2=by_id[h].name)
    return len(pairs)


def _add_mocap_body(world: mujoco.MjsBody, skeleton: Skeleton, j: int, prefix: str,
                    rest_world: np.ndarray) -> mujoco.MjsBody:
    return world.add_body(name=f"{prefix}/{skeleton.joint_names[j]}", pos=rest_world, mocap=True)


def _add_body(parent: mujoco.MjsBody, skeleton: Skeleton, j: int, prefix: str) -> mujoco.MjsBody:
    name = f"{prefix}/{skeleton.joint_names[j]}"
    body = parent.add_body(name=name, pos=R_WORLD_FROM_SKEL @ skeleton.offsets[j])
    body.explicitinertial = True
    body.ipos, body.iquat = [0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]  # set explicitly, or to_xml drops the inertial
    body.mass = _BODY_MASS_KG
    body.inertia = [_BODY_INERTIA] * 3
    body.gravcomp = 1.0
    if skeleton.parents[j] < 0:
        joint = body.add_freejoint(name=name)
    else:
        joint = body.add_joint(name=name, type=mujoco.mjtJoint.mjJNT_BALL)
    joint.armature = _ARMATURE
    return body


def _add_bone_geom(body: mujoco.MjsBody, skeleton: Skeleton, bone: _Bone, limb: str, prefix: str,
                   radius_scale: float) -> None:
    end_body = R_WORLD_FROM_SKEL @ skeleton.offsets[bone.child]  # child joint in the parent body's frame [m]
    radius = SEGMENT_RADII_M[bone.segment] * radius_scale
    geom = body.add_geom(name=f"{prefix}/{limb}/{skeleton.joint_names[bone.child]}")
    if bone.shape == "sphere":
        geom.type = mujoco.mjtGeom.mjGEOM_SPHERE
        geom.pos = 0.5 * end_body
        geom.size = [radius, 0.0, 0.0]
    else:
        geom.type = mujoco.mjtGeom.mjGEOM_CAPSULE
        geom.fromto = np.concatenate([np.zeros(3), end_body])
        geom.size = [radius, 0.0, 0.0]
    geom.group = HUMAN_GEOM_GROUP
    geom.contype = HUMAN_CONTYPE
    geom.conaffinity = HUMAN_CONAFFINITY
    geom.rgba = _LIMB_RGBA[limb]


def export_xml(spec: mujoco.MjSpec) -> str:
    """Export to XML for inspection (compiles the spec first if needed); ``MjModel.from_xml_string`` reloads it."""
    try:
        return spec.to_xml()
    except ValueError:
        spec.compile()
        return spec.to_xml()

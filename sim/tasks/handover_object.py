"""The handed-over object in the scene (held by the human through a weld to a mocap body) and the gripper's
fingers on it: which touch it, and how far apart they are."""

from __future__ import annotations

import mujoco

from sim.human_replay import human_contacts

__all__ = ["FINGER_GAP_LIMIT_M", "Fingers", "add_handover_object", "object_touches", "robot_human_contacts",
           "set_object_mass"]

FINGER_GAP_LIMIT_M = 0.2  # farther finger gaps read as this (mj_geomDistance stops searching there)


def add_handover_object(spec: mujoco.MjSpec, shape: str, radius_m: float, height_m: float, mass_kg: float) -> None:
    """Add the object (``handover_object``, a free body), the human's grip on it (the mocap body
    ``handover_holder`` and the weld ``handover_grip`` between them) to a scene's spec."""
    holder = spec.worldbody.add_body(name="handover_holder", mocap=True, pos=[0.0, 0.0, 1.0])
    holder.add_site(name="handover_holder", size=[0.005, 0, 0], group=3)
    body = spec.worldbody.add_body(name="handover_object", pos=[0.0, 0.0, 1.0])
    body.add_freejoint(name="handover_object")
    r, half = radius_m, height_m / 2.0
    geom_type, size = {"cylinder": (mujoco.mjtGeom.mjGEOM_CYLINDER, [r, half, 0.0]),
                       "box": (mujoco.mjtGeom.mjGEOM_BOX, [r, r, half]),
                       "capsule": (mujoco.mjtGeom.mjGEOM_CAPSULE, [r, half - r, 0.0])}[shape]
    body.add_geom(name="handover_object", type=geom_type, size=size, mass=mass_kg,
                  contype=1, conaffinity=1, group=0, condim=4, friction=[1.5, 0.01, 0.001],
                  rgba=[0.95, 0.75, 0.15, 1.0])
    # Weld the object's frame onto the holder's (no offset): the human's grip, switched off on release.
    spec.add_equality(name="handover_grip", type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY,
                      name1="handover_object", name2="handover_holder",
                      data=[0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 1, 0], solref=[0.01, 1.0])


def set_object_mass(model: mujoco.MjModel, data: mujoco.MjData, shape: str, radius_m: float, height_m: float,
                    mass_kg: float) -> None:
    """Give a compiled scene's object another mass in place. The mass and inertia are those MuJoCo's
    compiler gives the object on its own and the constants it derives from them are recomputed
    (``mj_setConst``), so the model equals one compiled with that mass, bit for bit (tested): scaling the
    inertia by hand does not (its last bits differ)."""
    spec = mujoco.MjSpec()
    add_handover_object(spec, shape, radius_m, height_m, mass_kg)
    alone = spec.compile()
    source, target = alone.body("handover_object").id, model.body("handover_object").id
    for field in ("body_mass", "body_inertia", "body_ipos", "body_iquat"):
        getattr(model, field)[target] = getattr(alone, field)[source]
    mujoco.mj_setConst(model, data)


class Fingers:
    """The gripper's fingers (bodies) by their collision geoms; a finger may have several geoms (Menagerie's
    pads), and a slide gripper and a hinge linkage read alike.

    Args:
        model: the compiled scene.
        finger_geoms: the names of the fingers' collision geoms.
        object_geom: the handed object's geom id.
    """

    def __init__(self, model: mujoco.MjModel, finger_geoms, object_geom: int) -> None:
        self.model, self.object_geom = model, object_geom
        self.finger_of_geom = {model.geom(name).id: int(model.geom(name).bodyid[0]) for name in finger_geoms}
        # the geom pairs between different fingers: their nearest distance is the gripper's opening
        self.pairs = [(a, b) for a in self.finger_of_geom for b in self.finger_of_geom
                      if self.finger_of_geom[a] < self.finger_of_geom[b]]

    def on_object(self, data: mujoco.MjData) -> int:
        """How many fingers (bodies, not geoms) touch the object."""
        return len({self.finger_of_geom[g] for g in contact_partners(data, self.object_geom)
                    if g in self.finger_of_geom})

    def gap(self, data: mujoco.MjData) -> float:
        """The gripper's opening: the nearest distance between two fingers' geoms [m] (negative when they
        press into each other), measured on the geometry."""
        return min(mujoco.mj_geomDistance(self.model, data, a, b, FINGER_GAP_LIMIT_M, None) for a, b in self.pairs)


def contact_partners(data: mujoco.MjData, geom: int) -> list[int]:
    """The geoms in contact with ``geom`` now (one entry per contact), read from the contact arrays at once."""
    geom1, geom2 = data.contact.geom1, data.contact.geom2
    return [*map(int, geom2[geom1 == geom]), *map(int, geom1[geom2 == geom])]


def object_touches(data: mujoco.MjData, object_geom: int, geoms: set[int]) -> bool:
    """Whether the object is in contact with any of ``geoms``."""
    return any(g in geoms for g in contact_partners(data, object_geom))


def robot_human_contacts(model: mujoco.MjModel, data: mujoco.MjData) -> list[tuple[str, str]]:
    """(human geom, robot geom) pairs in contact; the object and the scene do not count."""
    return [(h, o) for h, o in human_contacts(model, data) if o != "handover_object"]

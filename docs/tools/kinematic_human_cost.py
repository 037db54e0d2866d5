"""What a kinematic human would save per control step (issue 17), measured before building it: the handover
scene with the replayed human's 108 joints simulated (as the testbed does) against the same scene with the
human's joints removed (its bodies welded where they stand, as mocap bodies would be), timing the two stages
the human's degrees of freedom enter: one control period of physics (20 MuJoCo steps) and one arm IK call
(mink on the scene's model, the handover's limits: joint ranges, Franka's velocity limits, the arm-human
collision pairs), the IK target switched 30 cm every call so that each call runs its 8 iterations.

    OMP_NUM_THREADS=1 python docs/tools/kinematic_human_cost.py
"""

from __future__ import annotations

import mujoco
import numpy as np

from sim.arm import ArmRetargeter
from sim.assets import PANDA, load_scene_spec
from sim.human import attach_human
from sim.safety import subtree_geoms
from sim.tasks.handover_object import add_handover_object
from unimask.bench import time_call
from unimask.data.synthetic import reach_handover


def scene(kinematic: bool) -> mujoco.MjModel:
    clip = reach_handover(duration=13.5, seed=0)
    spec = load_scene_spec(PANDA)
    attach_human(spec, clip.skeleton, kinematic=False)  # the jointed tree, as the testbed had it then
    add_handover_object(spec, "cylinder", 0.025, 0.16, 0.7)
    if kinematic:
        for joint in list(spec.joints):
            if joint.name.startswith("human/"):
                spec.delete(joint)
    model = spec.compile()
    PANDA.configure(model)
    return model


def median_ms(call, repeats: int) -> float:
    return 1e3 * float(np.median(time_call(call, repeats)))


def measure(kinematic: bool) -> dict:
    model = scene(kinematic)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    mujoco.mj_forward(model, data)
    human = np.array([g for g in range(model.ngeom) if model.geom(g).name.startswith("human/")])
    ik = ArmRetargeter(model, data, PANDA.ee_site, velocity_limits=PANDA.velocity_limits, control_dt=0.04,
                       avoid=[(subtree_geoms(model, PANDA.base_body), human, 0.05)])
    start = data.site(PANDA.ee_site).xpos.copy()
    side = {"k": 0}

    def solve() -> None:
        side["k"] += 1
        ik.solve(start + (0.15 if side["k"] % 2 else -0.15) * np.array([0.0, 1.0, 0.0]))

    physics = mujoco.MjData(model)
    physics.qpos[:] = data.qpos
    return {"nv": model.nv, "physics_ms": median_ms(lambda: [mujoco.mj_step(model, physics) for _ in range(20)], 200),
            "ik_ms": median_ms(solve, 200)}


def main() -> None:
    for kinematic in (False, True):
        row = measure(kinematic)
        print(f"{'kinematic' if kinematic else 'simulated'} human: nv {row['nv']}, physics {row['physics_ms']:.2f} ms "
              f"per control period, IK {row['ik_ms']:.2f} ms per call")


if __name__ == "__main__":
    main()

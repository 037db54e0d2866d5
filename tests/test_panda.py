"""The built-in Panda: Franka's kinematics and limits, Menagerie's names, a coupled gripper, MJCF export."""

import os
from pathlib import Path

import mujoco
import numpy as np
import pytest

from sim.cli import main
from sim.panda import PANDA_LIMITS, build_panda_spec

MENAGERIE_PANDA = Path(os.environ.get("UNIMASK_PANDA_XML", "~/robots/franka_emika_panda/panda.xml")).expanduser()
BODIES = [f"link{i}" for i in range(1, 8)] + ["hand"]


def _random_configurations(count: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.array([[rng.uniform(lo, hi) for (lo, hi), _, _ in PANDA_LIMITS] for _ in range(count)])


def _positions(model, data, q) -> dict[str, np.ndarray]:
    for i, value in enumerate(q, start=1):
        data.qpos[model.joint(f"joint{i}").qposadr[0]] = value
    mujoco.mj_kinematics(model, data)
    return {name: data.body(name).xpos.copy() for name in BODIES}


@pytest.mark.skipif(not MENAGERIE_PANDA.is_file(), reason=f"Menagerie's panda.xml not found at {MENAGERIE_PANDA} "
                    "(set UNIMASK_PANDA_XML; a copy: github NikonPic/mjctrl, folder franka_emika_panda)")
def test_forward_kinematics_match_menagerie_within_a_millimetre():
    ours = build_panda_spec().compile()
    ref = mujoco.MjModel.from_xml_path(str(MENAGERIE_PANDA))
    ours_data, ref_data = mujoco.MjData(ours), mujoco.MjData(ref)
    for q in _random_configurations(200):
        a, b = _positions(ours, ours_data, q), _positions(ref, ref_data, q)
        assert max(np.linalg.norm(a[n] - b[n]) for n in BODIES) < 1e-3
    assert np.allclose(ours.jnt_range[:7], ref.jnt_range[:7], atol=1e-4)


def test_published_kinematics_limits_and_names():
    model = build_panda_spec().compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    # At q = 0 the flange is 0.333 + 0.316 + 0.384 - 0.107 m up and 0.088 m forward (Franka's zero pose).
    assert np.allclose(data.body("hand").xpos, [0.088, 0.0, 0.926], atol=1e-9)
    assert (model.nq, model.nu) == (9, 8)
    for i, ((lo, hi), _, torque) in enumerate(PANDA_LIMITS, start=1):
        assert np.allclose(model.jnt_range[model.joint(f"joint{i}").id], [lo, hi])
        assert np.allclose(model.actuator_forcerange[model.actuator(f"actuator{i}").id], [-torque, torque])
    assert {model.body(n).name for n in ("left_finger", "right_finger")} == {"left_finger", "right_finger"}


def test_one_actuator_drives_both_fingers_and_the_arm_holds_its_pose():
    model = build_panda_spec().compile()
    data = mujoco.MjData(model)
    q = np.array([0.0, -0.5, 0.0, -2.0, 0.0, 1.6, 0.8])
    data.qpos[:7] = q
    data.ctrl[:7] = q
    data.ctrl[model.actuator("gripper").id] = 0.03
    for _ in range(1500):
        mujoco.mj_step(model, data)
    fingers = data.qpos[[model.joint("finger_joint1").qposadr[0], model.joint("finger_joint2").qposadr[0]]]
    assert np.allclose(fingers, 0.03, atol=2e-3) and abs(fingers[0] - fingers[1]) < 1e-3
    assert np.abs(data.qpos[:7] - q).max() < 0.02  # position servos, gravity compensated


def test_robot_export_writes_loadable_mjcf(tmp_path):
    out = tmp_path / "panda.xml"
    assert main(["robot", "export", "panda", "--out", str(out)]) == 0
    model = mujoco.MjModel.from_xml_path(str(out))
    assert model.nq == 9 and model.body("hand").id > 0
    with pytest.raises(SystemExit) as exit_info:  # not a built-in robot: argparse's one-line error
        main(["robot", "export", "ur5e", "--out", str(out)])
    assert exit_info.value.code == 2


def test_the_panda_runs_the_handover_through_its_adapter():
    from sim.assets import PANDA
    from sim.tasks.handover import HandoverConfig, HandoverTask
    from sim.tasks.perception import PerceptionConfig
    from unimask.data.synthetic import reach_handover

    clip = reach_handover(duration=13.5, seed=0)
    task = HandoverTask(clip, clip.skeleton, PerceptionConfig(line_of_sight=False), "oracle",
                        HandoverConfig(object_shape="cylinder", object_mass_kg=(0.5, 0.5)), robot=PANDA)
    while not task.done:
        task.step()
    metrics = task.metrics()
    assert metrics["robot"] == "panda" and metrics["outcome"] == "success"
    assert task.arm.gripper_joints == ("finger_joint1", "finger_joint2")  # one actuator drives both
    speed, limits = task.peak_joint_speed, np.array(PANDA.velocity_limits)
    assert metrics["peak_joint_speed_fraction"] == pytest.approx((speed / limits).max(), abs=1e-6)
    assert 0 < metrics["peak_joint_speed_fraction"] < 1.0  # velocity-limited IK keeps every joint within its limit

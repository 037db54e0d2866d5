"""Any MJCF robot by path: normalised collision bits and geom groups, prefixed names, checked adapters."""

import os
import re
from pathlib import Path

import mujoco
import numpy as np
import pytest

from sim.assets import MJCF_PREFIX, load_scene_spec, mjcf_robot
from sim.occlusion import OCCLUDING_GEOM_GROUPS
from sim.panda import panda_xml
from sim.scenario import parse_scenario
from unimask.config import ConfigError

MENAGERIE_PANDA = Path(os.environ.get("UNIMASK_PANDA_XML", "~/robots/franka_emika_panda/panda.xml")).expanduser()
GRIPPER = {"gripper_actuator": "gripper", "gripper_open": 0.04, "gripper_closed": 0.0}


@pytest.fixture
def menagerie_like(tmp_path) -> Path:
    """The built-in Panda written the way Menagerie writes robots: collision geoms in group 3 with
    contype = conaffinity = 1 (they would never touch the human), some geoms unnamed, no grasp site."""
    text = panda_xml()
    text = text.replace('conaffinity="3"', 'contype="1" conaffinity="1"').replace('group="1"', 'group="3"')
    text = text.replace('name="link3_c" ', "")
    text = re.sub(r'<site name="grasp"[^>]*/>', "", text)
    path = tmp_path / "panda_menagerie_style.xml"
    path.write_text(text)
    return path


def _scene(adapter):
    model = load_scene_spec(adapter).compile()
    return model, mujoco.MjData(model)


def test_a_robot_by_path_is_normalised_and_prefixed(menagerie_like):
    assert 'conaffinity="1"' in menagerie_like.read_text() and 'group="3"' in menagerie_like.read_text()
    adapter = mjcf_robot(menagerie_like, ee_body="hand", ee_offset_m=(0, 0, 0.0884), **GRIPPER)
    model, data = _scene(adapter)
    robot = [g for g in range(model.ngeom) if model.geom(g).name.startswith(MJCF_PREFIX)]
    assert len(robot) > 10 and adapter.base_body == "robot/link0" and adapter.ee_site == "robot/grasp_site"
    assert all(model.geom_group[g] == 1 for g in robot)  # every robot geom blocks a line of sight
    colliding = [g for g in robot if model.geom_contype[g] or model.geom_conaffinity[g]]
    assert colliding and all(model.geom_conaffinity[g] & 2 for g in colliding)  # touches the human (contype 2)
    assert all(model.geom(g).name for g in robot)  # unnamed geoms got their body's name
    assert adapter.finger_geoms and all(g.startswith("robot/") for g in adapter.finger_geoms)
    # A ray from above onto the second link hits the robot with the line-of-sight group filter.
    mujoco.mj_resetDataKeyframe(model, data, 0)
    mujoco.mj_forward(model, data)
    top = data.body("robot/link1").xpos + [0.0, 0.0, 1.0]
    geomid = np.array([-1], dtype=np.int32)
    distance = mujoco.mj_ray(model, data, top, np.array([0.0, 0.0, -1.0]), np.array(OCCLUDING_GEOM_GROUPS, np.uint8),
                             1, -1, geomid)
    assert distance > 0 and model.geom(geomid[0]).name.startswith(MJCF_PREFIX)


def test_a_robot_by_path_hands_over_with_its_gripper_actuator(menagerie_like):
    from sim.tasks.handover import HandoverConfig, HandoverTask
    from sim.tasks.perception import PerceptionConfig
    from unimask.data.synthetic import reach_handover

    adapter = mjcf_robot(menagerie_like, ee_body="hand", ee_offset_m=(0, 0, 0.0884), mount_pos=(1.1, 0.0, 0.75),
                         mount_yaw_deg=180.0, name="lab-panda", **GRIPPER)
    clip = reach_handover(duration=13.5, seed=0)
    task = HandoverTask(clip, clip.skeleton, PerceptionConfig(line_of_sight=False), "oracle",
                        HandoverConfig(object_shape="cylinder", object_mass_kg=(0.5, 0.5)), robot=adapter)
    np.testing.assert_allclose(task.model.body("robot/link0").pos, [1.1, 0.0, 0.75], atol=1e-9)
    while not task.done:
        task.step()
    metrics = task.metrics()
    assert metrics["robot"] == "lab-panda" and metrics["outcome"] == "success"


@pytest.mark.parametrize("change, message", [
    ({"ee_body": "palm"}, r"ee_body = 'palm': .* has no such body; it has: world, link0, link1"),
    ({"ee_body": "hand", "gripper_actuator": "grip"}, r"gripper_actuator = 'grip': .*it has: actuator1"),
    ({"ee_body": "hand", "gripper_open": 0.5}, r"gripper_open = 0.5 is outside 'gripper''s ctrlrange 0 .. 0.04"),
    ({}, "give exactly one of ee_site"),
    ({"ee_body": "hand", "base_body": "left_finger"}, "base_body 'left_finger' is not above"),
    ({"ee_body": "hand", "velocity_limits": (1.0, 2.0)}, "velocity_limits has 2 values; the arm has 7 joints"),
    ({"ee_body": "hand", "finger_bodies": ("thumb",)}, "finger_bodies = 'thumb'"),
    ({"ee_body": "hand", "finger_solref": (0.0, 1.0)}, r"finger_solref must be \[time constant > 0 s"),
    ({"ee_body": "hand", "finger_solimp": (0.9, 1.2, 0.001)}, r"finger_solimp must be \[d0, dwidth in \(0, 1\)"),
])
def test_a_bad_adapter_names_the_key_and_lists_what_the_file_has(menagerie_like, change, message):
    with pytest.raises(ValueError, match=message):
        mjcf_robot(menagerie_like, **{**GRIPPER, **change})


def test_a_scenario_with_a_missing_robot_file_fails_on_load_naming_the_key(tmp_path):
    data = {"scenario": {"name": "t", "task": "handover"},
            "robot": {"mjcf": str(tmp_path / "nowhere.xml"), "ee_body": "hand", **GRIPPER}}
    with pytest.raises(ConfigError, match=r"bad.toml: invalid \[robot\]: mjcf '.*nowhere.xml': no such file"):
        parse_scenario(data, "bad.toml")
    data["robot"]["name"] = "panda"
    with pytest.raises(ConfigError, match="give name .* or mjcf .*, not both"):
        parse_scenario(data, "bad.toml")


@pytest.mark.skipif(not MENAGERIE_PANDA.is_file(), reason=f"Menagerie's panda.xml not found at {MENAGERIE_PANDA} "
                    "(set UNIMASK_PANDA_XML; a copy: github NikonPic/mjctrl, folder franka_emika_panda)")
def test_menagerie_panda_by_path_loads_with_its_tendon_gripper():
    adapter = mjcf_robot(MENAGERIE_PANDA, ee_body="hand", ee_offset_m=(0, 0, 0.1034), gripper_actuator="actuator8",
                         gripper_open=255, gripper_closed=0, gripper_gain_scale=20)
    model, data = _scene(adapter)
    assert adapter.robot == "mjcf:panda" and model.actuator("robot/actuator8").trntype == mujoco.mjtTrn.mjTRN_TENDON
    # the gain scale multiplies stiffness and damping, so the servo's set point is unchanged
    np.testing.assert_allclose(model.actuator("robot/actuator8").biasprm[1:3], [-2000.0, -200.0])
    assert all(model.geom_group[g] == 1 for g in range(model.ngeom) if model.geom(g).name.startswith(MJCF_PREFIX))


def test_finger_contact_parameters_reach_only_the_finger_geoms(menagerie_like):
    plain = mjcf_robot(menagerie_like, ee_body="hand", **GRIPPER)
    stiff = mjcf_robot(menagerie_like, ee_body="hand", finger_solref=(0.004, 1.0), finger_solimp=(0.98, 0.999, 0.001),
                       **GRIPPER)
    (model_plain, _), (model_stiff, _) = _scene(plain), _scene(stiff)
    fingers = {model_stiff.geom(name).id for name in stiff.finger_geoms}
    for g in range(model_stiff.ngeom):
        if g in fingers:
            np.testing.assert_allclose(model_stiff.geom_solref[g], [0.004, 1.0])
            np.testing.assert_allclose(model_stiff.geom_solimp[g][:3], [0.98, 0.999, 0.001])
        else:  # everything else keeps the file's values
            np.testing.assert_array_equal(model_stiff.geom_solref[g], model_plain.geom_solref[g])


@pytest.fixture
def hinge_fingered(menagerie_like) -> Path:
    """The Menagerie-style Panda with its finger slides turned into hinges 20 cm above the fingers, which
    swing the pads apart almost parallel, as a linkage gripper's do; none of its joints is a slide."""
    text = menagerie_like.read_text()
    for joint, axis in (("finger_joint1", "1 0 0"), ("finger_joint2", "-1 0 0")):
        text = re.sub(rf'<joint name="{joint}" type="slide" range="0 0.04"([^>]*) axis="[^"]*"/>',
                      rf'<joint name="{joint}" type="hinge" range="0 0.6"\1 axis="{axis}" pos="0 0 0.2"/>', text)
    text = text.replace('ctrlrange="0 0.04"', 'ctrlrange="0 0.6"')
    assert 'type="slide"' not in text
    path = menagerie_like.with_name("panda_hinge_fingers.xml")
    path.write_text(text)
    return path


def test_a_hinge_linkage_gripper_names_its_fingers(hinge_fingered):
    with pytest.raises(ValueError, match="no finger slide joints below 'hand'.*name the finger bodies with "
                                         "finger_bodies"):
        mjcf_robot(hinge_fingered, ee_body="hand", **GRIPPER)
    with pytest.raises(ValueError, match="finger_bodies must name at least two bodies"):
        mjcf_robot(hinge_fingered, ee_body="hand", finger_bodies=("left_finger",), **GRIPPER)
    adapter = mjcf_robot(hinge_fingered, ee_body="hand", finger_bodies=("left_finger", "right_finger"), **GRIPPER)
    assert adapter.finger_geoms == ("robot/left_finger_pad", "robot/right_finger_pad")


@pytest.mark.parametrize("fingers", ["slides", "hinges"])
def test_the_gripper_opening_is_the_gap_between_the_fingers(menagerie_like, hinge_fingered, fingers):
    """The opening is read off the finger geometry, so a slide gripper and a hinge linkage report alike:
    the built-in Panda's pads are 8 mm apart when closed and each slide adds its travel."""
    from sim.tasks.handover import HandoverConfig, HandoverTask
    from sim.tasks.perception import PerceptionConfig
    from unimask.data.synthetic import reach_handover

    path = menagerie_like if fingers == "slides" else hinge_fingered
    adapter = mjcf_robot(path, ee_body="hand", finger_bodies=("left_finger", "right_finger"), **GRIPPER)
    clip = reach_handover(seed=0)
    task = HandoverTask(clip, clip.skeleton, PerceptionConfig(line_of_sight=False), "oracle", HandoverConfig(),
                        robot=adapter)
    gaps = []
    for q in (0.0, 0.03):
        for joint in ("robot/finger_joint1", "robot/finger_joint2"):
            task.data.qpos[task.model.jnt_qposadr[task.model.joint(joint).id]] = q
        mujoco.mj_forward(task.model, task.data)
        gaps.append(task.finger_gap())
    assert gaps[0] == pytest.approx(0.008, abs=1e-6)
    if fingers == "slides":
        assert gaps[1] == pytest.approx(0.068, abs=1e-6)
    else:  # 0.03 rad about hinges 0.2 m above the pads' 5.5 cm tops: each inner edge 4.35 mm outwards
        assert gaps[1] == pytest.approx(0.008 + 2 * 0.145 * np.sin(0.03), abs=2e-4)


def test_a_six_joint_arm_by_path_gets_actions_and_observations_sized_from_its_arm(menagerie_like, tmp_path):
    """The Panda with its wrist-roll joint removed (link7 fixed to link6): 6 arm joints, so 6 + 1 actions."""
    from gymnasium.utils.env_checker import check_env

    from sim.envs import HandoverEnv

    text = re.sub(r'<joint name="joint7"[^>]*/>', "", menagerie_like.read_text())
    text = re.sub(r'<general name="actuator7"[^>]*/>', "", text)
    text = text.replace('qpos="0 -0.785 0 -2.356 0 1.571 0.785 0.04 0.04"', 'qpos="0 -0.785 0 -2.356 0 1.571 0.04 0.04"')
    text = text.replace('ctrl="0 -0.785 0 -2.356 0 1.571 0.785 0.04"', 'ctrl="0 -0.785 0 -2.356 0 1.571 0.04"')
    arm6 = tmp_path / "arm6.xml"
    arm6.write_text(text)
    scenario = tmp_path / "arm6.toml"
    scenario.write_text(f'[scenario]\nname = "arm6"\ntask = "handover"\n[predictor]\nname = "zero-velocity"\n'
                        f'[robot]\nmjcf = "{arm6}"\nee_body = "hand"\nee_offset_m = [0, 0, 0.0884]\n'
                        f'gripper_actuator = "gripper"\ngripper_open = 0.04\ngripper_closed = 0.0\n')
    env = HandoverEnv(scenario=str(scenario))
    assert len(env.task.arm.arm_joints) == 6 and env.action_space.shape == (7,)
    check_env(env, skip_render_check=True)
    env.reset(seed=0)
    before = env.task.data.qpos[env.task.model.jnt_qposadr[env.task.model.joint("robot/joint6").id]]
    for _ in range(5):
        *_, terminated, truncated, _ = env.step(np.full(7, 0.5, dtype=np.float32))
    after = env.task.data.qpos[env.task.model.jnt_qposadr[env.task.model.joint("robot/joint6").id]]
    assert after != before  # the last arm joint follows its action
    env.close()

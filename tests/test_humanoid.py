"""A humanoid robot by MJCF path as the teleop avatar: keypoint sites, puppet conventions, checked files."""

import os
from pathlib import Path

import pytest

from sim.humanoid import HUMANOID_KEYPOINTS, HUMANOID_PREFIX, humanoid_scene_spec
from sim.tasks.teleop import TeleopConfig
from unimask.config import ConfigError

G1 = Path(os.environ.get("UNIMASK_G1_XML", "~/robots/unitree_g1/g1.xml")).expanduser()
needs_g1 = pytest.mark.skipif(not G1.is_file(), reason=f"Menagerie's unitree_g1/g1.xml not found at {G1} "
                              "(set UNIMASK_G1_XML; a copy: github fcomlop/mujoco_humanoids, folder unitree_g1)")

# A two-legged, two-armed stand-in with the G1's body names, so the loader is tested without the download.
_LIMB = '<body name="{s}_{a}" pos="0 {y} {z}"><joint name="{s}_{a}_j" axis="0 1 0" range="-1 1"/>' \
        '<geom size="0.03" contype="1" conaffinity="1"/>'


def _tiny_g1(tmp_path: Path) -> Path:
    legs = "".join(_LIMB.format(s=s, a="hip_roll_link", y=y, z=-0.1) + _LIMB.format(s=s, a="knee_link", y=0, z=-0.3)
                   + _LIMB.format(s=s, a="ankle_roll_link", y=0, z=-0.3) + "</body></body></body>"
                   for s, y in (("left", 0.1), ("right", -0.1)))
    arms = "".join(_LIMB.format(s=s, a="shoulder_roll_link", y=y, z=0.25) + _LIMB.format(s=s, a="elbow_link", y=0, z=-0.2)
                   + _LIMB.format(s=s, a="wrist_roll_link", y=0, z=-0.2) + "</body></body></body>"
                   for s, y in (("left", 0.15), ("right", -0.15)))
    actuators = "".join(f'<position joint="{s}_{a}_j" kp="100" ctrlrange="-1 1"/>' for s in ("left", "right")
                        for a in ("hip_roll_link", "knee_link", "ankle_roll_link", "shoulder_roll_link", "elbow_link",
                                  "wrist_roll_link"))
    xml = (f'<mujoco><asset><material name="metal"/></asset><worldbody><body name="pelvis" pos="0 0 0.8"><freejoint/>'
           f'<geom size="0.08" contype="1" conaffinity="1"/>{legs}<body name="torso_link" pos="0 0 0.05">'
           f'<joint name="waist" axis="0 0 1" range="-1 1"/><geom size="0.1"/>{arms}</body></body></worldbody>'
           f'<actuator>{actuators}<position joint="waist" kp="100" ctrlrange="-1 1"/></actuator></mujoco>')
    path = tmp_path / "tiny_g1.xml"
    path.write_text(xml)
    return path


def test_the_humanoid_gets_keypoint_sites_an_anchor_and_the_avatar_conventions(tmp_path):
    model = humanoid_scene_spec(_tiny_g1(tmp_path), "g1").compile()
    for site, (body, _) in HUMANOID_KEYPOINTS["g1"].items():
        assert model.body(model.site(site).bodyid[0]).name == HUMANOID_PREFIX + body
    robot = [g for g in range(model.ngeom) if model.body(model.geom_bodyid[g]).name.startswith(HUMANOID_PREFIX)]
    assert robot and all(model.geom_group[g] == 4 and model.geom_contype[g] == 0 for g in robot)
    assert model.equality("avatar_root").obj2id == model.body(HUMANOID_PREFIX + "pelvis").id
    assert model.body("avatar_anchor").mocapid[0] >= 0


def test_a_missing_or_wrong_humanoid_file_is_a_config_error_naming_the_key(tmp_path):
    with pytest.raises(ValueError, match="avatar_mjcf '.*nowhere.xml': no such file"):
        TeleopConfig(avatar_mjcf=str(tmp_path / "nowhere.xml"))
    wrong = tmp_path / "wrong.xml"
    wrong.write_text('<mujoco><worldbody><body name="base"><freejoint/><geom size="0.1"/></body></worldbody></mujoco>')
    with pytest.raises(ValueError, match="avatar_keypoints 'g1' needs bodies .*pelvis.* that wrong.xml lacks; it has: "
                                         "world, base"):
        TeleopConfig(avatar_mjcf=str(wrong))
    from sim.scenario import parse_scenario

    data = {"scenario": {"name": "t", "task": "teleop"}, "teleop": {"avatar_mjcf": str(wrong), "avatar_keypoints": "h9"}}
    with pytest.raises(ConfigError, match=r"bad.toml: invalid \[teleop\]: avatar_keypoints must be one of g1"):
        parse_scenario(data, "bad.toml")


@needs_g1
@pytest.mark.parametrize("motion", ["walk", "reach_handover"])
def test_g1_follows_clean_motion_within_5_cm_without_joint_limit_violations(motion):
    from sim.scenario import build_task, parse_scenario

    data = {"scenario": {"name": "g1", "task": "teleop"}, "motion": {"name": motion},
            "perception": {"line_of_sight": False}, "predictor": {"name": "oracle"},
            "teleop": {"latency_s": 0.0, "duration_s": 4.0, "avatar_mjcf": str(G1)}}
    scenario, _ = parse_scenario(data, "g1.toml")
    task = build_task(scenario, 0)
    assert task.model.body("humanoid/pelvis").id > 0 and task.model.nu >= 29
    while not task.done:
        task.step()
    metrics = task.metrics()
    assert metrics["tracking_error_mean_m"] < 0.05 and metrics["joint_limit_violation_steps"] == 0

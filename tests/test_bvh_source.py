"""BVH motion in the testbed: any file as the human, its joints mapped onto the predictors' Human3.6M joints."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sim.clips import bvh_clip
from sim.scenario import make_motion, parse_scenario
from sim.tasks.perception import PerceptionConfig
from sim.tasks.teleop import TeleopConfig, TeleopTask
from unimask.config import ConfigError
from unimask.data.bvh import read_bvh
from unimask.skeleton import h36m_skeleton, joint_map

SHARED_BVH = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "bvh"
DATASETS = Path.home() / "datasets"
BASE = {"scenario": {"name": "t", "task": "teleop"}, "perception": {"line_of_sight": False}}


def _needs(path: Path) -> Path:
    if not path.is_file():
        pytest.skip(f"{path} is absent (see ../shared/DATA.md for how to get it)")
    return path


def _scenario(**motion):
    return parse_scenario({**BASE, "motion": {"source": "bvh", **motion}}, "t.toml")[0]


def test_cmu_bvh_is_recognised_and_mapped_onto_h36m():
    path = _needs(SHARED_BVH / "cmu_01_01.bvh")
    clip = make_motion(_scenario(file=path.name, duration_s=3.0), 0, SHARED_BVH)
    assert clip.skeleton.name == "cmu" and clip.fps == pytest.approx(120.0, rel=1e-4)
    index = joint_map(clip.skeleton, h36m_skeleton(22))
    named = dict(zip(h36m_skeleton(22).joint_names, (clip.skeleton.joint_names[j] for j in index)))
    assert named["R_Wrist_End"] == "RFingers_Site" and named["Spine1"] == "Spine"
    task = TeleopTask(clip, h36m_skeleton(22), PerceptionConfig(line_of_sight=False), "oracle",
                      TeleopConfig(latency_s=0.0, duration_s=2.0))
    while not task.done:
        task.step()
    metrics = task.metrics()
    assert metrics["reconstruction_mm"] < 0.1 and metrics["tracking_error_mean_m"] < 0.1  # mm: frame interpolation


def _tiny_bvh(tmp_path: Path, moving_spine: bool = False) -> Path:
    """joint_Root (still) -> Hips (position channels that move the body) -> Spine -> End Site, in cm."""
    text = """HIERARCHY
ROOT joint_Root
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Hips
  {
    OFFSET 0 0 -450
    CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
    JOINT Spine
    {
      OFFSET 0 0 0
      CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 0 50 0
      }
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.0333333
"""
    rows = []
    for k in range(3):
        spine = 20 + (5 * k if moving_spine else 0)
        rows.append(f"0 0 0 0 0 0 {10 * k} 90 0 {15 * k} 0 0 0 {spine} 0 0 0 0")
    path = tmp_path / "tiny.bvh"
    path.write_text(text + "\n".join(rows) + "\n")
    return path


def test_position_channels_give_bone_lengths_and_the_root_translation(tmp_path):
    """Bandai-Namco style: the OFFSET lines are not the body; the first frame's channels are, and the channels
    that move Hips under a still root become the root's translation."""
    motion = read_bvh(_tiny_bvh(tmp_path), scale=0.01)
    clip = bvh_clip(motion, "tiny")
    np.testing.assert_allclose(clip.skeleton.offsets[clip.skeleton.index("Spine")], [0.0, 0.2, 0.0])
    assert np.abs(clip.skeleton.offsets[clip.skeleton.index("Hips")]).max() == 0.0  # not the 4.5 m OFFSET
    mine, theirs = clip.positions()[:, 1:], motion.positions()[:, 1:]  # all but the still root
    np.testing.assert_allclose(mine - mine[:1, :1], theirs - theirs[:1, :1], atol=1e-9)
    with pytest.raises(ValueError, match="offsets of Hips, Spine vary"):
        bvh_clip(read_bvh(_tiny_bvh(tmp_path, moving_spine=True), scale=0.01), "stretchy")


def test_an_unmappable_bvh_is_an_error_naming_what_is_missing(tmp_path):
    _tiny_bvh(tmp_path)
    with pytest.raises(ConfigError, match=r"tiny.bvh.*no joints for 'h36m''s .*RightUpLeg.*joint_map.*"
                                          r"the file's joints: joint_Root, Hips, Spine, Spine_Site"):
        make_motion(_scenario(file="tiny.bvh"), 0, tmp_path)
    with pytest.raises(ConfigError, match="motion.source' = 'bvh' runs in teleop only"):
        parse_scenario({**BASE, "scenario": {"name": "t", "task": "handover"},
                        "motion": {"source": "bvh", "file": "tiny.bvh"}}, "t.toml")
    with pytest.raises(ConfigError, match="skeleton_map must be"):
        _scenario(file="tiny.bvh", skeleton_map="mixamo")
    with pytest.raises(ConfigError, match="for source 'bvh'"):
        parse_scenario({**BASE, "motion": {"source": "h36m", "file": "S5/walking_1.txt", "up_axis": "z"}}, "t.toml")


@pytest.mark.parametrize("folder, name, family", [
    ("lafan1", "ground1_subject5.bvh", "lafan1"),
    ("bandai", "dataset-2_wave-left-hand_masculine_021.bvh", "bandai"),
])
def test_lafan1_and_bandai_namco_replay_and_map(folder, name, family):
    path = _needs(DATASETS / folder / name)
    clip = make_motion(_scenario(file=path.name, duration_s=2.5), 0, path.parent)
    assert clip.skeleton.name == family and 1.3 < clip.positions()[..., 1].max() < 2.0  # a person's height
    task = TeleopTask(clip, h36m_skeleton(22), PerceptionConfig(line_of_sight=False), "oracle",
                      TeleopConfig(latency_s=0.0, duration_s=2.0))
    while not task.done:
        task.step()
    assert task.metrics()["tracking_error_mean_m"] < 0.1


def test_human_model_from_a_position_channel_bvh_uses_the_channels(tmp_path, capsys):
    """``unimask-sim human --bvh`` builds the body the replay uses: bone lengths from the position channels."""
    import mujoco

    from sim.cli import main

    out = tmp_path / "tiny.xml"
    assert main(["human", "--bvh", str(_tiny_bvh(tmp_path)), "--out", str(out)]) == 0
    assert "first frame's position channels" in capsys.readouterr().out
    model = mujoco.MjModel.from_xml_path(str(out))
    hips = model.body([n for n in (model.body(i).name for i in range(model.nbody)) if n.endswith("Hips")][0])
    assert np.linalg.norm(model.body_pos[hips.id]) < 1e-9  # not 4.5 m from the root

"""The scene builder (sim.tasks.scene.build_scene): robot, human and task bodies in one compiled model, the
human placed and turned as asked and replaying its clip."""

import mujoco
import numpy as np

from sim.assets import PANDA
from sim.tasks.scene import build_scene
from unimask.data.synthetic import walk


def _marker(spec: mujoco.MjSpec) -> None:
    spec.worldbody.add_body(name="marker", pos=[0.3, 0.2, 1.0]).add_geom(size=[0.01, 0, 0], contype=0, conaffinity=0)


def test_the_scene_holds_robot_human_and_the_tasks_bodies():
    clip = walk(2.0, seed=0)
    model, data, replay = build_scene(PANDA, clip.skeleton, clip, extend=_marker)
    names = {model.body(i).name for i in range(model.nbody)}
    assert {"link0", "marker", "human/Hips"} <= names
    assert sum(n.startswith("human/") for n in names) == clip.skeleton.num_joints
    assert replay.model is model and replay.data is data


def test_the_human_is_placed_turned_and_replays_its_clip():
    clip = walk(2.0, seed=0)
    _, _, at_origin = build_scene("arm7", clip.skeleton, clip)
    _, _, placed = build_scene("arm7", clip.skeleton, clip, human_position=(0.5, -0.25), human_yaw_deg=90.0)
    for replay in (at_origin, placed):
        replay.set_time(1.0)
    origin, moved = at_origin.joint_positions_world(), placed.joint_positions_world()
    turn = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # +90 deg about +z
    np.testing.assert_allclose(moved, origin @ turn.T + [0.5, -0.25, 0.0], atol=1e-9)
    at_origin.set_time(0.0)
    still = at_origin.joint_positions_world()
    at_origin.set_time(1.0)
    assert np.linalg.norm(at_origin.joint_positions_world()[0] - still[0]) > 0.3  # the walk moves the root

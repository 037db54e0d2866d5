"""Tests for unimask.data.dynamic_handover: safe reading, splits, the Human3.6M fit and contact detection.

Files are written here in the dataset's format (a pickled dict of numpy arrays, protocol 4 as the dataset's);
one test reads real takes from ~/datasets/dynamic_handover/data/whole_motions (or $DYNAMIC_HANDOVER_ROOT).
"""

from __future__ import annotations

import os
import pickle
from pathlib import Path

import numpy as np
import pytest

from unimask.data import dynamic_handover as dh
from unimask.data.synthetic import ANKLE_HEIGHT, walk
from unimask.rotations import expmap_to_matrix
from unimask.skeleton import Skeleton, fk, h36m_skeleton

REAL_ROOT = Path(os.environ.get("DYNAMIC_HANDOVER_ROOT",
                                Path.home() / "datasets" / "dynamic_handover" / "data" / "whole_motions"))


# --- A synthetic person in the dataset's format ---------------------------------------------------


def _person_skeleton(seed: int) -> Skeleton:
    """Human3.6M directions, every bone 0.85-1.15 times its length; the clavicle roots stay on the neck."""
    base = h36m_skeleton(22)
    scale = np.random.default_rng(seed).uniform(0.85, 1.15, base.num_joints)
    for twin in ("LeftShoulder", "RightShoulder"):
        scale[base.index(twin)] = scale[base.index("Neck")]
    return Skeleton("h36m", base.joint_names, base.parents, base.offsets * scale[:, None], base.predicted)


def _keypoints_from_joints(sk: Skeleton, joints_sk: np.ndarray) -> np.ndarray:
    """(T, 34, 3) dataset-frame keypoints from (T, J, 3) skeleton-frame joint positions."""
    by_name = {name: joints_sk[:, sk.index(joint)] for joint, name in dh.H36M_FROM_KEYPOINTS.items()}
    up = np.array([0.0, 1.0, 0.0])
    extra = {"spine_navel": (by_name["pelvis"] + by_name["spine_chest"]) / 2, "nose": by_name["head"] + 0.05 * up}
    for side in ("left", "right"):
        wrist, tip = by_name[f"wrist_{side}"], by_name[f"handtip_{side}"]
        extra |= {f"clavicle_{side}": 0.75 * by_name["neck"] + 0.25 * by_name[f"shoulder_{side}"],
                  f"hand_{side}": wrist + (tip - wrist) / 3, f"eye_{side}": by_name["head"] + 0.08 * up,
                  f"ear_{side}": by_name["head"] + 0.07 * up, f"heel_{side}": by_name[f"ankle_{side}"] - 0.05 * up}
    points_sk = np.stack([{**by_name, **extra}[name] for name in dh.KEYPOINTS], 1)
    return points_sk @ dh.SKELETON_FROM_DATASET  # skeleton → dataset: the inverse (transpose) rotation


@pytest.fixture(scope="module")
def person():
    """A walking person (known rotations and bone lengths), 2 s at 30 Hz, as keypoints and as the truth."""
    sk = _person_skeleton(seed=3)
    motion = walk(duration=2.0, fps=dh.FPS, seed=1)
    joints = fk(sk, motion.local_rot, motion.root_pos + [0.3, 0.0, -0.5])
    return _keypoints_from_joints(sk, joints), sk, joints


def _take_dict(person_keypoints: np.ndarray) -> dict[str, np.ndarray]:
    frames = person_keypoints.shape[0]
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (frames, 1))
    return {"pose_giver": person_keypoints.copy(), "pose_receiver": person_keypoints + [1.5, 0.0, 0.0],
            "pose_object": np.tile([0.5, -0.3, 1.26], (frames, 1)), "quat_object": quat}


def _write(path: Path, content: object) -> Path:
    path.write_bytes(pickle.dumps(content, protocol=4))
    return path


# --- Reading --------------------------------------------------------------------------------------


def test_good_file_reads(tmp_path, person):
    content = _take_dict(person[0])
    take = dh.read_take(_write(tmp_path / "motion_variation_7.pkl", content))
    assert (take.name, take.kind, take.index, take.fps) == ("motion_variation_7", "variation", 7, 30.0)
    np.testing.assert_array_equal(take.receiver, content["pose_receiver"])
    assert take.giver.shape == (person[0].shape[0], 34, 3) and take.object_quat.dtype == np.float64
    assert not take.giver.flags.writeable


class _Hostile:
    """Unpickling this calls ``call(argument)``."""

    def __init__(self, call, argument):
        self.call, self.argument = call, argument

    def __reduce__(self):
        return self.call, (self.argument,)


@pytest.mark.parametrize("call", [os.system, eval], ids=["os.system", "builtins.eval"])
def test_hostile_pickle_is_refused_and_nothing_runs(tmp_path, person, call):
    marker = tmp_path / "ran"
    command = f"touch {marker}" if call is os.system else f"open({str(marker)!r}, 'w')"
    content = _take_dict(person[0]) | {"pose_object": _Hostile(call, command)}
    path = _write(tmp_path / "motion_normal_1.pkl", content)
    with pytest.raises(dh.TakeFileError) as error:
        dh.read_take(path)
    message = str(error.value)
    assert message.startswith(f"{path}: refused pickle global") and "numpy arrays only" in message
    assert "\n" not in message and not marker.exists()


def _truncated(tmp_path, content):
    path = _write(tmp_path / "motion_normal_2.pkl", content)
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    return path


def _bad(key, value):
    return lambda content: content | {key: value(content[key])}


BAD_CONTENTS = {
    "wrong-shape": _bad("pose_giver", lambda a: a[:, :33]),
    "missing-key": lambda content: {k: v for k, v in content.items() if k != "quat_object"},
    "extra-key": lambda content: content | {"notes": np.zeros(3)},
    "nan": _bad("pose_receiver", lambda a: np.where(np.arange(34)[:, None] == 5, np.nan, a)),
    "frame-mismatch": _bad("pose_object", lambda a: a[:-1]),
    "one-frame": lambda content: {k: v[:1] for k, v in content.items()},
    "not-a-dict": lambda content: list(content.values()),
    "not-an-array": _bad("quat_object", lambda a: a.tolist()),
    "not-unit-quaternion": _bad("quat_object", lambda a: 2 * a),
}


@pytest.mark.parametrize("kind", [*BAD_CONTENTS, "truncated"])
def test_bad_files_are_refused_in_one_line(tmp_path, person, kind):
    content = _take_dict(person[0])
    if kind == "truncated":
        path = _truncated(tmp_path, content)
    else:
        path = _write(tmp_path / "motion_normal_2.pkl", BAD_CONTENTS[kind](content))
    with pytest.raises(dh.TakeFileError) as error:
        dh.read_take(path)
    message = str(error.value)
    assert message.startswith(f"{path}: ") and "\n" not in message and "expected" in message


@pytest.mark.parametrize("name", ["take_3.pkl", "motion_normal_x.pkl", "motion_normal_3.npy", "motion_other_1.pkl",
                                  "motion_normal_03.pkl"])
def test_bad_file_names_are_refused(tmp_path, person, name):
    path = _write(tmp_path / name, _take_dict(person[0]))
    with pytest.raises(dh.TakeFileError, match=r"motion_normal_N\.pkl or motion_variation_N\.pkl") as error:
        dh.read_take(path)
    assert str(error.value).startswith(str(path))


def test_missing_file_is_a_take_error(tmp_path):
    with pytest.raises(dh.TakeFileError, match="cannot read"):
        dh.read_take(tmp_path / "motion_normal_0.pkl")


# --- Splits ---------------------------------------------------------------------------------------


def test_splits_are_disjoint_and_cover_the_dataset():
    names = {split: set(files) for split, files in dh.SPLITS.items()}
    assert sum(map(len, names.values())) == len(set().union(*names.values())) == 1000
    normal = names["train"] | names["val"] | names["test"]
    assert normal == {f"motion_normal_{i}.pkl" for i in range(900)}
    assert names["variation"] == {f"motion_variation_{i}.pkl" for i in range(100)}
    assert dh.SPLITS["val"][0] == "motion_normal_720.pkl" and dh.SPLITS["test"][0] == "motion_normal_810.pkl"


def test_split_files_sorted_and_refusals(tmp_path):
    for name in dh.SPLITS["variation"]:
        (tmp_path / name).touch()
    paths = dh.split_files(tmp_path, "variation")
    assert [p.name for p in paths] == [f"motion_variation_{i}.pkl" for i in range(100)]
    with pytest.raises(dh.TakeFileError, match=r"split 'test' needs 90 files, found 0") as error:
        dh.split_files(tmp_path, "test")
    assert str(error.value).startswith(str(tmp_path))
    with pytest.raises(ValueError, match="unknown split 'dev'.*train, val, test, variation"):
        dh.split_files(tmp_path, "dev")


# --- Mapping and fit ------------------------------------------------------------------------------


def test_mapping_names_real_joints_and_no_shared_positions():
    sk = h36m_skeleton(22)
    assert set(dh.H36M_FROM_KEYPOINTS.values()) <= set(dh.KEYPOINTS) and len(dh.KEYPOINTS) == 34
    assert set(dh.MISSING_JOINTS) == {"Head_Site", "LeftToeBase_Site", "RightToeBase_Site"}
    # In the identity pose the two arms coincide (both point up); joints that coincide in a random pose share
    # their position in every pose (Spine on Hips, the clavicle roots on Neck, thumbs on hands): none is mapped twice.
    pose = fk(sk, expmap_to_matrix(np.random.default_rng(0).normal(0.0, 1.0, (sk.num_joints, 3))))
    mapped = pose[[sk.index(n) for n in dh.H36M_FROM_KEYPOINTS]]
    gaps = np.linalg.norm(mapped[:, None] - mapped[None], axis=-1) + np.eye(len(mapped))
    assert gaps.min() > 0.03
    shared = {sk.joint_names[j] for j in range(sk.num_joints)
              if np.linalg.norm(pose[:j] - pose[j], axis=-1).min(initial=1.0) < 1e-3}
    assert {"Spine", "LeftShoulder", "RightShoulder", "LeftHandThumb"} <= shared
    assert not shared & set(dh.H36M_FROM_KEYPOINTS)


def test_fit_recovers_a_synthetic_person(person):
    keypoints, truth_sk, truth_joints = person
    fit = dh.fit_person(keypoints)
    assert fit.residual_mm < 1.0 and fit.residual_p95_mm < 2.0
    assert fit.skeleton.name == "h36m" and fit.skeleton.predicted == truth_sk.predicted
    for name in ("LeftForeArm", "RightLeg", "Spine1", "L_Wrist_End", "LeftHandThumb_Site", "LeftUpLeg"):
        assert fit.bone_lengths[name] == pytest.approx(np.linalg.norm(truth_sk.offsets[truth_sk.index(name)]), abs=1e-3)
    fitted = [fit.skeleton.index(n) for n in fit.fitted_joints]
    np.testing.assert_allclose(fit.clip.positions()[:, fitted], truth_joints[:, fitted], atol=2e-3)
    assert fit.clip.fps == 30.0 and fit.clip.local_rot.shape == (keypoints.shape[0], 32, 3, 3)


def test_standing_legs_stand_on_the_floor_under_the_hips(person):
    fit = dh.fit_person(person[0], standing_legs=True)
    assert fit.residual_mm < 1.0 and not set(fit.fitted_joints) & {"LeftLeg", "RightFoot", "LeftToeBase"}
    assert fit.clip.meta["legs"] == "standing pose (the giver's legs are not tracked)"
    pos, sk = fit.clip.positions(), fit.skeleton
    for side in ("Left", "Right"):
        hip, knee, ankle = (pos[:, sk.index(f"{side}{n}")] for n in ("UpLeg", "Leg", "Foot"))
        toes = pos[:, [sk.index(f"{side}ToeBase"), sk.index(f"{side}ToeBase_Site")]]
        np.testing.assert_allclose(toes[..., 1], 0.0, atol=1e-9)  # the lowest foot joints on the floor
        np.testing.assert_allclose(ankle[:, 1], ANKLE_HEIGHT, atol=1e-9)
        np.testing.assert_allclose(ankle[:, [0, 2]], hip[:, [0, 2]], atol=1e-9)  # the ankle straight under the hip
        top = np.argmax(hip[:, 1])  # the leg is sized to hang straight and vertical at its highest hip
        np.testing.assert_allclose(knee[top, [0, 2]], hip[top, [0, 2]], atol=1e-6)


def test_take_clip_roles_and_contact(tmp_path, person):
    content = _take_dict(person[0])
    hand = dh.KEYPOINTS.index("handtip_right")
    content["pose_object"] = content["pose_receiver"][:, hand] + [0.5, 0.0, 0.0]
    content["pose_object"][40:] = content["pose_receiver"][40:, hand] + [0.15, 0.0, 0.0]
    take = dh.read_take(_write(tmp_path / "motion_normal_3.pkl", content))
    assert dh.contact_frame(take) == 40 and dh.contact_frame(take, distance=0.1) is None
    receiver = dh.take_clip(take, "receiver")
    assert receiver.clip.name == "motion_normal_3_receiver" and receiver.clip.events == {"contact": 40 / 30}
    assert dh.take_clip(take, "giver").clip.meta["legs"].startswith("standing pose")
    with pytest.raises(ValueError, match="unknown role 'robot'; expected one of giver, receiver"):
        dh.take_clip(take, "robot")


# --- Real takes -----------------------------------------------------------------------------------


@pytest.mark.skipif(not REAL_ROOT.is_dir(), reason=f"no dataset at {REAL_ROOT} (set DYNAMIC_HANDOVER_ROOT)")
def test_real_takes_fit():
    paths = dh.split_files(REAL_ROOT, "test")[:3]
    residuals = {"giver": [], "receiver": []}
    for path in paths:
        take = dh.read_take(path)
        for role in residuals:
            residuals[role].append(dh.take_clip(take, role).residual_mm)
        contact = dh.contact_frame(take)
        assert contact is None or 0.5 < contact / take.fps < take.duration
    assert all(np.mean(r) < 15.0 for r in residuals.values()), residuals


# --- In the testbed: a take's giver as the human of the handover -----------------------------------


@pytest.fixture(scope="module")
def giver_take(tmp_path_factory):
    """A take written in the dataset's format whose giver is the built-in reach (right hand offered) and whose
    receiver's right hand reaches the object at frame 45; in a folder of its own, as a --data-root."""
    from unimask.data.synthetic import make_clip

    reach = make_clip("reach_handover", seed=0, duration=5.0, hand="right")
    sk = reach.skeleton
    joints = fk(sk, reach.local_rot, reach.root_pos)
    content = _take_dict(_keypoints_from_joints(sk, joints))
    tip = dh.KEYPOINTS.index("handtip_right")
    content["pose_object"] = content["pose_giver"][:, tip] + [0.2, 0.0, 0.1]
    content["pose_receiver"][45:, tip] = content["pose_object"][45:] + [0.1, 0.0, 0.0]
    root = tmp_path_factory.mktemp("takes")
    _write(root / "motion_normal_810.pkl", content)
    return root


def _real_scenario(**motion):
    from sim.scenario import parse_scenario

    data = {"scenario": {"name": "real", "task": "handover"}, "motion": {"source": "dynamic_handover", **motion},
            "predictor": {"name": "oracle-now"}, "handover": {"timeout_s": 3.0, "object_offset_m": 0.15}}
    return parse_scenario(data, "real.toml")[0]


def test_a_takes_giver_is_the_handover_human_placed_before_the_robot(giver_take):
    from sim.runner import run_episodes
    from sim.scenario import HANDOVER_POINT_XY, build_task
    from sim.tasks.handover import OUTCOMES

    task = build_task(_real_scenario(split="test"), 0, giver_take)  # seed 0: the test split's first take, 810
    clip = task.clip
    assert clip.name == "motion_normal_810_giver" and clip.events == {"contact": 45 / 30}
    assert clip.num_frames == 46  # the giver's motion ends at the recorded contact and holds its pose
    task.replay.set_time(clip.duration + 1.0)
    hand_end = task.replay.joint_positions_world()[clip.skeleton.index("R_Wrist_End")]
    np.testing.assert_allclose(hand_end[:2], HANDOVER_POINT_XY, atol=1e-6)
    assert clip.meta["legs"].startswith("standing pose") and clip.meta["residual_mm"] < 5.0
    [records] = run_episodes([task])
    assert task.metrics()["outcome"] in OUTCOMES and len(records) > 0


def test_the_same_take_by_file_and_by_split(giver_take):
    from sim.scenario import make_motion

    by_split, by_file = (make_motion(_real_scenario(**motion), 0, giver_take)
                         for motion in ({"split": "test"}, {"file": "motion_normal_810.pkl"}))
    np.testing.assert_array_equal(by_split.local_rot, by_file.local_rot)


@pytest.mark.parametrize(("motion", "task", "message"), [
    ({"split": "test", "file": "motion_normal_810.pkl"}, "handover", "needs split .* or file .*, not both"),
    ({}, "handover", "needs split"),
    ({"split": "holdout"}, "handover", "split must be one of train, val, test, variation"),
    ({"split": "test", "up_axis": "z"}, "handover", "are for source 'bvh'"),
    ({"split": "test"}, "teleop", "runs in task 'handover' .* or 'handover_to_human' .*, not 'teleop'"),
])
def test_bad_real_handover_keys_are_refused_when_the_scenario_loads(motion, task, message):
    from sim.scenario import parse_scenario
    from unimask.config import ConfigError

    data = {"scenario": {"name": "real", "task": task}, "motion": {"source": "dynamic_handover", **motion}}
    with pytest.raises(ConfigError, match=message):
        parse_scenario(data, "real.toml")


def test_seeds_past_the_split_are_refused_before_any_work(tmp_path, giver_take, capsys):
    from sim.cli import main
    from sim.scenario import parse_scenario
    from unimask.config import ConfigError

    data = {"scenario": {"name": "real", "task": "handover", "seed": 90},
            "motion": {"source": "dynamic_handover", "split": "test"}}
    with pytest.raises(ConfigError, match=r"'scenario.seed' = 90 names takes past the end of split 'test', which has 90"):
        parse_scenario(data, "real.toml")
    scenario = tmp_path / "real.toml"
    scenario.write_text('[scenario]\nname = "real"\ntask = "handover"\nseed = 85\n[motion]\n'
                        'source = "dynamic_handover"\nsplit = "test"\n[sweep]\nseeds = 6\n')
    out = tmp_path / "run"
    assert main(["run", str(scenario), "--seed", "90", "--data-root", str(giver_take), "--out", str(out)]) == 2
    assert "--seed: seed 90 names takes past the end of split 'test'" in capsys.readouterr().err
    assert main(["sweep", str(scenario), "--data-root", str(giver_take), "--out", str(out)]) == 2
    assert "sweep: seeds 85..90 ('scenario.seed', 'sweep.seeds') names takes past the end of split 'test'" in \
        capsys.readouterr().err
    assert not out.exists()


def test_a_hostile_take_is_refused_in_one_line_before_the_run_folder(tmp_path, capsys):
    from sim.cli import main

    root = tmp_path / "takes"
    root.mkdir()
    _write(root / "motion_normal_810.pkl", _Hostile(os.system, "echo pwned > " + str(tmp_path / "pwned")))
    scenario = tmp_path / "real.toml"
    scenario.write_text('[scenario]\nname = "real"\ntask = "handover"\n[motion]\nsource = "dynamic_handover"\n'
                        'split = "test"\n')
    assert main(["run", str(scenario), "--data-root", str(root), "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "motion_normal_810.pkl" in err[0] and "refused" in err[0]
    assert not (tmp_path / "pwned").exists()


# --- Robot-to-human: a take's receiver walks in and takes the object --------------------------------


def _receiver_task(root, **handover):
    from sim.scenario import build_task, parse_scenario

    data = {"scenario": {"name": "to_human", "task": "handover_to_human"},
            "motion": {"source": "dynamic_handover", "split": "test"}, "predictor": {"name": "oracle"},
            "handover": {"object_offset_m": 0.15, **handover}}
    return build_task(parse_scenario(data, "to_human.toml")[0], 0, root)


def test_the_robot_holds_the_object_where_the_giver_held_it_first(giver_take):
    from sim.human import R_WORLD_FROM_SKEL
    from sim.scenario import RECEIVER_OBJECT_XY
    from sim.tasks.handover_to_human import HandoverToHumanTask

    task = _receiver_task(giver_take)
    assert isinstance(task, HandoverToHumanTask) and task.clip.name == "motion_normal_810_receiver"
    assert task.clip.num_frames == 125  # the receiver's whole take (the 5 s reach at 25 fps, written as 30 Hz)
    task.perceive()
    np.testing.assert_allclose(task.object_true, task.data.site(task.robot.ee_site).xpos, atol=2e-3)
    turn = np.diag([-1.0, -1.0, 1.0])  # the take turned by 180 deg: the receiver walks in from -x
    start = task.replay.position_world + turn @ R_WORLD_FROM_SKEL @ np.asarray(task.clip.meta["object_start"])
    np.testing.assert_allclose(start[:2], RECEIVER_OBJECT_XY, atol=1e-9)


def test_the_hand_on_the_object_takes_it_and_success_follows_without_contact(giver_take, monkeypatch):
    task = _receiver_task(giver_take, after_take_s=0.2)
    monkeypatch.setattr(task, "object_point", lambda joints, index: task.data.xpos[task._object_body].copy())
    while not task.done:  # the receiving hand's holding point is wherever the object is: taken at once
        task.step()
    assert task.outcome == "success" and task.take_time == pytest.approx(task.dt)
    assert task.metrics()["time_to_transfer_s"] == pytest.approx(task.dt)


def test_a_hand_that_passes_where_the_object_is_not_is_missed(giver_take, monkeypatch):
    task = _receiver_task(giver_take)
    far = np.array([5.0, 5.0, 1.0])
    monkeypatch.setattr(task, "object_point", lambda joints, index: far)
    while not task.done:
        task.step()
    metrics = task.metrics()
    assert metrics["outcome"] == "missed" and metrics["time_to_transfer_s"] is None
    assert metrics["time_to_transfer_restricted_s"] == pytest.approx(task.clip.duration, abs=task.dt)
    assert metrics["miss_distance_m"] > 3.0


def test_the_receiving_hand_may_touch_the_gripper_nothing_else_may(giver_take):
    task = _receiver_task(giver_take)
    assert task._is_hand_on_gripper(("human/right_arm/R_Wrist_End", "left_finger_pad"))
    assert not task._is_hand_on_gripper(("human/right_arm/RightForeArm", "left_finger_pad"))
    assert not task._is_hand_on_gripper(("human/right_arm/R_Wrist_End", "link4_c"))


def test_the_robot_to_human_task_needs_recorded_receivers():
    from sim.scenario import parse_scenario
    from unimask.config import ConfigError

    with pytest.raises(ConfigError, match="'handover_to_human' needs 'motion.source' = 'dynamic_handover'"):
        parse_scenario({"scenario": {"name": "x", "task": "handover_to_human"}}, "x.toml")


def test_a_robot_to_human_sweep_summarises_transfers_and_misses(giver_take, tmp_path):
    import csv

    from sim.cli import main

    scenario = tmp_path / "to_human.toml"
    scenario.write_text('[scenario]\nname = "to_human"\ntask = "handover_to_human"\n[motion]\n'
                        'source = "dynamic_handover"\nsplit = "test"\n[handover]\ntimeout_s = 2.0\n'
                        '[sweep]\nseeds = 1\ngrid = { "predictor.name" = ["oracle", "zero-velocity"] }\n')
    out = tmp_path / "sweep"
    assert main(["sweep", str(scenario), "--data-root", str(giver_take), "--out", str(out)]) == 0
    rows = list(csv.DictReader((out / "summary.csv").open()))
    assert [r["predictor.name"] for r in rows] == ["oracle", "zero-velocity"]
    for row in rows:
        assert float(row["success_rate"]) + float(row["failure_rate.missed"]) + float(row["failure_rate.contact"]) == 1
        assert float(row["time_to_transfer_rmst_s"]) <= 2.0 and "time_to_transfer_restricted_s_mean" in row

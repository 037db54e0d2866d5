"""LaFAN1: windows, the benchmark's metrics and baselines on hand-computed cases, the model's read-out, the
CLI and a training smoke run, all on small generated BVH files; the real-data checks skip without the data."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from unimask.cli import main
from unimask.data import lafan1 as L
from unimask.lafan1_metrics import interpolation, l2p, l2q, npss, truth, zero_velocity
from unimask.lafan1_model import InbetweenPredictor, features_to_pose, load_inbetween, window_features
from unimask.model import UniMaskM
from unimask.rotations import quat_to_matrix
from unimask.skeleton import Skeleton

LAFAN1_ROOT = Path("~/datasets/lafan1").expanduser()
HEADER = """HIERARCHY
ROOT Hips
{
\tOFFSET 0 90 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
\tJOINT Spine
\t{
\t\tOFFSET 0 50 0
\t\tCHANNELS 3 Zrotation Yrotation Xrotation
\t\tJOINT Head
\t\t{
\t\t\tOFFSET 0 60 0
\t\t\tCHANNELS 3 Zrotation Yrotation Xrotation
\t\t\tEnd Site
\t\t\t{
\t\t\t\tOFFSET 0 20 0
\t\t\t}
\t\t}
\t}
}
MOTION
"""


def write_take(path: Path, frames: int = 200, phase: float = 0.0) -> Path:
    """A 3-joint take [cm, deg]: the root walks and turns (its Y axis forward); the spine twists through ±180° (a quaternion
    sign flip for a w ≥ 0 convention); the head nods."""
    t = np.arange(frames)
    root = np.stack([20 * np.sin(0.02 * t + phase), 90 + 2 * np.sin(0.3 * t), 3.0 * t], 1)
    rot = np.zeros((frames, 3, 3))  # (T, joint, [Z, Y, X])
    rot[:, 0, 1] = 40 * np.sin(0.05 * t + phase)
    rot[:, 0, 2] = 90.0  # the hips' local Y points forward, as in LaFAN1 (the benchmark's facing axis)
    rot[:, 1, 1] = (2.5 * t) % 360 - 180
    rot[:, 2, 2] = 20 * np.sin(0.2 * t)
    rows = np.concatenate([root, rot.reshape(frames, -1)], 1)
    body = "\n".join(" ".join(f"{v:.6f}" for v in row) for row in rows)
    path.write_text(HEADER + f"Frames: {frames}\nFrame Time: 0.033333\n{body}\n")
    return path


@pytest.fixture
def lafan_folder(tmp_path: Path) -> Path:
    """Two training takes and one test take under their LaFAN1 names (the other 74 are missing)."""
    write_take(tmp_path / "ground1_subject1.bvh", 220, 0.3)
    write_take(tmp_path / "walk4_subject1.bvh", 180, 1.1)
    write_take(tmp_path / "ground1_subject5.bvh", 200, 2.0)
    return tmp_path


def test_window_starts_follow_the_benchmarks_strict_rule():
    assert L.window_starts(105, 65, 40).tolist() == [0]  # 40 + 65 = 105 is not below 105
    assert L.window_starts(106, 65, 40).tolist() == [0, 40]
    assert L.window_starts(65, 65, 40).tolist() == []
    assert L.window_starts(71, 50, 20).tolist() == [0, 20]


def test_take_drops_end_sites_and_keeps_quaternion_signs_continuous(tmp_path):
    take = L.read_take(write_take(tmp_path / "a_subject1.bvh"))
    assert take.skeleton.joint_names == ("Hips", "Spine", "Head") and take.skeleton.parents == (-1, 0, 1)
    dots = np.sum(take.local_quat[1:] * take.local_quat[:-1], -1)
    assert dots.min() > 0.9  # the spine's twist through 180° would flip a w ≥ 0 quaternion
    assert np.allclose(take.root_pos[:, 1], 0.9 + 0.02 * np.sin(0.3 * np.arange(200)), atol=1e-6)  # cm → m


def test_windows_are_centred_turned_and_rigidly_moved(tmp_path):
    take = L.read_take(write_take(tmp_path / "a_subject1.bvh"))
    w = L.make_windows([take], 65, 40)
    assert len(w) == 4 and w.counts == (("a_subject1", 4),)
    assert np.allclose(w.root_pos[:, :, [0, 2]].mean(1), 0.0, atol=1e-9)
    forward = quat_to_matrix(w.global_quat[:, L.N_PAST - 1, 0])[..., :, 1]
    assert np.allclose(forward[:, 2], 0.0, atol=1e-9) and (forward[:, 0] > 0).all()
    _, raw_pos = L.global_pose(take.skeleton, take.local_quat[40:105], take.root_pos[40:105])
    dist = lambda p: np.linalg.norm(p[:, :, None] - p[:, None, :], axis=-1)  # noqa: E731
    assert np.allclose(dist(w.global_pos[1]), dist(raw_pos), atol=1e-9)  # the same poses, moved
    assert np.allclose(np.diff(w.global_pos[1, :, :, 1], axis=0), np.diff(raw_pos[:, :, 1], axis=0))  # heights kept


def test_missing_takes_are_named_and_an_empty_folder_is_an_error(lafan_folder, tmp_path):
    with pytest.warns(UserWarning, match=r"12 of the 13 LaFAN1 takes of subject5 are missing: aiming2_subject5"):
        takes = L.load_takes(lafan_folder, L.TEST_SUBJECTS)
    assert [t.name for t in takes] == ["ground1_subject5"]
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.warns(UserWarning), pytest.raises(FileNotFoundError, match="none of the LaFAN1 takes"):
        L.load_takes(empty, L.TEST_SUBJECTS)


def test_l2q_counts_quaternion_signs():
    true = np.zeros((1, 2, 1, 4))
    true[..., 0] = 1.0
    pred = true.copy()
    pred[0, 1, 0] = -pred[0, 1, 0]  # the same rotation with the other sign: the benchmark counts it
    assert l2q(pred, true) == pytest.approx(1.0)  # frames: 0 and sqrt(2²) = 2
    assert l2q(true, true) == 0.0


def test_l2p_normalises_per_coordinate():
    true = np.zeros((1, 1, 1, 3))
    assert l2p(true + 1.0, true, np.zeros(3), np.full(3, 2.0)) == pytest.approx(np.sqrt(3 * 0.25))


def test_npss_hand_computed():
    true = np.array([[1.0, 1.0], [2.0, 2.0]])[:, :, None]  # powers (real part of the FFT squared): [4, 0], [16, 0]
    pred = np.array([[0.0, 1.0], [2.0, -2.0]])[:, :, None]  # [1, 1] → EMD 0.5; [0, 16] → EMD 1
    assert npss(pred, true) == pytest.approx((0.5 * 4 + 1.0 * 16) / 20)
    assert npss(true, true) == 0.0


def _two_joint_windows() -> L.Windows:
    """One window of 20 frames: the root moves along x, the child turns about y by 0° then 90° at frame 11."""
    sk = Skeleton("two", ("Hips", "Spine"), (-1, 0), np.array([[0, 0, 0], [0, 0.5, 0]]))
    quat = np.zeros((1, 20, 2, 4))
    quat[..., 0] = 1.0
    quat[0, 11:, 1] = [np.cos(np.pi / 4), 0, np.sin(np.pi / 4), 0]
    root = np.zeros((1, 20, 3))
    root[0, :, 0] = np.arange(20) ** 2 / 10.0
    gq, gp = L.global_pose(sk, quat, root)
    return L.Windows(quat, root, gq, gp, sk, ())


def test_baselines_hold_and_interpolate_between_the_last_past_frame_and_the_keyframe():
    w = _two_joint_windows()
    zv = zero_velocity(w, 1)
    assert np.allclose(zv.global_pos[0, 0], w.global_pos[0, 9])
    inter = interpolation(w, 1)  # keyframe at 11: frame 10 is halfway
    assert np.allclose(inter.global_pos[0, 0, 0], [(8.1 + 12.1) / 2, 0, 0])
    assert np.allclose(inter.global_quat[0, 0, 1], [np.cos(np.pi / 8), 0, np.sin(np.pi / 8), 0])
    assert truth(w, 1).global_pos.shape == (1, 1, 2, 3)


def test_features_give_back_the_pose_by_forward_kinematics():
    w = _two_joint_windows()
    rot, pos = features_to_pose(torch.from_numpy(window_features(w.global_quat, w.global_pos)).double(), w.skeleton)
    assert torch.allclose(pos, torch.from_numpy(w.global_pos), atol=1e-6)
    assert torch.allclose(rot, torch.from_numpy(quat_to_matrix(w.global_quat)), atol=1e-6)


def test_predictor_reads_no_hidden_entry_and_keeps_signs(tmp_path):
    take = L.read_take(write_take(tmp_path / "a_subject5.bvh"))
    w = L.make_windows([take], 65, 40)
    cfg = __import__("unimask.config", fromlist=["preset"]).preset(
        "tiny", use_dct=False, use_temporal_mlp=False, channels=9, window=56)
    predictor = InbetweenPredictor(UniMaskM(cfg, take.skeleton))
    x, visible = predictor.inputs(w, 15)
    assert torch.isnan(x[~visible]).all() and not torch.isnan(x[visible]).any()
    out = predictor(w, 15)  # NaN at every hidden entry, yet a finite output
    assert out.global_pos.shape == (len(w), 15, 3, 3) and np.isfinite(out.global_pos).all()
    assert (np.sum(out.global_quat[:, 0] * w.global_quat[:, L.N_PAST - 1], -1) > 0).all()
    with pytest.raises(ValueError, match="needs 57 frames"):
        predictor(w, 46)


def test_cli_scores_the_baselines_on_generated_takes(lafan_folder, tmp_path, capsys):
    out = tmp_path / "table.json"
    argv = ["eval", "--dataset", "lafan1", "--root", str(lafan_folder), "--task", "inbetween",
            "--transition", "5,15,30,45", "--json", str(out)]
    with pytest.warns(UserWarning):
        assert main(argv) == 0
    result = json.loads(out.read_text())
    assert set(result["rows"]) == {"zero-velocity", "interpolation"}
    assert result["test_takes"] == [["ground1_subject5", 4]] and result["windows"] == 4
    for row in result["rows"].values():
        assert set(row) == {"L2Q", "L2P", "NPSS"} and all(len(v) == 4 for v in row.values())
    assert all(i < z for i, z in zip(result["rows"]["interpolation"]["L2P"], result["rows"]["zero-velocity"]["L2P"]))


@pytest.mark.parametrize("argv, message", [
    (["--task", "inbetween"], "needs --root DIR"),
    (["--task", "inbetween", "--root", "/nonexistent/lafan1"], "/nonexistent/lafan1: no such folder"),
    (["--task", "inbetween", "--root", ".", "--transition", "5,x"], "expected whole numbers of frames"),
])
def test_cli_bad_input_is_one_line_and_status_2(argv, message, capsys):
    try:
        status = main(["eval", "--dataset", "lafan1", *argv])
    except SystemExit as exc:  # argparse's own errors exit directly
        status = exc.code
    assert status == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_cli_rejects_too_long_transitions_naming_the_option(lafan_folder, capsys):
    assert main(["eval", "--dataset", "lafan1", "--root", str(lafan_folder), "--task", "inbetween",
                 "--transition", "60"]) == 2
    assert "--transition 60: expected lengths from 1 to 54 frames" in capsys.readouterr().err


def test_training_smoke_run_writes_a_self_describing_checkpoint(lafan_folder, tmp_path):
    from unimask.train import load_train_config, train

    text = (Path(__file__).parents[1] / "configs" / "lafan1-inbetween.toml").read_text()
    config = tmp_path / "tiny.toml"
    config.write_text(text.replace("steps = 5500", "steps = 2").replace("batch_size = 32", "batch_size = 4")
                      .replace("dim = 128", "dim = 32"))
    cfg = load_train_config(config)
    import dataclasses

    cfg = dataclasses.replace(cfg, out=str(tmp_path / "run"), data=dataclasses.replace(cfg.data, root=str(lafan_folder)))
    with pytest.warns(UserWarning, match="missing"):
        summary = train(cfg, progress=False, command="unimask train configs/lafan1-inbetween.toml")
    state = torch.load(tmp_path / "run" / "final.pt", weights_only=True)
    for key in ("model_config", "train_config_toml", "skeleton", "frame", "fps", "t_obs", "t_pred", "data",
                "train_command", "code_version", "hardware"):
        assert key in state, key
    assert state["fps"] == 30.0 and state["task"] == "lafan1-inbetween" and "optimizer" not in state
    assert state["data"]["train_takes"] == [["ground1_subject1", 220], ["walk4_subject1", 180]]
    assert np.isfinite(summary["best_val_mean_mm"])
    first = load_inbetween(tmp_path / "run" / "final.pt")
    assert first.window == 56
    tuned = dataclasses.replace(cfg, out=str(tmp_path / "ft"), init=str(tmp_path / "run" / "final.pt"), seed=1)
    with pytest.warns(UserWarning, match="missing"):
        train(tuned, progress=False, until=1)  # fine-tuning starts from the run's weights and normalisation
    assert torch.equal(load_inbetween(tmp_path / "ft" / "final.pt").model.data_std, first.model.data_std)


def test_resume_falls_back_to_the_published_best_weights_when_the_local_state_is_gone(lafan_folder, tmp_path):
    """A fresh clone has the committed best weights (``publish``) and no runs/ folder: --resume picks up at the
    step they were saved, with their history, instead of starting over."""
    import dataclasses

    from unimask.train import load_train_config, train

    text = (Path(__file__).parents[1] / "configs" / "lafan1-inbetween.toml").read_text()
    config = tmp_path / "tiny.toml"
    config.write_text(text.replace("steps = 5500", "steps = 4").replace("batch_size = 32", "batch_size = 4")
                      .replace("dim = 128", "dim = 32").replace("val_every = 500", "val_every = 2"))
    cfg = load_train_config(config)
    cfg = dataclasses.replace(cfg, out=str(tmp_path / "run"), publish=str(tmp_path / "committed" / "best.pt"),
                              data=dataclasses.replace(cfg.data, root=str(lafan_folder)))
    with pytest.warns(UserWarning, match="missing"):
        train(cfg, progress=False, until=2)
    published = torch.load(cfg.publish, weights_only=True)
    assert published["step"] == 2 and "optimizer" not in published and published["best_val"] > 0
    (tmp_path / "run" / "last.pt").unlink()  # the machine was lost; the commit survives
    with pytest.warns(UserWarning, match="missing"):
        summary = train(cfg, progress=False, resume=True)
    assert summary["history"]["val_step"] == [2, 4]  # resumed at step 2, not from 0
    assert torch.load(tmp_path / "run" / "last.pt", weights_only=True)["step"] == 4


def test_resume_from_the_command_line_takes_the_committed_weights_on_a_fresh_machine(lafan_folder, tmp_path, capsys):
    """``unimask train CONFIG --resume`` as docs/results.md runs it: with no OUT/last.pt it starts from the
    committed ``publish`` file; with neither it refuses in one line, naming both."""
    from unimask.cli import main

    text = (Path(__file__).parents[1] / "configs" / "lafan1-inbetween.toml").read_text()
    config = tmp_path / "tiny.toml"
    config.write_text(text.replace("steps = 5500", "steps = 4").replace("batch_size = 32", "batch_size = 4")
                      .replace("dim = 128", "dim = 32").replace("val_every = 500", "val_every = 2")
                      .replace('name = "lafan1-inbetween"', f'name = "tiny"\npublish = "{tmp_path.as_posix()}/committed.pt"'))
    run = ["train", str(config), "--root", str(lafan_folder), "--out", str(tmp_path / "run"), "--resume"]
    assert main(run) == 2
    err = capsys.readouterr().err
    assert "last.pt does not exist, nor do its committed best weights" in err and "Traceback" not in err
    with pytest.warns(UserWarning, match="missing"):
        assert main(run[:-1] + ["--steps", "2"]) == 0
    (tmp_path / "run" / "last.pt").unlink()
    with pytest.warns(UserWarning, match="missing"):
        assert main(run) == 0
    assert "resuming from the published best weights" in capsys.readouterr().out
    assert torch.load(tmp_path / "run" / "last.pt", weights_only=True)["step"] == 4


@pytest.mark.skipif(not LAFAN1_ROOT.is_dir(), reason=f"{LAFAN1_ROOT} (LaFAN1 BVH files) is absent")
def test_real_test_takes_give_the_documented_windows():
    with pytest.warns(UserWarning, match="missing"):
        takes = L.load_takes(LAFAN1_ROOT, L.TEST_SUBJECTS)
    w = L.make_windows(takes, 65, 40)
    assert w.global_pos.shape[2] == 22
    expected = {"fallAndGetUp1_subject5": 125, "ground1_subject5": 117, "obstacles1_subject5": 134}  # DATA.md's three
    assert {name: count for name, count in w.counts if name in expected} == expected


def test_an_inbetweening_window_scores_its_transition_only():
    from unimask.lafan1_train import scored_entries
    from unimask.masks import TASKS, forecast_mask, inbetween_mask

    visible = torch.cat([inbetween_mask(1, 10, 5, 2, window=30), forecast_mask(1, 10, 20, 2)])
    task = torch.tensor([TASKS.index("inbetween"), TASKS.index("forecast")])
    scored = scored_entries(visible, task)
    assert scored[0, :, 0].nonzero().flatten().tolist() == list(range(10, 15))  # not the 14 frames after frame 15
    assert scored[1, :, 0].nonzero().flatten().tolist() == list(range(10, 30))


SHIPPED_LAFAN1 = Path(__file__).resolve().parents[1] / "assets" / "checkpoints" / "lafan1-inbetween.pt"


def test_the_shipped_lafan1_checkpoint_describes_itself_and_fills_a_transition():
    """assets/checkpoints/lafan1-inbetween.pt: small, self-describing (config, data, licence, command), on
    LaFAN1's 22 joints, and it fills a 30-frame transition of a window on its own skeleton with a finite,
    sign-continuous pose (a slow walk: every joint gently turning, the root moving forward)."""
    assert SHIPPED_LAFAN1.stat().st_size < 20e6
    predictor = load_inbetween("lafan1-inbetween")
    meta = predictor.meta
    assert predictor.skeleton.num_joints == 22 and predictor.window == 56
    assert meta["data"]["dataset"] == "lafan1" and "CC BY-NC-ND" in meta["data"]["licence"]
    assert "unimask train configs/lafan1-inbetween-ft.toml" in meta["train_command"]
    frames, joints = 65, predictor.skeleton.num_joints
    t = np.linspace(0.0, 1.0, frames)[None, :, None]
    angle = 0.2 * np.sin(2 * np.pi * t + np.arange(joints)[None, None, :])  # (1, T, J) [rad] about the x axis
    local = np.concatenate([np.cos(angle / 2)[..., None], np.sin(angle / 2)[..., None],
                            np.zeros((1, frames, joints, 2))], -1)
    root = np.stack([np.zeros(frames), np.full(frames, 0.9), 1.2 * np.linspace(0, 65 / 30, frames)], -1)[None]
    windows = L.prepare_windows(local, root, predictor.skeleton)
    out = predictor(windows, 30)
    assert out.global_pos.shape == (1, 30, joints, 3) and np.isfinite(out.global_pos).all()
    assert (np.sum(out.global_quat[:, 1:] * out.global_quat[:, :-1], -1) > 0).all()  # no sign flips


def test_the_lafan1_checkpoint_on_another_dataset_says_how_to_score_it(capsys):
    assert main(["eval", "--checkpoint", "lafan1-inbetween"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "skeleton is lafan1-22" in err
    assert "it is a LaFAN1 inbetweening model: unimask eval --dataset lafan1" in err

"""Scenarios: strict validation with clear errors, byte-identical metrics per seed, outputs, resumable sweeps."""

import json
import re
from pathlib import Path

import numpy as np
import pytest

from sim.cli import main
from sim.scenario import load_scenario, parse_scenario
from sim.sweep import run_sweep
from sim.sweep_report import cell_name
from unimask.config import ConfigError

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
BASE = {"scenario": {"name": "t", "task": "handover"}, "perception": {"line_of_sight": False}}


@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("*.toml")), ids=lambda p: p.name)
def test_shipped_scenarios_validate(path, skip_without_robot_file):
    skip_without_robot_file(path)
    scenario, _ = load_scenario(path)
    assert scenario.name == path.stem


@pytest.mark.parametrize("data, message", [
    ({**BASE, "perception": {"burst": 0.3}}, "unknown key 'perception.burst'.*allowed keys: line_of_sight"),
    ({**BASE, "perception": {"burst_p": "high"}}, "'perception.burst_p' must be float"),
    ({**BASE, "perception": {"burst_p": 1.5}}, "burst_p must be in 0.0 .. 0.95"),
    ({"scenario": {"name": "t", "task": "juggle"}}, "'scenario.task' must be one of 'handover', 'handover_to_human', 'teleop'"),
    ({**BASE, "predictor": {"name": "clairvoyant"}}, "unknown predictor 'clairvoyant'; expected one of zero-velocity, constant-velocity, lsq-velocity, kalman, oracle, oracle-now"),
    ({**BASE, "motion": {"name": "dance"}}, "not a built-in motion"),
    ({**BASE, "sweep": {"grid": {"perception.nope": [1]}}}, "is not a scenario key"),
    ({"scenario": {"task": "handover"}}, "missing required key 'scenario.name'"),
    ({**BASE, "motion": {"smooth_hz": 4.0}}, "smooth_hz .* with a recorded source"),
    ({**BASE, "motion": {"source": "h36m", "file": "S5/walking_1.txt", "smooth_hz": 13.0}}, "0.5 .. 12.5"),
    ({**BASE, "motion": {"source": "cmu", "file": "test/walking/walking_1.txt"}}, "'cmu' runs in teleop only"),
    ({**BASE, "motion": {"source": "cmu"}}, "source 'cmu' needs file = '<split>/<action>/<action>_<n>.txt'"),
    ({**BASE, "perception": {"camera": [{"pos": [1, 1, 1]}]}}, "a fixed camera needs target"),
    ({**BASE, "perception": {"camera": [{"pos": [1, 1, 1], "target": [0, 0, 1], "fov_deg": [200, 10]}]}},
     r"perception.camera\[0\].*fov_deg must be"),
    ({**BASE, "perception": {"camera": [{"name": "front", "pos": [1, 1, 1], "target": [0, 0, 1]}],
                             "use_cameras": "wrist"}}, "use_cameras names 'wrist'.*names: front"),
    ({**BASE, "perception": {"line_of_sight": False, "noise_per_m": 0.01}}, "noise_per_m needs a camera"),
])
def test_bad_scenarios_name_file_key_and_allowed_values(data, message):
    with pytest.raises(ConfigError, match=message) as info:
        parse_scenario(data, "bad.toml")
    assert str(info.value).startswith("bad.toml")


def test_cli_errors_exit_2_without_traceback(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('[scenario]\nname = "x"\ntask = "handover"\n[handover]\ntimeout = 3\n')
    assert main(["run", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and "handover.timeout" in err and "Traceback" not in err
    assert main(["run", str(tmp_path / "missing.toml")]) == 2
    assert "no such scenario file" in capsys.readouterr().err
    assert main(["run", str(SCENARIOS / "teleop_h36m.toml"), "--out", str(tmp_path / "h")]) == 2
    assert "--data-root" in capsys.readouterr().err


def test_run_writes_outputs_and_same_seed_gives_identical_metrics(tmp_path):
    args = ["run", str(SCENARIOS / "handover.toml"), "--seed", "3", "--set", "handover.timeout_s=4.0"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    assert main([*args, "--out", str(tmp_path / "b")]) == 0
    a, b = (tmp_path / d / "metrics.json" for d in "ab")
    assert a.read_bytes() == b.read_bytes()
    metrics = json.loads(a.read_text())
    assert metrics["seed"] == 3 and metrics["scenario"] == "handover" and "mujoco" in metrics["versions"]
    assert metrics["outcome"] in ("success", "contact", "drop", "timeout")
    header, *rows = (tmp_path / "a" / "steps.csv").read_text().splitlines()
    assert len(rows) == metrics["steps"] and "mask" in header and "RightHand_x" in header and "ee_x" in header
    for name in ("error_over_time.png", "error_vs_horizon.png", "handover.png", "timing.json"):
        assert (tmp_path / "a" / name).stat().st_size > 0
    # The pictures' per-step columns agree with the episode's metrics.
    import csv

    steps = list(csv.DictReader((tmp_path / "a" / "steps.csv").open()))
    separation = [float(r["separation_m"]) for r in steps]
    assert min(separation) == pytest.approx(metrics["min_robot_human_distance_m"], abs=1e-5)
    assert set(metrics["forecast_held_mm"]) == set(metrics["forecast_mm"])



def test_the_no_forecast_baseline_is_zero_velocitys_own_forecast(tmp_path):
    out = tmp_path / "z"
    assert main(["run", str(SCENARIOS / "handover.toml"), "--set", "predictor.name=zero-velocity",
                 "--set", "handover.timeout_s=2.0", "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["forecast_held_mm"] == metrics["forecast_mm"]  # holding the pose is exactly its forecast


def test_teleop_steps_have_per_limb_errors_that_match_the_metrics(tmp_path):
    import csv

    out = tmp_path / "t"
    assert main(["run", str(SCENARIOS / "teleop_latency.toml"), "--out", str(out), "--set", "teleop.duration_s=2.0"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    steps = [r for r in csv.DictReader((out / "steps.csv").open()) if float(r["t"]) >= metrics["warmup_s"] - 1e-9]
    for limb, scored in metrics["tracking_error_per_limb"].items():
        per_step = np.mean([float(r[f"error_{limb}_m"]) for r in steps])
        assert per_step == pytest.approx(scored["mean_m"], abs=2e-6), limb


def test_teleop_run_and_video(tmp_path, offscreen_gl):
    out = tmp_path / "t"
    args = ["run", str(SCENARIOS / "teleop_latency.toml"), "--out", str(out), "--set", "teleop.duration_s=1.0",
            "--video"]
    assert main(args) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["steps"] == 25 and metrics["tracking_error_mean_m"] > 0
    assert (out / "video.mp4").stat().st_size > 1000


def test_video_shows_what_each_camera_sees(tmp_path, offscreen_gl):
    """With cameras, every video frame has the overview and one view per camera side by side."""
    import imageio.v2 as imageio

    out = tmp_path / "c"
    args = ["run", str(SCENARIOS / "tracker_realistic.toml"), "--out", str(out), "--set", "handover.timeout_s=0.4",
            "--set", 'perception.use_cameras="tripod+wrist"', "--video"]
    assert main(args) == 0
    frame = imageio.get_reader(out / "video.mp4").get_data(5)
    assert frame.shape[:2] == (480, 3 * 640)
    assert frame[:, 640:1280].std() > 5  # the tripod's view is not blank
    assert frame[:24, 300:640].mean() > 80  # a sky above the floor, not a black band
    caption = frame[6:42, 8:150]
    assert (caption > 220).any() and (caption < 50).any()  # white text on the dark overlay box

def test_sweep_runs_cells_resumes_and_aggregates(tmp_path):
    scenario = {"scenario": {"name": "s", "task": "teleop"}, "perception": {"line_of_sight": False},
                "predictor": {"name": "zero-velocity"}, "teleop": {"duration_s": 0.6},
                "motion": {"name": "walk", "duration_s": 2.0},
                "sweep": {"seeds": 2, "grid": {"perception.burst_p": [0.0, 0.3]}}}
    ran = []
    summary = run_sweep(scenario, "s.toml", tmp_path, workers=1, on_cell=ran.append)
    from sim.sweep_report import compare_sweep

    paired = compare_sweep(tmp_path, "zero-velocity")["metrics"]  # a teleop sweep: no success column
    assert "success" not in paired and paired["tracking_error_mean_m"] == {}  # one predictor: nothing to pair
    assert len(ran) == 4 and len(summary) == 2 and {r["n"] for r in summary} == {2}
    assert (tmp_path / "episodes.csv").read_text().count("\n") == 5 and (tmp_path / "sweep.png").is_file()
    for row in summary:  # every metric with its interval
        assert row["tracking_error_mean_m_ci95_low"] <= row["tracking_error_mean_m_mean"] \
            <= row["tracking_error_mean_m_ci95_high"]
    (tmp_path / "cells" / cell_name({"perception.burst_p": 0.3}, 1) / "metrics.json").unlink()  # as after a kill
    ran.clear()
    run_sweep(scenario, "s.toml", tmp_path, workers=1, on_cell=ran.append)
    assert ran == [str(tmp_path / "cells" / cell_name({"perception.burst_p": 0.3}, 1))]


def test_sweep_in_parallel_processes_matches_serial(tmp_path):
    scenario = {"scenario": {"name": "p", "task": "teleop"}, "perception": {"line_of_sight": False},
                "predictor": {"name": "constant-velocity"}, "teleop": {"duration_s": 0.4},
                "motion": {"name": "walk", "duration_s": 2.0}, "sweep": {"seeds": 2}}
    serial = run_sweep(scenario, "p.toml", tmp_path / "a", workers=1)
    parallel = run_sweep(scenario, "p.toml", tmp_path / "b", workers=2)
    assert serial == parallel


def test_batched_sweep_calls_the_model_once_per_step_and_equals_single_runs(tmp_path, monkeypatch):
    """--batch 3: three seeds stepped together, one batched model call per control step; every episode's
    metrics those of its single run up to the batched arithmetic's rounding."""
    from sim.tasks.perceiver import StreamingPredictor

    scenario = {"scenario": {"name": "b", "task": "teleop"}, "perception": {"line_of_sight": False},
                "predictor": {"name": "h36m-world-fast"}, "teleop": {"duration_s": 0.6},
                "motion": {"name": "walk", "duration_s": 2.0}, "sweep": {"seeds": 3}}
    single = run_sweep(scenario, "b.toml", tmp_path / "single", workers=1)
    batch_sizes = []
    predict_many = StreamingPredictor.predict_many

    def counted(streams):
        batch_sizes.append(len(streams))
        return predict_many(streams)

    monkeypatch.setattr(StreamingPredictor, "predict_many", staticmethod(counted))
    batched = run_sweep(scenario, "b.toml", tmp_path / "batched", workers=1, batch=3)
    assert batch_sizes and set(batch_sizes) == {3}  # every step: one call for the three episodes
    assert len(batch_sizes) == 15  # 0.6 s at 25 Hz
    for seed in range(3):
        got, want = (json.loads((tmp_path / run / "cells" / cell_name({}, seed) / "metrics.json").read_text())
                     for run in ("batched", "single"))
        assert got.keys() == want.keys()
        for key in ("tracking_error_mean_m", "reconstruction_mm"):
            assert got[key] == pytest.approx(want[key], rel=1e-4, abs=1e-6)
    assert [r["n"] for r in batched] == [r["n"] for r in single] == [3]
    with pytest.raises(ValueError, match="batch must be >= 1"):
        run_sweep(scenario, "b.toml", tmp_path / "bad", batch=0)


def test_ray_backend(tmp_path):
    pytest.importorskip("ray", reason="Ray is optional: pip install 'unimask-sim[ray]'")
    scenario = {"scenario": {"name": "r", "task": "teleop"}, "perception": {"line_of_sight": False},
                "predictor": {"name": "zero-velocity"}, "teleop": {"duration_s": 0.4},
                "motion": {"name": "walk", "duration_s": 2.0}, "sweep": {"seeds": 2}}
    assert run_sweep(scenario, "r.toml", tmp_path, workers=2, backend="ray") == \
        run_sweep(scenario, "r.toml", tmp_path / "serial", workers=1)


def _handover_sweep(tmp_path, predictors, seeds=3):
    scenario = {"scenario": {"name": "h", "task": "handover"}, "perception": {"line_of_sight": False},
                "motion": {"name": "reach_handover", "duration_s": 6.0},
                "handover": {"timeout_s": 6.0, "carry": False},
                "sweep": {"seeds": seeds, "grid": {"predictor.name": predictors}}}
    return run_sweep(scenario, "h.toml", tmp_path, workers=1)


def test_handover_sweep_summary_has_wilson_intervals_and_censored_times(tmp_path):
    summary = _handover_sweep(tmp_path, ["zero-velocity", "oracle"])
    for row in summary:
        assert row["n"] == 3 and 0 <= row["success_rate_ci95_low"] <= row["success_rate"] <= row["success_rate_ci95_high"] <= 1
        assert row["success_rate"] < 1 or row["success_rate_ci95_low"] < 1  # 3/3 is not certainty
        assert row["time_to_handover_rmst_s"] is not None and "time_to_handover_s_mean" not in row
        assert row["min_robot_human_distance_m_ci95_low"] <= row["min_robot_human_distance_m_mean"]


def test_compare_pairs_by_seed_and_the_cli_writes_json(tmp_path, capsys):
    from sim.cli import main as sim_main
    from sim.sweep_report import compare_sweep

    _handover_sweep(tmp_path, ["zero-velocity", "oracle", "oracle-now"], seeds=3)
    result = compare_sweep(tmp_path, "zero-velocity")
    diff = result["metrics"]["time_to_handover_restricted_s"]
    assert set(diff) == {"oracle", "oracle-now"} and all(d["n"] == 3 for d in diff.values())
    episodes = (tmp_path / "episodes.csv").read_text().splitlines()
    header = episodes[0].split(",")
    col, pred, seed = (header.index(k) for k in ("time_to_handover_restricted_s", "predictor", "seed"))
    rows = [r.split(",") for r in episodes[1:]]
    by = {(r[pred], int(r[seed])): float(r[col]) for r in rows}
    expected = sum(by[("oracle", s)] - by[("zero-velocity", s)] for s in range(3)) / 3
    assert abs(diff["oracle"]["diff_mean"] - expected) < 1e-9
    out = tmp_path / "cmp.json"
    assert sim_main(["compare", str(tmp_path), "--baseline", "zero-velocity", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["metrics"]["success"]["oracle"]["n"] == 3
    assert "time_to_handover_restricted_s" in capsys.readouterr().out
    assert sim_main(["compare", str(tmp_path), "--baseline", "kalman"]) == 2
    assert "'kalman' is not in" in capsys.readouterr().err
    assert sim_main(["compare", str(tmp_path / "nothing"), "--baseline", "oracle"]) == 2
    # --against: each predictor against itself in another sweep (here the same episodes, every time 1 s
    # later and seed 2 missing), paired on the seeds both ran
    later = [",".join(r[:col] + [str(float(r[col]) + 1.0)] + r[col + 1:]) for r in rows if int(r[seed]) != 2]
    other = tmp_path / "other_episodes.csv"
    other.write_text("\n".join([episodes[0], *later]) + "\n")
    across = compare_sweep(tmp_path, against=other)["metrics"]["time_to_handover_restricted_s"]
    assert set(across) == {"zero-velocity", "oracle", "oracle-now"}
    assert all(d["n"] == 2 and abs(d["diff_mean"] + 1.0) < 1e-9 for d in across.values())
    assert compare_sweep(tmp_path, "zero-velocity", seeds=2)["metrics"]["success"]["oracle"]["n"] == 2
    assert sim_main(["compare", str(tmp_path), "--against", str(other)]) == 0
    assert "minus the same predictor in" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exit_info:
        sim_main(["compare", str(tmp_path), "--baseline", "oracle", "--against", str(other)])
    assert exit_info.value.code == 2 and "not allowed with argument --baseline" in capsys.readouterr().err


def test_sweep_seeds_option_overrides_the_scenario(tmp_path, capsys):
    from sim.cli import main as sim_main

    path = tmp_path / "s.toml"
    path.write_text('[scenario]\nname = "s"\ntask = "teleop"\n[perception]\nline_of_sight = false\n'
                    '[predictor]\nname = "zero-velocity"\n[teleop]\nduration_s = 0.4\n'
                    '[motion]\nname = "walk"\nduration_s = 2.0\n[sweep]\nseeds = 5\n')
    assert sim_main(["sweep", str(path), "--seeds", "2", "--out", str(tmp_path / "o")]) == 0
    assert (tmp_path / "o" / "episodes.csv").read_text().count("\n") == 3
    table = capsys.readouterr().out
    assert "| n | error [m] |" in table and "| 2 |" in table  # the summary as Markdown, n and intervals
    with pytest.raises(SystemExit, match="2"):  # argparse's one-line error, naming the option
        sim_main(["sweep", str(path), "--seeds", "0"])
    assert "argument --seeds: must be in 1 .. 10000, got 0" in capsys.readouterr().err


def test_a_recorded_clip_is_turned_to_face_the_robot():
    import dataclasses

    from sim.scenario import facing_forward
    from unimask.data.synthetic import walk

    clip = walk(2.0, seed=0)
    c, s = np.cos(1.1), np.sin(1.1)
    turn = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    local = clip.local_rot.copy()
    local[:, 0] = turn @ local[:, 0]
    turned = dataclasses.replace(clip, local_rot=local, root_pos=clip.root_pos @ turn.T)
    back = facing_forward(turned).positions()
    assert np.allclose(back, facing_forward(clip).positions(), atol=1e-9)  # the heading is undone
    sk = clip.skeleton
    forward = np.cross(back[0, sk.index("LeftUpLeg")] - back[0, sk.index("RightUpLeg")], [0.0, 1.0, 0.0])
    assert forward[2] > 0.99 * np.linalg.norm(forward)  # facing +z, which the scene turns towards the robot


H36M_ROOT = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "h36m" / "dataset"


def test_recorded_clip_is_low_passed_when_asked():
    """``motion.smooth_hz`` filters the recorded take: the hand's end jerks less (third differences), the clip
    keeps its length."""
    if not (H36M_ROOT / "S5" / "greeting_1.txt").is_file():
        pytest.skip(f"Human3.6M fixture {H36M_ROOT / 'S5'} is absent (it lives in the shared data folder)")
    from sim.scenario import make_motion

    motion = {"source": "h36m", "file": "S5/greeting_1.txt", "start_s": 1.0, "duration_s": 4.0}
    clips = [make_motion(parse_scenario({**BASE, "motion": {**motion, "smooth_hz": hz}}, "t.toml")[0], 0, H36M_ROOT)
             for hz in (0.0, 3.0)]
    end = clips[0].skeleton.index("R_Wrist_End")
    jerk = [np.median(np.linalg.norm(np.diff(c.positions()[:, end], 3, axis=0), axis=-1)) for c in clips]
    assert clips[0].num_frames == clips[1].num_frames == 100
    assert jerk[1] < 0.6 * jerk[0] and clips[1].meta["smooth_hz"] == 3.0


def test_cameras_report_what_each_saw_in_steps_csv(tmp_path):
    cameras = ('perception.camera=[{name="front", pos=[2.6, -1.6, 1.8], target=[0, 0, 1.1], fov_deg=[75, 65]}, '
               '{name="wrist", attach="hand", fov_deg=[87, 58], range_m=[0.1, 3.0]}]')
    args = ["run", str(SCENARIOS / "handover.toml"), "--set", "handover.timeout_s=1.0", "--set", cameras,
            "--out", str(tmp_path / "a")]
    assert main(args) == 0
    header, *rows = (tmp_path / "a" / "steps.csv").read_text().splitlines()
    columns = header.split(",")
    assert "seen_by_front" in columns and "seen_by_wrist" in columns
    first = dict(zip(columns, rows[0].split(",")))
    mask, front, wrist = first["mask"], first["seen_by_front"], first["seen_by_wrist"]
    assert len(front) == len(wrist) == 32 and set(front + wrist) <= {"0", "1"}
    seen = [a == "1" or b == "1" for a, b in zip(front, wrist)]  # no delay: the mask is what they saw ...
    assert all(s or m == "0" for s, m in zip(seen, mask))  # ... less what the bursts hid
    assert main([*args[:-1], str(tmp_path / "b"), "--set", 'perception.camera=[{attach="hnd"}]']) == 2


def test_sweep_reports_episodes_per_second(tmp_path, capsys):
    path = tmp_path / "tiny.toml"
    path.write_text('[scenario]\nname = "tiny"\ntask = "teleop"\n[perception]\nline_of_sight = false\n'
                    '[predictor]\nname = "zero-velocity"\n[teleop]\nduration_s = 0.4\n[motion]\nname = "walk"\n'
                    'duration_s = 2.0\n[sweep]\nseeds = 2\n')
    assert main(["sweep", str(path), "--out", str(tmp_path / "s")]) == 0
    assert re.search(r"ran 2 episodes in [\d.]+ s \([\d.]+ episodes/s, 1 worker", capsys.readouterr().out)
    assert main(["sweep", str(path), "--out", str(tmp_path / "s")]) == 0  # resumed: nothing left to run
    assert "ran 0 episodes" in capsys.readouterr().out


def test_a_sweep_in_a_log_prints_plain_progress_lines(tmp_path, capsys):
    scenario = {"scenario": {"name": "s", "task": "teleop"}, "perception": {"line_of_sight": False},
                "predictor": {"name": "zero-velocity"}, "teleop": {"duration_s": 0.3},
                "motion": {"name": "walk", "duration_s": 1.0}, "sweep": {"seeds": 2}}
    run_sweep(scenario, "s.toml", tmp_path, workers=1)  # pytest's captured stderr is not a terminal
    lines = capsys.readouterr().err.strip().splitlines()
    assert [line.split(",")[0] for line in lines] == ["sweep s: 1/2 cells", "sweep s: 2/2 cells"]
    assert "\r" not in "".join(lines)

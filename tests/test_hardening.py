"""Bad input, through the command lines and the API: one line naming the file (line, key or option) and what
was expected, exit status 2, no traceback, nothing written; interrupts lose nothing (issue 20)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from sim.cli import main as sim_main
from unimask.checkpoints import CheckpointError, load_checkpoint, read_checkpoint
from unimask.cli import main
from unimask.fileio import atomic_write

TINY = Path(__file__).parent / "data" / "tiny_train.toml"
TELEOP = ('[scenario]\nname = "tiny"\ntask = "teleop"\n[perception]\nline_of_sight = false\n'
          '[predictor]\nname = "zero-velocity"\n[teleop]\nduration_s = 0.4\n[motion]\nname = "walk"\n'
          'duration_s = 2.0\n')


def one_line_error(capsys, *needles: str) -> str:
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    for needle in needles:
        assert needle in err, err
    return err


def no_temporary_files(folder: Path) -> bool:
    return not [p for p in folder.rglob(".*") if ".tmp" in p.name]


# --- text files that are not UTF-8 ------------------------------------------------------------------------


def test_non_utf8_config_scenario_and_data_name_the_file_and_line(tmp_path, capsys):
    config = tmp_path / "latin.toml"
    config.write_bytes(b'name = "x"\n# caf\xe9\n')
    assert main(["train", str(config), "--out", str(tmp_path / "run")]) == 2
    one_line_error(capsys, "latin.toml:2: byte 0xe9 is not UTF-8")
    assert not (tmp_path / "run").exists()
    scenario = tmp_path / "latin_scenario.toml"
    scenario.write_bytes(TELEOP.encode() + b'description = "\xff"\n')
    assert sim_main(["run", str(scenario), "--out", str(tmp_path / "o")]) == 2
    one_line_error(capsys, "latin_scenario.toml:13: byte 0xff is not UTF-8")
    (tmp_path / "S5").mkdir()
    (tmp_path / "S5" / "walking_1.txt").write_bytes(b"0,0\n\xe9\n")
    assert main(["eval", "--dataset", "h36m", "--root", str(tmp_path)]) == 2
    one_line_error(capsys, "walking_1.txt:2: byte 0xe9 is not UTF-8")


# --- data folders and BVH ---------------------------------------------------------------------------------


def test_cmu_stray_files_and_absent_actions_are_warned_about_by_name(tmp_path):
    from unimask.data import cmu

    walking = tmp_path / "test" / "walking"
    walking.mkdir(parents=True)
    rows = "\n".join(",".join(["0.0"] * cmu.VALUES_PER_ROW) for _ in range(4)) + "\n"
    (walking / "walking_2.txt").write_text(rows)
    (walking / "walking_1.txt").write_text(rows)
    (walking / "walking_1 copy.txt").write_text(rows)  # what a file manager names a copy
    with pytest.warns(UserWarning) as record:
        sequences = cmu.load_split(tmp_path, "test")
    messages = [str(w.message) for w in record]
    assert [s.subaction for s in sequences] == [1, 2]
    assert any("walking_1 copy.txt: not a take of 'walking'" in m for m in messages)
    assert any("missing action 'running'" in m for m in messages)


def test_a_stray_h36m_file_name_is_a_data_error(tmp_path):
    from unimask.data import h36m
    from unimask.data.expmap import DataError

    stray = tmp_path / "S5" / "walking_1 copy.txt"
    stray.parent.mkdir()
    stray.write_text(",".join(["0"] * h36m.VALUES_PER_ROW) + "\n")
    with pytest.raises(DataError, match=r"walking_1 copy.txt: file name should be <action>_<n>.txt"):
        h36m.load_sequence(stray)


def test_deeply_nested_bvh_is_a_clear_error(tmp_path, capsys):
    from unimask.data.bvh import MAX_DEPTH, BVHError, read_bvh

    depth = 5 * MAX_DEPTH
    lines = ["HIERARCHY", "ROOT j0", "{", "OFFSET 0 0 0", "CHANNELS 3 Xposition Yposition Zposition"]
    for i in range(1, depth):
        lines += [f"JOINT j{i}", "{", "OFFSET 0 1 0", "CHANNELS 1 Zrotation"]
    lines += ["}"] * depth + ["MOTION", "Frames: 1", "Frame Time: 0.04", " ".join(["0"] * (2 + depth))]
    path = tmp_path / "deep.bvh"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(BVHError, match=rf"deep.bvh:\d+: joints nested {MAX_DEPTH + 1} deep; expected at most"):
        read_bvh(path)
    assert sim_main(["human", "--bvh", str(path), "--out", str(tmp_path / "h.xml")]) == 2
    one_line_error(capsys, "deep.bvh:", "nested")


# --- config values ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("text, needle", [
    ("model = 3\n", "key 'model' must be a table"),
    ('preset = ["tiny"]\n', "key 'preset' must be one of 'base', 'light', 'tiny', got ['tiny']"),
    ("val_every = 0\n", "val_every must be >= 1, got 0"),
    ("log_every = 0\n", "log_every must be >= 1, got 0"),
    ("[optim]\nlr = nan\n", "key 'optim.lr' must be a finite float, got nan"),
])
def test_config_values_of_the_wrong_shape_fail_before_any_work(tmp_path, capsys, text, needle):
    config = tmp_path / "bad.toml"
    config.write_text(text)
    assert main(["train", str(config), "--out", str(tmp_path / "run")]) == 2
    one_line_error(capsys, "bad.toml", needle)
    assert not (tmp_path / "run").exists()


def test_a_missing_data_root_fails_before_any_work(tmp_path, capsys):
    config = tmp_path / "h36m.toml"
    config.write_text(TINY.read_text().replace('dataset = "synthetic"', 'dataset = "h36m"'))
    assert main(["train", str(config), "--out", str(tmp_path / "run")]) == 2
    one_line_error(capsys, "h36m.toml: data.root '' is not a folder")
    assert main(["train", str(config), "--out", str(tmp_path / "run"), "--root", str(tmp_path / "none")]) == 2
    one_line_error(capsys, "--root", "none' is not a folder")
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("argv, needle", [
    (["bench", "--repeats", "0"], "argument --repeats: must be >= 1, got 0"),
    (["eval", "--seed", "-1"], "argument --seed: must be >= 0, got -1"),
    (["eval", "--occlusion", "nan"], "argument --occlusion: must be a finite number, got nan"),
    (["train", str(TINY), "--steps", "0"], "argument --steps: must be >= 1, got 0"),
])
def test_numeric_options_are_range_checked_naming_the_option(capsys, argv, needle):
    with pytest.raises(SystemExit, match="2"):
        main(argv)
    one_line_error(capsys, needle)


def test_eval_options_that_depend_on_the_data_or_checkpoint_are_checked_first(capsys):
    assert main(["eval", "--joints", "7"]) == 2
    one_line_error(capsys, "--joints for synthetic must be 32 or 22, got 7")
    assert main(["eval", "--checkpoint", "h36m-forecast", "--task", "inbetween", "--transition", "40"]) == 2
    one_line_error(capsys, "--transition 40: h36m-forecast takes 35 frames, so at most 24")


@pytest.mark.parametrize("override, needle", [
    ("motion.start_s=nan", "key 'motion.start_s' must be a finite float, got nan"),
    ("motion.position=[nan, 0.0]", "key 'motion.position[0]' must be a finite float, got nan"),
    ("perception.burst_p=inf", "key 'perception.burst_p' must be a finite float, got inf"),
])
def test_scenario_values_reject_nan_naming_the_key(tmp_path, capsys, override, needle):
    path = tmp_path / "s.toml"
    path.write_text(TELEOP)
    assert sim_main(["run", str(path), "--set", override, "--out", str(tmp_path / "o")]) == 2
    one_line_error(capsys, "s.toml", needle)
    assert not (tmp_path / "o").exists()
    with pytest.raises(SystemExit, match="2"):
        sim_main(["run", str(path), "--seed", "-1"])
    one_line_error(capsys, "argument --seed: must be >= 0, got -1")


def test_observe_refuses_a_time_that_is_not_finite():
    from unimask.online import StreamingPredictor

    stream = StreamingPredictor.baseline("zero-velocity", 22)
    stream.observe(np.zeros((22, 3)), np.ones(22, bool), 0.0)
    for t in (float("nan"), float("inf"), 0.0):
        with pytest.raises(ValueError, match="observe: time"):
            stream.observe(np.zeros((22, 3)), np.ones(22, bool), t)
    stream.observe(np.ones((22, 3)), np.ones(22, bool), 0.04)  # the order check still holds after a refusal
    with pytest.raises(ValueError, match="does not increase"):
        stream.observe(np.ones((22, 3)), np.ones(22, bool), 0.02)


# --- checkpoints ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    """A tiny run's folder (best.pt, last.pt), trained once for this module."""
    out = tmp_path_factory.mktemp("run")
    assert main(["train", str(TINY), "--out", str(out)]) == 0
    return out


def test_truncated_and_garbage_checkpoints_are_one_line_errors_in_every_command(tmp_path, capsys, trained):
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes((trained / "best.pt").read_bytes()[:5000])
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(os.urandom(2000))
    for bad in (truncated, garbage):
        assert main(["eval", "--checkpoint", str(bad)]) == 2
        one_line_error(capsys, f"{bad}: not a loadable checkpoint")
        assert main(["ensemble", str(bad), str(trained / "best.pt"), "--out", str(tmp_path / "e.pt")]) == 2
        one_line_error(capsys, f"{bad}: not a loadable checkpoint")
        assert main(["curves", str(bad), "--out", str(tmp_path / "c.png")]) == 2
        one_line_error(capsys, f"{bad}: not a loadable checkpoint")
        config = tmp_path / "init.toml"
        config.write_text(TINY.read_text().replace('preset = "tiny"', f'preset = "tiny"\ninit = "{bad}"'))
        assert main(["train", str(config), "--out", str(tmp_path / "fine")]) == 2
        one_line_error(capsys, f"{bad}: not a loadable checkpoint")
    run = tmp_path / "resumed"
    run.mkdir()
    (run / "last.pt").write_bytes(truncated.read_bytes())
    assert main(["train", str(TINY), "--out", str(run), "--resume"]) == 2
    one_line_error(capsys, f"{run / 'last.pt'}: not a loadable checkpoint")
    assert not (tmp_path / "e.pt").exists() and not (tmp_path / "c.png").exists() and no_temporary_files(tmp_path)


def test_a_scenario_naming_a_garbage_checkpoint_fails_at_load(tmp_path, capsys):
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"PK\x03\x04 not really a zip")
    path = tmp_path / "s.toml"
    path.write_text(TELEOP)
    assert sim_main(["run", str(path), "--set", f"predictor.name={garbage}", "--out", str(tmp_path / "o")]) == 2
    one_line_error(capsys, "--set predictor.name=", "s.toml): invalid [predictor]", f"{garbage}: not a loadable checkpoint")
    assert not (tmp_path / "o").exists()


def test_a_checkpoint_missing_a_key_names_the_key(tmp_path, capsys, trained):
    state = torch.load(trained / "best.pt", weights_only=True)
    del state["skeleton"]
    torch.save(state, tmp_path / "partial.pt")
    assert main(["eval", "--checkpoint", str(tmp_path / "partial.pt")]) == 2
    one_line_error(capsys, "partial.pt: checkpoint lacks 'skeleton'")
    with pytest.raises(CheckpointError, match="lacks 'optimizer', 'best_val'"):
        read_checkpoint(trained / "best.pt", require=("model", "optimizer", "best_val"))


def test_resuming_with_another_model_fails_before_the_data_and_keeps_the_run(tmp_path, capsys, trained):
    other = tmp_path / "other.toml"
    other.write_text(TINY.read_text().replace("dim = 32", "dim = 64"))
    before = {p.name: p.stat().st_mtime_ns for p in trained.iterdir()}
    assert main(["train", str(other), "--out", str(trained), "--resume"]) == 2
    one_line_error(capsys, "last.pt: resumed checkpoint's model config differs from this run's [model]")
    assert {p.name: p.stat().st_mtime_ns for p in trained.iterdir()} == before


def test_a_checkpoint_on_another_skeleton_says_which_skeletons(tmp_path, capsys):
    assert main(["eval", "--dataset", "cmu", "--root", str(tmp_path), "--checkpoint", "h36m-forecast"]) == 2
    one_line_error(capsys, "this checkpoint's skeleton is h36m-22, the data's is cmu-25")


def test_every_shipped_checkpoint_loads_through_the_guarded_reader():
    from unimask.checkpoints import shipped_checkpoints

    names = shipped_checkpoints()
    # The README's and the scenarios' defaults are among them: an empty or misplaced folder fails, not passes.
    assert {"h36m-forecast", "h36m-world", "h36m-world-fast", "lafan1-inbetween"} <= set(names), names
    for name in names:
        model, meta = load_checkpoint(name)
        expected = "lafan1" if name.startswith("lafan1") else "h36m"
        assert meta["skeleton"].name == expected and model.config.window == meta["window"]


# --- output paths -----------------------------------------------------------------------------------------


def test_output_paths_are_checked_before_the_work(tmp_path, capsys, trained):
    folder = tmp_path / "a_folder"
    folder.mkdir()
    start = time.perf_counter()
    assert main(["eval", "--json", str(folder)]) == 2
    one_line_error(capsys, f"--json {folder}: is a folder; expected a file name")
    a_file = tmp_path / "a_file"
    a_file.write_text("keep me")
    assert main(["curves", str(trained / "best.pt"), "--out", str(a_file / "c.png")]) == 2
    one_line_error(capsys, f"{a_file} is a file; expected a folder there")
    assert main(["train", str(TINY), "--out", str(a_file)]) == 2
    one_line_error(capsys, f"--out {a_file}: is a file; expected a folder")
    scenario = tmp_path / "s.toml"
    scenario.write_text(TELEOP)
    assert sim_main(["run", str(scenario), "--out", str(a_file)]) == 2
    one_line_error(capsys, f"--out {a_file}: is a file")
    assert sim_main(["sweep", str(scenario), "--out", str(a_file)]) == 2
    one_line_error(capsys, f"--out {a_file}: is a file")
    assert main(["curves", str(trained / "best.pt"), "--out", str(trained / "best.pt")]) == 2
    one_line_error(capsys, "is also an input")
    assert main(["ensemble", str(trained / "best.pt"), str(trained / "last.pt"), "--out", str(trained / "last.pt")]) == 2
    one_line_error(capsys, "is also an input")
    assert load_checkpoint(trained / "best.pt") and load_checkpoint(trained / "last.pt")  # both untouched
    assert time.perf_counter() - start < 30  # refused up front, not after an evaluation or an episode
    assert a_file.read_text() == "keep me" and no_temporary_files(tmp_path)


def test_an_unwritable_output_folder_is_refused_up_front(tmp_path, capsys, trained):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        if os.access(locked, os.W_OK) and (locked / "probe").touch() is None:  # root writes anyway
            (locked / "probe").unlink()
            pytest.skip("this user can write in a read-only folder (root)")
        assert main(["curves", str(trained / "best.pt"), "--out", str(locked / "c.png")]) == 2
        one_line_error(capsys, f"cannot write in {locked}")
    finally:
        locked.chmod(0o700)


def test_an_unwritable_folder_is_refused_even_where_the_permission_bits_do_not_say_so(tmp_path, capsys,
                                                                                       monkeypatch, trained):
    import tempfile

    def read_only_mount(*args, **kwargs):  # what root meets on a read-only filesystem
        raise OSError(30, "Read-only file system")

    monkeypatch.setattr(tempfile, "TemporaryFile", read_only_mount)
    assert main(["curves", str(trained / "best.pt"), "--out", str(tmp_path / "c.png")]) == 2
    one_line_error(capsys, f"cannot write in {tmp_path} (Read-only file system)")
    scenario = tmp_path / "s.toml"
    scenario.write_text(TELEOP)
    assert sim_main(["run", str(scenario), "--out", str(tmp_path / "o")]) == 2
    one_line_error(capsys, "--out", "Read-only file system")


def test_a_failed_atomic_write_leaves_no_temporary_file(tmp_path):
    def fail(tmp: Path) -> None:
        tmp.write_text("half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        atomic_write(tmp_path / "out.json", fail)
    assert list(tmp_path.iterdir()) == []


# --- sweeps -----------------------------------------------------------------------------------------------


def test_a_run_writes_its_completion_marker_last(tmp_path, monkeypatch):
    import sim.runner as runner
    from sim.scenario import load_scenario

    path = tmp_path / "s.toml"
    path.write_text(TELEOP)
    scenario, _ = load_scenario(path)

    def killed(*args, **kwargs):  # a kill while the plots are written
        raise KeyboardInterrupt

    runner.run_scenario(scenario, 0, tmp_path / "cell", progress=False)  # an earlier, finished run
    monkeypatch.setattr(runner, "plot_run", killed)
    with pytest.raises(KeyboardInterrupt):
        runner.run_scenario(scenario, 0, tmp_path / "cell", progress=False)
    assert (tmp_path / "cell" / "steps.csv").is_file() and not (tmp_path / "cell" / "metrics.json").exists()
    assert no_temporary_files(tmp_path)


def test_a_corrupt_cell_is_reported_by_path_and_run_again(tmp_path):
    from sim.sweep import run_sweep
    from sim.sweep_report import cell_name

    data = {"scenario": {"name": "c", "task": "teleop"}, "perception": {"line_of_sight": False},
            "predictor": {"name": "zero-velocity"}, "teleop": {"duration_s": 0.4},
            "motion": {"name": "walk", "duration_s": 2.0}, "sweep": {"seeds": 2}}
    run_sweep(data, "c.toml", tmp_path)
    marker = tmp_path / "cells" / cell_name({}, 1) / "metrics.json"
    good = marker.read_text()
    marker.write_text(good[: len(good) // 2])  # truncated
    ran = []
    with pytest.warns(UserWarning, match=rf"{marker}: corrupt cell .*run again"):
        summary = run_sweep(data, "c.toml", tmp_path, on_cell=ran.append)
    assert ran == [str(marker.parent)] and json.loads(marker.read_text()) == json.loads(good)
    assert summary[0]["n"] == 2


def test_aggregation_tolerates_cells_with_different_metric_keys(tmp_path):
    from sim.report import write_json
    from sim.scenario import parse_scenario
    from sim.sweep_report import aggregate_sweep, cell_name, summary_markdown

    data = {"scenario": {"name": "m", "task": "handover"},
            "sweep": {"seeds": 2, "grid": {"scenario.task": ["handover", "teleop"]}}}
    scenario, _ = parse_scenario(data, "m.toml")
    for i, (task, seed) in enumerate([("handover", 0), ("handover", 1), ("teleop", 0), ("teleop", 1)]):
        metrics = {"task": task, "seed": seed, "predictor": "p", "forecast_mm": {"400": 10.0 + i}}
        metrics.update({"outcome": "success", "time_to_handover_s": 2.0} if task == "handover" else
                       {"tracking_error_mean_m": 0.01 * i, "note": "text"})
        write_json(tmp_path / "cells" / cell_name({"scenario.task": task}, seed) / "metrics.json", metrics)
    summary = aggregate_sweep(scenario, tmp_path)
    table = summary_markdown(summary, "handover", ["scenario.task"])
    assert [row["n"] for row in summary] == [2, 2] and "success_rate" not in summary[1]
    assert summary[1]["tracking_error_mean_m_mean"] == pytest.approx(0.025)
    assert table.count("\n") == 3 and "| teleop | 2 | — |" in table
    header = (tmp_path / "episodes.csv").read_text().splitlines()[0]
    assert "outcome" in header and "tracking_error_mean_m" in header


def test_compare_names_a_foreign_or_undecodable_episodes_file(tmp_path, capsys):
    (tmp_path / "episodes.csv").write_text("a,b\n1,2\n")
    assert sim_main(["compare", str(tmp_path), "--baseline", "x"]) == 2
    one_line_error(capsys, "episodes.csv: no episodes with column(s) predictor, seed")
    (tmp_path / "episodes.csv").write_bytes(b"predictor,seed\n\xff,0\n")
    assert sim_main(["compare", str(tmp_path), "--baseline", "x"]) == 2
    one_line_error(capsys, "episodes.csv:2: byte 0xff is not UTF-8")


# --- interrupted training ---------------------------------------------------------------------------------


def _train_process(args: list[str]) -> subprocess.Popen:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(Path(__file__).parents[1])}
    return subprocess.Popen([sys.executable, "-m", "unimask.cli", "train", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)


def _wait_for(path: Path, proc: subprocess.Popen, timeout: float = 120) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists():
        assert proc.poll() is None, proc.communicate()[1][-2000:]
        assert time.monotonic() < deadline, f"{path} did not appear"
        time.sleep(0.05)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_training_saves_last_pt_and_resume_continues(tmp_path, sig):
    config = tmp_path / "long.toml"
    config.write_text(TINY.read_text().replace("val_every = 4", "val_every = 100000"))
    proc = _train_process([str(config), "--out", str(tmp_path), "--steps", "100000"])
    _wait_for(tmp_path / "config.toml", proc)  # written just before the first step
    time.sleep(1.0)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-2000:]
    assert f"{signal.Signals(sig).name} after step" in err and "last.pt" in err and "Traceback" not in err
    state = torch.load(tmp_path / "last.pt", weights_only=True)
    done = state["step"]
    assert 0 < done < 100000 and state["history"]["step"][-1] == done - 1  # nothing lost: every step is in
    assert main(["train", str(config), "--out", str(tmp_path), "--steps", "100000", "--resume",
                 "--until", str(done + 2)]) == 0
    assert torch.load(tmp_path / "last.pt", weights_only=True)["step"] == done + 2


def test_a_killed_run_loses_at_most_the_checkpoint_interval(tmp_path):
    config = tmp_path / "interval.toml"
    config.write_text(TINY.read_text().replace("val_every = 4", "val_every = 100000\ncheckpoint_every_s = 0.3"))
    proc = _train_process([str(config), "--out", str(tmp_path), "--steps", "100000"])
    _wait_for(tmp_path / "last.pt", proc)  # saved by the interval, long before any validation
    time.sleep(1.0)
    proc.kill()  # SIGKILL: no handler runs
    proc.communicate(timeout=60)
    state = read_checkpoint(tmp_path / "last.pt", require=("optimizer", "step", "history"))[1]
    assert state["step"] > 0 and "val_mpjpe_mm" not in state
    assert main(["train", str(config), "--out", str(tmp_path), "--steps", "100000", "--resume",
                 "--until", str(state["step"] + 1)]) == 0


# --- one home for checkpoints, imports one way ------------------------------------------------------------


def _module_imports(root: Path, package: str) -> dict[str, set[str]]:
    """Module → the package modules it imports at module level (imports inside functions are lazy)."""
    import ast

    graph: dict[str, set[str]] = {}
    for path in (root / package).rglob("*.py"):
        name = ".".join(path.relative_to(root).with_suffix("").parts).removesuffix(".__init__")
        tree = ast.parse(path.read_text())
        found = set()
        for node in tree.body:
            if isinstance(node, ast.ImportFrom) and node.module:
                base = node.module if node.level == 0 else ".".join([*name.split(".")[: -node.level], node.module])
                found.add(base)
            elif isinstance(node, ast.Import):
                found.update(alias.name for alias in node.names)
        graph[name] = {m for m in found if m.startswith(package + ".") and m != name}
    return graph


def test_nothing_in_unimask_imports_in_a_circle():
    graph = _module_imports(Path(__file__).parents[1], "unimask")
    state: dict[str, int] = {}

    def visit(module: str, trail: list[str]) -> None:
        if state.get(module) == 1:
            raise AssertionError(f"import cycle: {' -> '.join([*trail, module])}")
        if state.get(module) == 2 or module not in graph:
            return
        state[module] = 1
        for dependency in sorted(graph[module]):
            visit(dependency, [*trail, module])
        state[module] = 2

    for module in sorted(graph):
        visit(module, [])
    assert "unimask.ensemble" in graph["unimask.checkpoints"] and "unimask.checkpoints" not in graph["unimask.ensemble"]
    users = [m for m, deps in graph.items() if "unimask.cli" in deps]
    assert users == [], f"only the entry point may import unimask.cli: {users}"


def test_old_imports_of_the_cli_helpers_and_checkpoint_loading_keep_working():
    from unimask import cli, cliutil, online

    assert cli.CliParser is cliutil.CliParser and cli.run_cli is cliutil.run_cli
    assert cli.write_json_atomic is cliutil.write_json_atomic and online.load_checkpoint is load_checkpoint


@pytest.mark.parametrize(("argv", "needle"), [
    (["run", "{dir}"], "is a folder; expected a scenario TOML file"),
    (["run", "{empty_toml}"], "the file is empty; a scenario needs at least [scenario] name and task"),
    (["view", "{missing}"], "no such scenario file or run folder"),
])
def test_a_folder_an_empty_scenario_and_a_missing_view_target_say_so(tmp_path, capsys, argv, needle):
    (tmp_path / "empty.toml").write_text("")
    paths = {"dir": tmp_path, "empty_toml": tmp_path / "empty.toml", "missing": tmp_path / "missing"}
    assert sim_main([a.format(**paths) for a in argv]) == 2
    one_line_error(capsys, needle)


def test_an_empty_checkpoint_says_it_is_empty(tmp_path, capsys):
    (tmp_path / "empty.pt").write_bytes(b"")
    assert main(["eval", "--checkpoint", str(tmp_path / "empty.pt")]) == 2
    one_line_error(capsys, "empty.pt: the file is empty; expected a checkpoint written by unimask train")


def test_a_value_set_by_set_is_blamed_on_set_and_the_files_own_errors_on_the_file(tmp_path, capsys):
    scenario = Path(__file__).resolve().parents[1] / "scenarios" / "handover.toml"
    out = str(tmp_path / "o")
    assert sim_main(["run", str(scenario), "--set", "handover.timeout_s=-1", "--set", "perception.burst_p=0.2",
                     "--out", out]) == 2
    err = one_line_error(capsys, "--set handover.timeout_s=-1 (on ", "timeout_s must be in 0.1 .. 120.0")
    assert "burst_p" not in err
    bad = tmp_path / "bad.toml"
    bad.write_text(scenario.read_text().replace("timeout_s = 13.0", "timeout_s = -2.0"))
    assert sim_main(["run", str(bad), "--set", "perception.burst_p=0.2", "--out", out]) == 2
    err = one_line_error(capsys, f"{bad}: invalid [handover]: timeout_s must be in 0.1 .. 120.0")
    assert "--set" not in err

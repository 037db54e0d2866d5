"""``unimask-sim view``: a one-line error where no window can open, and a Rerun recording instead."""

from pathlib import Path

import pytest

from sim.cli import main as sim_main

HANDOVER = str(Path(__file__).resolve().parents[1] / "scenarios" / "handover.toml")


def test_view_without_a_display_says_so_in_one_line(monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert sim_main(["view", HANDOVER]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "needs a window and cannot open one: no display" in err
    assert "unimask-sim run SCENARIO --video" in err


def test_view_of_a_folder_that_is_not_a_run_names_it(tmp_path, capsys):
    assert sim_main(["view", str(tmp_path)]) == 2
    assert "not a run folder (no scenario.toml" in capsys.readouterr().err


def test_a_run_becomes_a_rerun_recording_step_by_step(tmp_path, capsys):
    chunk = pytest.importorskip("rerun.chunk", reason="rerun-sdk is optional (pip install 'unimask-sim[rerun]')")
    run_dir = tmp_path / "run"
    assert sim_main(["run", HANDOVER, "--set", "handover.timeout_s=1", "--out", str(run_dir)]) == 0
    steps = sum(1 for _ in (run_dir / "steps.csv").open()) - 1
    out = tmp_path / "episode.rrd"
    assert sim_main(["view", str(run_dir), "--rerun", str(out)]) == 0
    assert f"wrote {out} ({steps} control steps" in capsys.readouterr().out
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temporary file left
    store = chunk.RrdReader(str(out)).store()
    paths = set(store.schema().entity_paths())
    assert {"/world/human/true", "/world/human/hidden", "/world/prediction/now", "/world/prediction/ahead",
            "/world/robot", "/metrics/separation_m", "/phase"} <= paths
    rows = sum(c.num_rows for c in store.stream().to_chunks() if c.entity_path == "/world/human/true")
    assert rows == steps  # one pose per control step, on the sim_time timeline


def test_rerun_without_the_sdk_is_a_one_line_error(tmp_path, monkeypatch, capsys):
    import builtins

    real_import = builtins.__import__

    def no_rerun(name, *args, **kwargs):
        if name == "rerun" or name.startswith("rerun."):
            raise ImportError("No module named 'rerun'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_rerun)
    assert sim_main(["view", HANDOVER, "--rerun", str(tmp_path / "x.rrd")]) == 2
    assert "--rerun needs the Rerun SDK: pip install 'unimask-sim[rerun]'" in capsys.readouterr().err
    assert not (tmp_path / "x.rrd").exists()

import json
import subprocess
import sys

import pytest

from unimask.cli import main


def run(*args):
    return subprocess.run([sys.executable, "-m", "unimask.cli", *args], capture_output=True, text=True)


def test_unknown_subcommand_exits_2_in_one_line():
    proc = run("dance")
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr


def test_bad_argument_exits_2():
    proc = run("eval", "--task", "juggle")
    assert proc.returncode == 2 and "juggle" in proc.stderr and "Traceback" not in proc.stderr


def test_missing_root_is_a_clear_error(capsys, tmp_path):
    assert main(["eval", "--dataset", "h36m"]) == 2
    assert "--root" in capsys.readouterr().err
    assert main(["eval", "--dataset", "h36m", "--root", str(tmp_path / "nowhere")]) == 2
    err = capsys.readouterr().err
    assert "nowhere" in err and "no such folder" in err


def test_malformed_file_exits_2_naming_file_and_line(capsys, tmp_path):
    (tmp_path / "S5").mkdir()
    (tmp_path / "S5" / "walking_1.txt").write_text("1,2,3\n")
    assert main(["eval", "--dataset", "h36m", "--root", str(tmp_path)]) == 2
    assert "walking_1.txt:1: 3 values; expected 99" in capsys.readouterr().err


def test_eval_on_fixture_writes_json(h36m_root, tmp_path, capsys):
    out = tmp_path / "r.json"
    with pytest.warns(UserWarning, match="missing"):
        assert main(["eval", "--dataset", "h36m", "--root", str(h36m_root), "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert set(result["rows"]) == {"zero-velocity", "constant-velocity"}
    assert "walking" in capsys.readouterr().out


def test_eval_scores_a_checkpoint_beside_the_baselines(tmp_path, capsys):
    from pathlib import Path

    config = Path(__file__).parent / "data" / "tiny_train.toml"
    text = config.read_text().replace('frame = "world"', 'frame = "benchmark"')
    (tmp_path / "bench.toml").write_text(text)
    assert main(["train", str(tmp_path / "bench.toml"), "--out", str(tmp_path / "run")]) == 0
    out = tmp_path / "r.json"
    assert main(["eval", "--checkpoint", str(tmp_path / "run" / "best.pt"), "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["rows"]["model"]["checkpoint"] == "best"
    assert result["horizons_ms"] == [80, 160, 320, 400]  # the model predicts 10 frames = 400 ms
    assert len(result["rows"]["model"]["average"]) == 4
    # a world-frame checkpoint cannot be scored on the benchmark frame
    world = tmp_path / "world"
    assert main(["train", str(config), "--out", str(world)]) == 0
    assert main(["eval", "--checkpoint", str(world / "best.pt")]) == 2
    assert "'world' frame" in capsys.readouterr().err


def test_bench_times_a_checkpoint_beside_a_preset(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert main(["bench", "--presets", "tiny", "--checkpoints", "h36m-world", "--repeats", "3",
                 "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    timed = result["checkpoints"]["h36m-world"]
    from unimask.online import load_checkpoint

    assert timed["params"] == load_checkpoint("h36m-world")[0].num_parameters()  # the checkpoint's model, timed
    assert "tiny" in result["presets"]
    assert timed["latency_ms_p50"] > 0 and timed["streaming_step_ms_p50"] > 0
    assert main(["bench", "--presets", "tiny", "--checkpoints", "absent.pt", "--repeats", "1"]) != 0
    assert "absent.pt" in capsys.readouterr().err


def test_sim_bench_ik_times_the_handover_ik_with_and_without_the_collision_limit(tmp_path, capsys):
    from sim.cli import main as sim_main

    out = tmp_path / "ik.json"
    sim_main(["bench", "--ik", "--episodes", "1", "--json", str(out)])
    with_limit, without = json.loads(out.read_text())
    assert with_limit["human_clearance_m"] == 0.05 and without["collision_engaged_fraction"] == 0.0
    assert with_limit["calls"] > 10 and without["calls"] > 10 and with_limit["iterations_per_s"] > 0

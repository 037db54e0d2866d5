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

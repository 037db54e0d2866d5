"""Run outputs (sim.report): JSON that is deterministic and valid, CSV with every column, atomic writes."""

import json
import math

import numpy as np
import pytest

from sim.report import versions, write_csv, write_json, write_text


def test_json_is_sorted_rounded_and_plain_python(tmp_path):
    path = tmp_path / "metrics.json"
    write_json(path, {"b": np.float32(0.1234567891), "a": [np.int64(3), np.bool_(True)], "nested": {1: math.nan},
                      "inf": math.inf, "tuple": (1.5, np.float64(2.0000004))})
    text = path.read_text()
    assert list(json.loads(text)) == ["a", "b", "inf", "nested", "tuple"]  # sorted keys: byte-identical reruns
    data = json.loads(text)
    assert data == {"a": [3, True], "b": 0.123457, "inf": None, "nested": {"1": None}, "tuple": [1.5, 2.0]}
    assert "NaN" not in text and "Infinity" not in text  # strict JSON that any reader accepts


def test_csv_has_every_column_in_first_seen_order_and_short_floats(tmp_path):
    path = tmp_path / "steps.csv"
    write_csv(path, [{"t": 0.0, "x": 1.0 / 3.0}, {"t": 0.04, "phase": "reach"}])
    assert path.read_text().splitlines() == ["t,x,phase", "0,0.333333,", "0.04,,reach"]
    write_csv(path, [])
    assert path.read_text() == ""


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "metrics.json"
    write_json(path, {"kept": 1})

    class Unwritable:
        pass

    with pytest.raises(TypeError):
        write_json(path, {"object": Unwritable()})
    assert json.loads(path.read_text()) == {"kept": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.json"]
    write_text(tmp_path / "note.txt", "done\n")
    assert (tmp_path / "note.txt").read_text() == "done\n"


def test_versions_name_the_packages_that_decide_the_numbers():
    import mujoco
    import torch

    found = versions()
    assert found["mujoco"] == mujoco.__version__ and found["torch"] == torch.__version__
    assert {"unimask_sim", "mink", "daqp", "numpy", "scipy", "gymnasium", "python"} <= set(found)
    assert all(v and v[0].isdigit() for v in found.values()), found  # no "?" placeholders

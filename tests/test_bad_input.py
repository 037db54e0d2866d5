"""Bad input on the newer surfaces (issue 33 item 6): plug-ins failing mid-episode, models whose output turns
non-finite, unreadable and damaged files, cross-key rules, ONNX files, MJCF robots, cameras and the flags of
``bench``, ``view`` and ``sweep``. Each is one line naming the thing, exit status 2, no traceback, and nothing
already written is lost."""

from __future__ import annotations

import pathlib
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch
from test_hardening import one_line_error

from sim.cli import main as sim_main
from sim.scenario import parse_scenario
from unimask.cli import main

ROOT = Path(__file__).resolve().parents[1]
TELEOP = ('[scenario]\nname = "tiny"\ntask = "teleop"\n[perception]\nline_of_sight = false\n'
          '[predictor]\nname = "zero-velocity"\n[teleop]\nduration_s = 0.4\n[motion]\nname = "walk"\n'
          'duration_s = 2.0\n')
HANDOVER = ('[scenario]\nname = "ho"\ntask = "handover"\n[predictor]\nname = "zero-velocity"\n'
            '[handover]\ntimeout_s = 1.0\n[motion]\nduration_s = 5.0\n')
PLUGINS = '''
import numpy as np

class Faulty:
    """Forecasts zeros, then at its fifth step NaN (kind "nan") or an exception (kind "raise")."""
    def __init__(self, kind="nan"):
        self.kind = kind
    def reset(self, skeleton, fps, t_pred):
        if self.kind == "reset":
            raise KeyError("missing")
        self.p, self.h, self.n = skeleton.num_predicted, t_pred, 0
    def step(self, positions, visible, t):
        self.n += 1
        future = np.zeros((self.h, self.p, 3))
        if self.n == 5 and self.kind == "raise":
            return 1 / 0
        if self.n == 5:
            future[3] = np.nan
        return np.zeros((self.p, 3)), future

class FaultyPolicy:
    phase = "wait"
    def __init__(self, task):
        self.n = 0
    def reset(self):
        self.n = 0
    def __call__(self, percept, ee):
        self.n += 1
        if self.n == 3:
            return [][0]
        return np.asarray(ee, float), np.array([1.0, 0.0, 0.0, 0.0]), "open"

class NanPolicy(FaultyPolicy):
    """Holds still, then at its third step asks for a NaN target."""
    def __call__(self, percept, ee):
        self.n += 1
        target = np.full(3, np.nan) if self.n == 3 else np.asarray(ee, float)
        return target, np.array([1.0, 0.0, 0.0, 0.0]), "open"
'''


@pytest.fixture
def scenario(tmp_path) -> Path:
    path = tmp_path / "s.toml"
    path.write_text(TELEOP)
    return path


@pytest.fixture
def plugins(tmp_path, monkeypatch, request) -> str:
    """A plug-in module of its own name per test (imported modules are cached per process)."""
    name = f"faulty_{request.node.name.split('[')[0][-20:]}_{abs(hash(request.node.nodeid)) % 10**6}"
    (tmp_path / f"{name}.py").write_text(PLUGINS)
    monkeypatch.syspath_prepend(str(tmp_path))
    return name


def no_partial_folders(folder: Path) -> bool:
    return not [p for p in folder.iterdir() if ".partial" in p.name]


# --- plug-ins failing mid-episode -------------------------------------------------------------------------


@pytest.mark.parametrize(("params", "needle"), [
    ("{}", "returned NaN in its forecast (future) at step 5 (t = 0.160 s)"),
    ('{kind = "raise"}', "step() raised ZeroDivisionError: division by zero at step 5 (t = 0.160 s)"),
    ('{kind = "reset"}', "reset() raised KeyError: 'missing' before the episode's first step"),
])
def test_a_plugin_predictor_failing_mid_episode_is_named_with_the_step(tmp_path, capsys, scenario, plugins, params,
                                                                         needle):
    out = tmp_path / "o"
    assert sim_main(["run", str(scenario), "--set", f'predictor.name="{plugins}:Faulty"',
                     "--set", f"predictor.params={params}", "--out", str(out)]) == 2
    one_line_error(capsys, f"predictor '{plugins}:Faulty'", needle)
    assert not out.exists() and no_partial_folders(tmp_path)  # no half-written run folder


def test_a_plugin_policy_raising_is_blamed_on_it_by_module_class_and_line(tmp_path, capsys, plugins):
    path = tmp_path / "h.toml"
    path.write_text(HANDOVER)
    assert sim_main(["run", str(path), "--set", f'handover.policy="{plugins}:FaultyPolicy"',
                     "--out", str(tmp_path / "o")]) == 2
    one_line_error(capsys, f"handover.policy '{plugins}:FaultyPolicy' raised IndexError: list index out of range "
                           f"in FaultyPolicy.__call__ ({plugins}.py:")
    assert not (tmp_path / "o").exists()


def test_a_plugin_policy_returning_nan_is_named_as_the_scenario_names_it_with_the_step(tmp_path, capsys, plugins,
                                                                                      monkeypatch):
    import tqdm

    closed = []

    class Bar(tqdm.tqdm):
        def close(self):
            closed.append(True)
            super().close()

    monkeypatch.setattr(tqdm, "tqdm", Bar)  # the runner's progress bar, to see it closed on the error
    path = tmp_path / "h.toml"
    path.write_text(HANDOVER)
    assert sim_main(["run", str(path), "--set", f'handover.policy="{plugins}:NanPolicy"',
                     "--out", str(tmp_path / "o")]) == 2
    one_line_error(capsys, f"handover.policy '{plugins}:NanPolicy' at step 3 (t = 0.080 s): target must be 3 finite "
                           "numbers [m], got array([nan, nan, nan])")
    assert closed == [True]  # the bar closed, although the episode raised


def test_the_built_in_policy_is_named_as_built_in_with_the_step():
    from sim.tasks.handover_policy import check_command

    class GivingPolicy:  # a built-in policy is named by its class ("" is the scenario's default policy)
        phase = "wait"

    ok = (np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), "open")
    assert check_command(GivingPolicy(), ok, "", 1, 0.0)[2] == "open"
    with pytest.raises(ValueError, match=r"^the built-in policy GivingPolicy at step 7 \(t = 0\.240 s\): gripper "
                                         r"must be 'open' or 'closed', got 'ajar'$"):
        check_command(GivingPolicy(), (*ok[:2], "ajar"), "", 7, 0.24)


def test_a_failed_run_leaves_the_finished_run_in_its_folder_as_it_was(tmp_path, capsys, scenario, plugins):
    out = tmp_path / "run"
    assert sim_main(["run", str(scenario), "--out", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert "metrics.json" in before and "command.txt" in before
    capsys.readouterr()
    assert sim_main(["run", str(scenario), "--set", f'predictor.name="{plugins}:Faulty"', "--out", str(out)]) == 2
    one_line_error(capsys, "returned NaN")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before and no_partial_folders(tmp_path)


# --- models whose output would be non-finite, damaged and unreadable files -------------------------------


@pytest.fixture(scope="module")
def nan_checkpoint(tmp_path_factory) -> Path:
    state = torch.load(ROOT / "assets" / "checkpoints" / "h36m-world.pt", weights_only=True)
    name = next(k for k, v in state["model"].items() if v.is_floating_point() and k != "data_std")
    state["model"][name] = state["model"][name] * float("nan")
    path = tmp_path_factory.mktemp("ckpt") / "diverged.pt"
    torch.save(state, path)
    return path


def test_a_checkpoint_with_nan_weights_is_refused_where_it_is_read(tmp_path, capsys, scenario, nan_checkpoint):
    assert main(["eval", "--checkpoint", str(nan_checkpoint)]) == 2
    one_line_error(capsys, f"{nan_checkpoint}: weight '", "holds NaN; every forecast of this model would be non-finite")
    assert sim_main(["run", str(scenario), "--set", f"predictor.name={nan_checkpoint}", "--out", str(tmp_path / "o")]) == 2
    one_line_error(capsys, "--set predictor.name=", "holds NaN")
    assert not (tmp_path / "o").exists()


def test_a_torch_model_returning_nan_is_named_by_its_checkpoint_where_it_leaves_it(tmp_path, capsys, monkeypatch,
                                                                                   scenario):
    from unimask.checkpoints import CheckpointError
    from unimask.model import UniMaskM
    from unimask.online import load_predictor

    predictor = load_predictor("h36m-world")
    x, visible = torch.zeros(1, predictor.window, 22, 3), torch.ones(1, predictor.window, 22, dtype=torch.bool)
    assert torch.isfinite(predictor(x, visible)).all()
    monkeypatch.setattr(UniMaskM, "forward", lambda self, x, visible: torch.full_like(x, float("nan")))
    path = predictor.meta["path"]
    with pytest.raises(CheckpointError, match=rf"^{path}: the model returned NaN in its forecast of a window of"):
        predictor(x, visible)
    assert sim_main(["run", str(scenario), "--set", "predictor.name=h36m-world", "--out", str(tmp_path / "o")]) == 2
    one_line_error(capsys, f"{path}: the model returned NaN in its forecast")
    assert not (tmp_path / "o").exists()


def test_empty_truncated_and_foreign_checkpoints_say_which(tmp_path, capsys, scenario):
    good = (ROOT / "assets" / "checkpoints" / "h36m-world.pt").read_bytes()
    files = {"empty.pt": b"", "truncated.pt": good[:4000], "foreign.pt": b"just some text\n"}
    expected = {"empty.pt": "the file is empty", "truncated.pt": "not a loadable checkpoint: truncated or damaged",
                "foreign.pt": "not a loadable checkpoint: not a checkpoint file"}
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
        assert main(["eval", "--checkpoint", str(tmp_path / name)]) == 2
        one_line_error(capsys, f"{tmp_path / name}: {expected[name]}")
        assert main(["export", str(tmp_path / name), "--out", str(tmp_path / "m.onnx")]) == 2
        one_line_error(capsys, f"{tmp_path / name}: {expected[name]}")
        assert sim_main(["run", str(scenario), "--set", f"predictor.name={tmp_path / name}"]) == 2
        one_line_error(capsys, f"--set predictor.name='{tmp_path / name}'", expected[name])
    assert not (tmp_path / "m.onnx").exists()


def _unreadable(monkeypatch, path: Path, method: str) -> None:
    """``Path.<method>`` fails with EACCES on ``path`` (chmod does not stop root, who runs the CI here)."""
    original = getattr(pathlib.Path, method)

    def refuse(self, *args, **kwargs):
        if Path(self) == path:
            raise PermissionError(13, "Permission denied", str(self))
        return original(self, *args, **kwargs)

    monkeypatch.setattr(pathlib.Path, method, refuse)


def test_an_unreadable_checkpoint_or_scenario_says_it_cannot_be_read(tmp_path, capsys, monkeypatch, scenario):
    checkpoint = tmp_path / "locked.pt"
    checkpoint.write_bytes((ROOT / "assets" / "checkpoints" / "h36m-world.pt").read_bytes())
    _unreadable(monkeypatch, checkpoint, "open")
    assert main(["eval", "--checkpoint", str(checkpoint)]) == 2
    one_line_error(capsys, f"{checkpoint}: cannot read (Permission denied); expected a readable checkpoint file")
    _unreadable(monkeypatch, scenario, "read_bytes")
    assert sim_main(["run", str(scenario), "--out", str(tmp_path / "o")]) == 2
    one_line_error(capsys, f"{scenario}: cannot read (Permission denied)")
    assert not (tmp_path / "o").exists()


# --- ONNX files -------------------------------------------------------------------------------------------


def _onnx_model(path: Path, output: str, inputs=("x_fill", "visible"), metadata: str | None = None) -> Path:
    """A hand-made ONNX model: prediction = x_fill * 0 + ``output`` (a constant: 0.0 or nan)."""
    onnx = pytest.importorskip("onnx")
    pytest.importorskip("onnxruntime")
    from onnx import TensorProto, helper

    from sim.scenario import PREDICTOR_SKELETON

    x = helper.make_tensor_value_info(inputs[0], TensorProto.FLOAT, ["B", "T", "J", "C"])
    vis = helper.make_tensor_value_info(inputs[1], TensorProto.BOOL, ["B", "T", "J"])
    out = helper.make_tensor_value_info("prediction", TensorProto.FLOAT, ["B", "T", "J", "C"])
    nodes = [helper.make_node("Constant", [], ["k"], value=helper.make_tensor("k", TensorProto.FLOAT, [], [0.0])),
             helper.make_node("Constant", [], ["c"], value=helper.make_tensor("c", TensorProto.FLOAT, [], [float(output)])),
             helper.make_node("Mul", [inputs[0], "k"], ["zero"]), helper.make_node("Add", ["zero", "c"], ["prediction"])]
    model = helper.make_model(helper.make_graph(nodes, "g", [x, vis], [out]), opset_imports=[helper.make_opsetid("", 17)])
    import json

    meta = metadata or json.dumps({"frame": "world", "fps": 25.0, "t_obs": 10, "t_pred": 25, "window": 35,
                                   "skeleton": PREDICTOR_SKELETON.to_dict(), "data_mean": [0.0, 0.0, 0.0],
                                   "data_std": [1.0, 1.0, 1.0]})
    helper.set_model_props(model, {"unimask": meta})
    onnx.save(model, str(path))
    return path


def test_an_onnx_model_returning_nan_is_named_by_its_file_where_it_leaves_it(tmp_path):
    from unimask.checkpoints import CheckpointError
    from unimask.export import OnnxPredictor

    model = OnnxPredictor(_onnx_model(tmp_path / "nan.onnx", "nan"))
    x, visible = torch.zeros(1, 35, 22, 3), torch.ones(1, 35, 22, dtype=torch.bool)
    with pytest.raises(CheckpointError, match=r"nan.onnx: the ONNX model returned NaN in its prediction"):
        model(x, visible)
    assert torch.equal(OnnxPredictor(_onnx_model(tmp_path / "zero.onnx", "0.0"))(x, visible), torch.zeros_like(x))


def test_onnx_files_of_the_wrong_kind_fail_when_the_scenario_loads(tmp_path, capsys, scenario):
    pytest.importorskip("onnxruntime")
    garbage = tmp_path / "garbage.onnx"
    garbage.write_bytes(b"not a model")
    renamed = _onnx_model(tmp_path / "renamed.onnx", "0.0", inputs=("poses", "mask"))
    no_meta = _onnx_model(tmp_path / "nometa.onnx", "0.0", metadata="{not json")
    for path, needle in ((garbage, "not an ONNX model ONNX Runtime can run"),
                         (renamed, "the model's inputs are {'poses': 4, 'mask': 3}"),
                         (no_meta, "no readable 'unimask' metadata")):
        assert sim_main(["run", str(scenario), "--set", f"predictor.name={path}", "--out", str(tmp_path / "o")]) == 2
        one_line_error(capsys, str(path), needle)
    assert not (tmp_path / "o").exists()


# --- cross-key rules, cameras, MJCF robots, motion sources ------------------------------------------------


CAM = {"pos": [0.0, 0.0, 1.0], "target": [1.0, 0.0, 1.0]}


@pytest.mark.parametrize(("base", "overrides", "needle"), [
    (HANDOVER, {"robot.ee_site": "grip"}, "ee_site: adapter keys of a robot given by mjcf"),
    (HANDOVER, {"robot.name": "arm7", "robot.gripper_open": 0.04}, "the built-in 'arm7' has its own"),
    (HANDOVER, {"robot.mjcf": "x.xml", "robot.gripper_actuator": "a", "robot.gripper_open": 0.0,
                "robot.gripper_closed": 1.0, "robot.ee_body": "b", "robot.mount_yaw_deg": 30.0},
     "mount_yaw_deg = 30.0 turns the base given by mount_pos"),
    (HANDOVER, {"motion.file": "S5/walking_1.txt"}, "is for a recorded source"),
    (TELEOP, {"motion.distribution": "heldout"}, "needs source 'builtin', name 'reach_handover' and randomize = true"),
    (HANDOVER, {"perception.camera": [{"name": "camera1", **CAM}, CAM]}, "camera names must be unique, got ['camera1', "
                                                                        "'camera1']"),
    (HANDOVER, {"perception.camera": [{"pos": [0.0, 0.0, 1.0], "target": [0.0, 0.0, 1.0]}]}, "target must differ from pos"),
    (HANDOVER, {"perception.camera": [{"name": "a+b", **CAM}]}, "must not contain '+'"),
    (TELEOP, {"teleop.avatar_keypoints": "h1"}, "keypoint table of a humanoid given by avatar_mjcf"),
])
def test_cross_key_rules_the_docs_state_are_checked_at_load(base, overrides, needle):
    import tomllib

    from unimask.config import ConfigError

    with pytest.raises(ConfigError, match="--set") as err:
        parse_scenario(tomllib.loads(base), "s.toml", overrides)
    assert needle in str(err.value)


@pytest.mark.parametrize(("content", "needle"), [
    (None, "is a folder; expected the robot's MJCF (XML) file"),
    ("", "does not load: ParseXML: empty file"),
    ("garbage <<<", "does not load: XML parse error 15: Error=XML_ERROR_PARSING ErrorID=15 (0xf) Line number=1"),
])
def test_an_mjcf_robot_that_is_a_folder_empty_or_not_xml_is_one_line(tmp_path, capsys, content, needle):
    robot = tmp_path / "robot"
    if content is None:
        robot.mkdir()
    else:
        robot = tmp_path / "robot.xml"
        robot.write_text(content)
    path = tmp_path / "h.toml"
    path.write_text(HANDOVER + f'[robot]\nmjcf = "{robot}"\ngripper_actuator = "a"\ngripper_open = 0.0\n'
                               'gripper_closed = 1.0\nee_body = "b"\n')
    assert sim_main(["run", str(path), "--out", str(tmp_path / "o")]) == 2
    one_line_error(capsys, "invalid [robot]", needle)


def test_a_sweep_cells_error_is_blamed_on_the_grid_not_on_set(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text(TELEOP + '[sweep]\ngrid = { "teleop.latency_s" = [0.1, 5.0] }\n')
    assert sim_main(["sweep", str(path), "--out", str(tmp_path / "o")]) == 2
    err = one_line_error(capsys, "[sweep.grid] cell teleop.latency_s=5.0 (on ", "latency_s must be in 0.0 .. 1.0")
    assert "--set" not in err


# --- flags --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("argv", "needle"), [
    (["bench", "--predictor", "nosuch", "--steps", "1"], "--predictor nosuch (--runtime torch): unknown predictor"),
    (["bench", "--workers", "2", "--steps", "1"], "--workers splits --envs N environments over processes; add --envs"),
    (["bench", "--robot", "arm7"], "--robot is for --ik"),
    (["bench", "--ik", "--envs", "2"], "--envs times the Gymnasium environments, --ik the IK alone"),
])
def test_bench_flags_that_need_each_other_are_refused_before_timing(capsys, argv, needle):
    assert sim_main(argv) == 2
    err = one_line_error(capsys, needle)
    assert "--set" not in err


@pytest.mark.parametrize(("argv", "needle"), [
    (["run", "{scenario}", "--data-root", "{missing}"], "argument --data-root: {missing}: no such folder"),
    (["sweep", "{scenario}", "--data-root", "{scenario}"], "argument --data-root: {scenario}: is a file"),
    (["view", "{scenario}", "--seed", "-1"], "argument --seed: must be >= 0, got -1"),
    (["view", "{scenario}", "--speed", "nan"], "argument --speed: must be a finite number, got nan"),
])
def test_folder_seed_and_speed_flags_are_checked_by_argparse(tmp_path, capsys, scenario, argv, needle):
    paths = {"scenario": scenario, "missing": tmp_path / "missing"}
    with pytest.raises(SystemExit, match="2"):
        sim_main([a.format(**paths) for a in argv])
    one_line_error(capsys, needle.format(**paths))


def test_the_plugin_check_of_a_spread_keeps_its_message(tmp_path):
    """CheckedPredictor names the step beside the time in spread() too (the message tests match on)."""
    from sim.predictors import CheckedPredictor, PredictorError
    from unimask.skeleton import h36m_skeleton

    class Bad:
        def reset(self, skeleton, fps, t_pred):
            self.p = skeleton.num_predicted

        def step(self, positions, visible, t):
            return np.zeros((self.p, 3)), np.zeros((25, self.p, 3))

        def spread(self):
            raise RuntimeError(textwrap.dedent("no\nspread"))

    checked = CheckedPredictor(Bad(), "mine:Bad")
    skeleton = h36m_skeleton(22)
    checked.reset(skeleton, 25.0, 25)
    checked.step(np.zeros((skeleton.num_predicted, 3)), np.ones(skeleton.num_predicted, bool), 0.4)
    with pytest.raises(PredictorError, match=r"predictor 'mine:Bad': spread\(\) raised RuntimeError: no at step 1 "
                                             r"\(t = 0.400 s\)$"):
        checked.spread()

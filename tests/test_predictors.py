"""Plug-in predictors: the protocol, how a name resolves, the documented example, and every error path."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sim.predictors import OnlinePredictor, PredictorError, is_plugin, make_plugin
from sim.runner import run_scenario
from sim.scenario import load_scenario
from unimask.online import StreamingPredictor
from unimask.skeleton import h36m_skeleton

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "docs" / "examples"
SHORT = {"handover.timeout_s": 3.0}  # a short episode: enough steps to compare step by step

DELEGATING = '''
from unimask.online import StreamingPredictor


class ZeroVelocity:
    """The built-in zero-velocity predictor, driven through the plug-in protocol."""

    def __init__(self, t_obs=10):
        self.t_obs = t_obs

    def reset(self, skeleton, fps, t_pred):
        self.inner = StreamingPredictor.baseline("zero-velocity", skeleton.num_predicted, self.t_obs, t_pred)
        self.inner.reset(skeleton, fps, t_pred)

    def step(self, positions, visible, t):
        return self.inner.step(positions, visible, t)


class NoStep:
    def reset(self, skeleton, fps, t_pred):
        pass


class WrongShape(ZeroVelocity):
    def step(self, positions, visible, t):
        now, future = super().step(positions, visible, t)
        return now, future[:3]
'''


@pytest.fixture
def plugins(tmp_path, monkeypatch):
    (tmp_path / "my_plugins.py").write_text(DELEGATING)
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path


def _episode(tmp_path, name, overrides=None):
    scenario, _ = load_scenario(ROOT / "scenarios" / "handover.toml",
                                overrides={"predictor.name": name, **SHORT, **(overrides or {})})
    metrics = run_scenario(scenario, 0, tmp_path / name.replace(":", "_"), progress=False)
    return {k: v for k, v in metrics.items() if k not in ("predictor", "versions", "timing")}


def test_the_built_in_streaming_predictor_follows_the_protocol():
    skeleton = h36m_skeleton()
    stream = StreamingPredictor.baseline("zero-velocity", skeleton.num_predicted)
    assert isinstance(stream, OnlinePredictor)
    stream.reset(skeleton, 25.0, 25)
    now, future = stream.step(np.ones((skeleton.num_predicted, 3)), np.ones(skeleton.num_predicted, bool), 0.0)
    assert now.shape == (skeleton.num_predicted, 3) and future.shape == (25, skeleton.num_predicted, 3)
    with pytest.raises(ValueError, match="fps 30.0 \\(built for 25.0\\)"):
        stream.reset(skeleton, 30.0, 25)


def test_a_plug_in_wrapping_zero_velocity_gives_the_built_ins_episode(plugins, tmp_path):
    """The plumbing (frames, rates, reset, shapes) is the built-in's exactly: same metrics, step for step."""
    assert is_plugin("my_plugins:ZeroVelocity") and not is_plugin("zero-velocity")
    plugged = _episode(tmp_path, "my_plugins:ZeroVelocity")
    built_in = _episode(tmp_path, "zero-velocity")
    assert plugged == built_in
    steps = [(tmp_path / d / "steps.csv").read_text() for d in ("my_plugins_ZeroVelocity", "zero-velocity")]
    assert steps[0] == steps[1]


def test_the_documented_example_runs_from_the_command_line(tmp_path):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(EXAMPLES), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run([sys.executable, "-m", "sim.cli", "run", str(ROOT / "scenarios" / "handover.toml"),
                           "--set", 'predictor.name="custom_predictor:Predictor"', "--set", "handover.timeout_s=3",
                           "--set", "predictor.params={window = 6}", "--out", str(tmp_path / "run")],
                          capture_output=True, text=True, env=env, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["predictor"] == "custom_predictor:Predictor"
    # It forecasts: far better than nothing (the 80 ms error of a 5 mm-noise reach is centimetres, not metres).
    assert 0 < metrics["forecast_mm"]["80"] < 150


def test_constant_acceleration_example_extrapolates_a_parabola_exactly():
    sys.path.insert(0, str(EXAMPLES))
    try:
        from custom_predictor import Predictor
    finally:
        sys.path.remove(str(EXAMPLES))
    skeleton = h36m_skeleton()
    p = skeleton.num_predicted
    predictor = Predictor(window=5, damping=1.0)
    predictor.reset(skeleton, 25.0, 10)
    path = lambda t: np.array([1.0 + 2.0 * t, -t**2, 0.5])  # noqa: E731 - x linear, y parabola [m]
    for k in range(6):
        now, future = predictor.step(np.tile(path(k / 25), (p, 1)), np.ones(p, bool), k / 25)
    t = 5 / 25
    assert np.allclose(now, path(t)) and np.allclose(future[-1], path(t + 10 / 25))


@pytest.mark.parametrize("name, message", [
    ("no_such_module_xyz:Predictor", "cannot import module 'no_such_module_xyz'"),
    ("my_plugins:Missing", "module 'my_plugins' has no 'Missing'"),
    ("my_plugins:NoStep", "class NoStep has no step method"),
    ("my_plugins:DELEGATING_NOT", "has no 'DELEGATING_NOT'"),
])
def test_a_bad_plug_in_is_a_one_line_error_before_any_episode(plugins, tmp_path, name, message):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(plugins), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run([sys.executable, "-m", "sim.cli", "run", str(ROOT / "scenarios" / "handover.toml"),
                           "--set", f'predictor.name="{name}"', "--out", str(tmp_path / "run")],
                          capture_output=True, text=True, env=env, cwd=ROOT)
    assert proc.returncode == 2
    assert message in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()  # refused before any work


def test_params_that_do_not_fit_the_constructor_are_refused_at_load(plugins):
    with pytest.raises(ValueError, match="params \\['window'\\] do not fit ZeroVelocity"):
        load_scenario(ROOT / "scenarios" / "handover.toml",
                      overrides={"predictor.name": "my_plugins:ZeroVelocity", "predictor.params": {"window": 3}})


def test_a_wrong_output_shape_names_the_predictor(plugins):
    skeleton = h36m_skeleton()
    predictor = make_plugin("my_plugins:WrongShape")
    predictor.reset(skeleton, 25.0, 25)
    p = skeleton.num_predicted
    with pytest.raises(PredictorError, match="'my_plugins:WrongShape': step\\(\\) returned future of shape"):
        predictor.step(np.zeros((p, 3)), np.ones(p, bool), 0.0)


def test_an_installed_entry_point_names_a_predictor(plugins, tmp_path):
    dist = plugins / "my_plugins-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: my-plugins\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[unimask_sim.predictors]\nmy-zero = my_plugins:ZeroVelocity\n")
    assert is_plugin("my-zero")
    assert _episode(tmp_path, "my-zero") == _episode(tmp_path, "zero-velocity")


def test_checkpoint_streams_share_one_model_per_process_and_keep_their_own_state(tmp_path):
    """Two episodes on the same checkpoint read it once; each has its own stream, and a rewritten file is
    read again (its weights are what the next episode uses)."""
    import shutil

    import torch

    from sim.tasks.perceiver import make_predictor
    from unimask.online import SHIPPED_DIR

    skeleton = h36m_skeleton()
    path = tmp_path / "copy.pt"
    shutil.copy(SHIPPED_DIR / "h36m-world.pt", path)
    first, second = make_predictor(str(path), skeleton), make_predictor(str(path), skeleton)
    assert first.predictor.model is second.predictor.model and first is not second
    fresh = StreamingPredictor.from_checkpoint(path, skeleton=skeleton)
    rng = np.random.default_rng(0)
    poses = rng.normal(0.0, 0.3, (3, skeleton.num_predicted, 3))
    visible = np.ones(skeleton.num_predicted, bool)
    for stream in (first, fresh):
        stream.reset(skeleton, 25.0, 25)
    for k, pose in enumerate(poses):
        shared_now, shared_future = first.step(pose, visible, k / 25.0)
        fresh_now, fresh_future = fresh.step(pose, visible, k / 25.0)
        np.testing.assert_array_equal(shared_future, fresh_future)
    assert not second.latencies_ms  # the other stream saw none of it
    state = torch.load(path, weights_only=True)
    state["model"] = {k: v + 0.01 if v.is_floating_point() else v for k, v in state["model"].items()}
    torch.save(state, path)
    assert make_predictor(str(path), skeleton).predictor.model is not first.predictor.model

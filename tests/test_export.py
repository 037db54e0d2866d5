"""The ONNX export of a checkpoint's network and the onnxruntime runtime (unimask.export): the same output
as torch's within 1e-5 m, streamed and batched as in the testbed; the export cached by content; the
``unimask export`` command and its error paths; ``predictor.runtime`` in scenarios."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

pytest.importorskip("onnxruntime", reason="the onnx extra is not installed: pip install 'unimask-sim[onnx]'")
pytest.importorskip("onnxscript", reason="the onnx extra is not installed: pip install 'unimask-sim[onnx]'")

from sim.cli import main as sim_main  # noqa: E402
from sim.tasks.perceiver import make_predictor  # noqa: E402
from unimask.checkpoints import resolve_checkpoint  # noqa: E402
from unimask.cli import main as unimask_main  # noqa: E402
from unimask.export import CACHE_ENV, OnnxPredictor, cached_onnx  # noqa: E402
from unimask.online import StreamingPredictor, load_checkpoint, load_predictor  # noqa: E402
from unimask.skeleton import h36m_skeleton  # noqa: E402

CHECKPOINT = "h36m-world-fast"


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    """One export per test module, in a cache of its own."""
    path = tmp_path_factory.mktemp("unimask-cache")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv(CACHE_ENV, str(path))
        yield path


def _windows(model, count: int, seed: int = 0):
    T, J = model.config.window, model.skeleton.num_predicted
    rng = np.random.default_rng(seed)
    x = torch.tensor(rng.normal(0.0, 0.3, (count, T, J, 3)))
    visible = torch.tensor(rng.random((count, T, J)) > 0.2)
    visible[:, 10:] = False  # a forecast: 10 observed frames, some joints hidden in them
    return x, visible


def test_onnxruntime_predicts_what_torch_predicts(cache_dir):
    runtime = load_predictor(CHECKPOINT, runtime="onnxruntime")
    torch_predictor = load_predictor(CHECKPOINT)
    assert isinstance(runtime, OnnxPredictor) and not isinstance(torch_predictor, OnnxPredictor)
    for count in (1, 5):  # batch 1 (the control loop) and batched (vector envs)
        x, visible = _windows(torch_predictor.model, count, seed=count)
        got, expected = runtime(x, visible), torch_predictor(x, visible)
        assert got.dtype == expected.dtype == torch.float64
        assert float((got - expected).abs().max()) < 1e-5  # metres
        assert float((got - x)[:, 10:].abs().max()) > 1e-3  # a forecast, not the input held
    short_x, short_visible = x[:, :20], visible[:, :20]  # a shorter window is padded, as by torch
    assert float((runtime(short_x, short_visible) - torch_predictor(short_x, short_visible)).abs().max()) < 1e-5


def test_export_is_cached_by_the_checkpoints_content(cache_dir, tmp_path):
    model, meta = load_checkpoint(CHECKPOINT)
    first = cached_onnx(model, meta)
    stamp = first.stat().st_mtime_ns
    assert cached_onnx(model, meta) == first and first.stat().st_mtime_ns == stamp  # not exported again
    copy = tmp_path / f"{CHECKPOINT}.pt"
    shutil.copy(resolve_checkpoint(CHECKPOINT), copy)
    assert cached_onnx(model, {**meta, "path": str(copy)}) == first  # same bytes, same export
    with copy.open("ab") as f:
        f.write(b"\0")  # other bytes: another checkpoint as far as the cache can tell
    assert cached_onnx(model, {**meta, "path": str(copy)}) != first


def test_streamed_and_batched_as_in_the_testbed(cache_dir):
    skeleton = h36m_skeleton()
    streams = {runtime: [make_predictor(CHECKPOINT, skeleton, runtime=runtime) for _ in range(2)]
               for runtime in ("torch", "onnxruntime")}
    assert isinstance(streams["onnxruntime"][0].predictor, OnnxPredictor)
    rng = np.random.default_rng(3)
    joints = skeleton.num_predicted
    for step in range(12):
        poses = rng.normal(0.0, 0.3, (2, joints, 3))
        visible = rng.random((2, joints)) > 0.2
        for group in streams.values():
            for stream, pose, seen in zip(group, poses, visible):
                stream.observe(pose, seen, step / 25.0)
    torch_out = StreamingPredictor.predict_many(streams["torch"])
    onnx_out = StreamingPredictor.predict_many(streams["onnxruntime"])  # one batched ONNX Runtime call
    for a, b in zip(torch_out, onnx_out):
        assert np.abs(a.future - b.future).max() < 1e-5 and np.abs(a.now - b.now).max() < 1e-5
    with pytest.raises(ValueError, match="differ in predictor"):  # the two runtimes are not batched together
        StreamingPredictor.predict_many([streams["torch"][0], streams["onnxruntime"][0]])


def test_the_exported_file_alone_predicts_what_torch_predicts(tmp_path, capsys):
    """What a robot's code has: the .onnx file, its metadata and the fill; no checkpoint."""
    import onnx
    import onnxruntime

    from unimask.fill import fill_missing

    out = tmp_path / "model.onnx"
    assert unimask_main(["export", CHECKPOINT, "--out", str(out)]) == 0
    assert "at most" in capsys.readouterr().out
    assert not [p for p in tmp_path.iterdir() if ".tmp" in p.name]
    meta = json.loads({p.key: p.value for p in onnx.load(str(out)).metadata_props}["unimask"])
    assert (meta["frame"], meta["t_obs"], meta["t_pred"], meta["window"]) == ("world", 10, 25, 35)
    assert len(meta["predicted_joints"]) == h36m_skeleton().num_predicted
    torch_predictor = load_predictor(CHECKPOINT)
    x, visible = _windows(torch_predictor.model, 3)
    mean, std = torch.tensor(meta["data_mean"]), torch.tensor(meta["data_std"])
    x_fill = fill_missing((x.float() - mean) / std, visible)
    session = onnxruntime.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    got = session.run(None, {"x_fill": x_fill.numpy(), "visible": visible.numpy()})[0]
    assert np.abs(got - torch_predictor(x, visible).numpy()).max() < 1e-5


@pytest.mark.parametrize("args, message", [
    (["no-such-checkpoint", "--out", "{tmp}/m.onnx"], "no such checkpoint"),
    ([CHECKPOINT, "--out", "{tmp}"], "is a folder"),
])
def test_unimask_export_errors(tmp_path, capsys, args, message):
    args = [a.format(tmp=tmp_path) for a in args]
    assert unimask_main(["export", *args]) == 2
    assert message in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_scenario_runtime_key(tmp_path, capsys):
    assert sim_main(["run", "scenarios/handover.toml", "--set", "predictor.runtime=tensorrt",
                     "--out", str(tmp_path / "run")]) == 2
    assert "runtime must be one of 'torch', 'onnxruntime'" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_missing_packages_are_named_before_any_work(monkeypatch):
    import importlib.util

    from sim.scenario import PredictorConfig

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "onnxruntime" else real(name, *a))
    with pytest.raises(ValueError, match=r"needs onnxruntime: pip install 'unimask-sim\[onnx\]'"):
        PredictorConfig(runtime="onnxruntime")


def test_bench_times_both_runtimes_on_the_same_episodes(cache_dir, tmp_path):
    out = tmp_path / "bench.json"
    assert sim_main(["bench", "--predictor", CHECKPOINT, "--steps", "4", "--runtime", "torch", "onnxruntime",
                     "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert set(result["runtimes"]) == {"torch", "onnxruntime"} and result["runtime"] == "torch"
    assert result["step_ms"] == result["runtimes"]["torch"]
    assert all(times["predictor"] > 0 for times in result["runtimes"].values())


def test_an_unwritable_cache_is_named_with_the_fix(monkeypatch, tmp_path):
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("")
    monkeypatch.setenv(CACHE_ENV, str(blocker))  # the cache would have to be a folder under a file
    model, meta = load_checkpoint(CHECKPOINT)
    with pytest.raises(OSError, match=f"cannot keep the ONNX export there.*set {CACHE_ENV}"):
        cached_onnx(model, meta)


def test_cache_folder_follows_xdg(monkeypatch, tmp_path):
    from unimask.export import cache_dir

    monkeypatch.delenv(CACHE_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert cache_dir() == tmp_path / "unimask"
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "mine"))
    assert cache_dir() == tmp_path / "mine"


def test_an_ensemble_is_refused_before_any_work(tmp_path, capsys):
    ensemble = tmp_path / "ensemble.pt"
    assert unimask_main(["ensemble", str(resolve_checkpoint("h36m-world")), str(resolve_checkpoint("h36m-world")),
                         "--out", str(ensemble)]) == 0
    assert unimask_main(["export", str(ensemble), "--out", str(tmp_path / "e.onnx")]) == 2
    assert "an ensemble" in capsys.readouterr().err and not (tmp_path / "e.onnx").exists()
    assert sim_main(["run", "scenarios/handover.toml", "--set", f"predictor.name={ensemble}", "--set",
                     "predictor.runtime=onnxruntime", "--out", str(tmp_path / "run")]) == 2
    assert "is an ensemble" in capsys.readouterr().err and not (tmp_path / "run").exists()


def test_an_exported_file_runs_in_the_testbed_as_the_checkpoint_does(cache_dir, tmp_path):
    """The file shipped to a robot, benchmarked in closed loop: the same episode as the checkpoint's on ONNX
    Runtime (one graph, so the same numbers)."""
    model_file = tmp_path / "fast.onnx"
    assert unimask_main(["export", CHECKPOINT, "--out", str(model_file)]) == 0
    assert isinstance(make_predictor(str(model_file), h36m_skeleton()).predictor, OnnxPredictor)
    metrics = {}
    for name, runtime in ((str(model_file), "torch"), (CHECKPOINT, "onnxruntime")):  # a file ignores runtime
        out = tmp_path / runtime
        assert sim_main(["run", "scenarios/handover.toml", "--set", f"predictor.name={name}", "--set",
                         f"predictor.runtime={runtime}", "--set", "handover.timeout_s=3", "--out", str(out)]) == 0
        metrics[runtime] = json.loads((out / "metrics.json").read_text())
    assert metrics["torch"]["forecast_mm"] == metrics["onnxruntime"]["forecast_mm"]
    assert metrics["torch"]["forecast_mm"]["400"] > 0


def test_onnx_files_that_cannot_serve_are_named(tmp_path, capsys):
    import onnx
    from onnx import TensorProto, helper

    garbage = tmp_path / "garbage.onnx"
    garbage.write_bytes(b"not a model")
    graph = helper.make_graph([helper.make_node("Identity", ["x_fill"], ["prediction"])], "bare",
                              [helper.make_tensor_value_info("x_fill", TensorProto.FLOAT, [1, 35, 22, 3])],
                              [helper.make_tensor_value_info("prediction", TensorProto.FLOAT, [1, 35, 22, 3])])
    bare = tmp_path / "bare.onnx"
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]), str(bare))
    benchmark_frame = tmp_path / "forecast.onnx"
    assert unimask_main(["export", "h36m-forecast", "--out", str(benchmark_frame)]) == 0
    capsys.readouterr()
    for path, message in ((garbage, "not an ONNX model ONNX Runtime can run"), (bare, "no readable 'unimask' metadata"),
                          (benchmark_frame, "frame is 'benchmark'; this use needs 'world'")):
        assert sim_main(["run", "scenarios/handover.toml", "--set", f"predictor.name={path}",
                         "--out", str(tmp_path / "run")]) == 2
        assert message in capsys.readouterr().err
    assert not (tmp_path / "run").exists()

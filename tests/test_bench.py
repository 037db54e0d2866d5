"""``unimask-sim bench`` times the tasks users run, stage by stage; the sim CLI's errors and human export."""

import json

import mujoco
import numpy as np
import pytest

from sim.bench import STAGES, bench_task
from sim.cli import main


@pytest.mark.parametrize("task", ["handover", "teleop"])
def test_bench_times_every_stage_of_the_real_task(task):
    result = bench_task(task, "zero-velocity", steps=8, warmup=2)
    assert result["task"] == task and set(result["step_ms"]) == {*STAGES, "total"}
    step = result["step_ms"]
    assert all(v >= 0 for v in step.values()) and step["physics"] > 0 and step["plan"] > 0
    assert step["total"] >= 0.5 * sum(step[s] for s in STAGES)  # medians of parts vs the median of the whole
    assert result["realtime_factor"] == pytest.approx(40.0 / step["total"], rel=0.01)
    assert {"cpus", "load_1min", "cpu_busy_before", "torch_threads", "busy"} <= set(result["machine"])


def test_bench_runs_episodes_back_to_back_and_times_the_oracle(tmp_path):
    out = tmp_path / "bench.json"
    assert main(["bench", "--predictor", "oracle", "--steps", "120", "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["steps"] == 120 and result["step_ms"]["predictor"] < 1.0
    assert result["episodes"] >= 2  # 135 steps: the oracle's first episode ends (carry and hold) before that


def test_sim_cli_errors_and_human_export(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["dance"])
    assert exit_info.value.code == 2
    out = tmp_path / "human.xml"
    assert main(["human", "--out", str(out)]) == 0
    assert mujoco.MjModel.from_xml_path(str(out)).nq == 0  # the testbed's human: mocap bodies
    assert main(["human", "--jointed", "--out", str(out)]) == 0
    assert mujoco.MjModel.from_xml_path(str(out)).nq == 7 + 4 * 31  # free root + 31 ball joints
    assert main(["bench", "--predictor", "clairvoyant", "--steps", "1"]) == 2
    assert "unknown predictor 'clairvoyant'" in capsys.readouterr().err


def test_the_control_loop_runs_torch_on_one_thread_unless_told(monkeypatch):
    import torch

    from sim.tasks import scene

    before = torch.get_num_threads()
    try:
        for env, expected in ((None, 1), ("2", 2)):
            if env is None:
                monkeypatch.delenv(scene.TORCH_THREADS_ENV, raising=False)
            else:
                monkeypatch.setenv(scene.TORCH_THREADS_ENV, env)
            scene.limit_threads.cache_clear()
            scene.limit_threads()
            assert torch.get_num_threads() == expected
        monkeypatch.setenv(scene.TORCH_THREADS_ENV, "many")
        scene.limit_threads.cache_clear()
        with pytest.raises(ValueError, match="UNIMASK_SIM_TORCH_THREADS must be a positive integer"):
            scene.limit_threads()
    finally:
        scene.limit_threads.cache_clear()
        torch.set_num_threads(before)


def test_bench_envs_reports_batched_against_single_throughput(tmp_path):
    out = tmp_path / "bench.json"
    assert main(["bench", "--predictor", "zero-velocity", "--steps", "5", "--envs", "2", "--json", str(out)]) == 0
    vector = json.loads(out.read_text())["vector"]
    assert vector["envs"] == 2 and vector["env_steps_per_s"] > 0 and vector["single_env_steps_per_s"] > 0
    assert len(vector["round_speedups"]) == vector["rounds"] == 5  # vector and single alternate, round by round
    assert vector["speedup"] == pytest.approx(float(np.median(vector["round_speedups"])), abs=0.01)


def test_bench_spread_times_the_forecast_with_its_spread_against_without_it_interleaved():
    result = bench_task("handover", "h36m-world-handover", steps=3, warmup=1, spread=True)
    spread = result["spread"]
    assert set(spread["plain_ms"]) == set(spread["spread_ms"]) == {*STAGES, "total"}
    assert spread["plain_ms"] == result["step_ms"]  # the plain player is the one the result's medians are of
    assert spread["predictor_ratio"] == round(spread["spread_ms"]["predictor"] / spread["plain_ms"]["predictor"], 2)
    assert spread["total_ratio"] == round(spread["spread_ms"]["total"] / spread["plain_ms"]["total"], 2)
    assert spread["predictor_ratio"] > 1.5  # 8 hypotheses a call against one: the spread really ran


@pytest.mark.parametrize(("predictor", "runtime", "needle"), [
    ("h36m-world", "torch", "--spread: predictor 'h36m-world' gives no calibrated spread to time against its plain "
                            "forecast (params: spread = true, but checkpoint 'h36m-world' has no calibrated spread"),
    ("zero-velocity", "torch", "--spread: predictor 'zero-velocity' gives no calibrated spread"),
    ("h36m-world-handover", ("torch", "onnxruntime"), "--spread times a checkpoint on torch, its spread's only "
                                                      "runtime; got --runtime torch onnxruntime"),
])
def test_bench_spread_is_refused_in_one_line_where_there_is_no_spread_to_time(monkeypatch, predictor, runtime, needle):
    import sim.bench

    monkeypatch.setattr(sim.bench, "_Episodes", None)  # refused before any episode is built or timed
    with pytest.raises(ValueError) as err:
        bench_task("handover", predictor, steps=1, runtime=runtime, spread=True)
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_bench_vector_runs_every_process_on_one_thread_and_records_it():
    import threadpoolctl
    import torch

    from sim.bench import bench_vector

    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        with threadpoolctl.threadpool_limits(2, user_api="blas"):  # a trainer's process, say: not one thread
            result = bench_vector("handover", num_envs=2, steps=3, predictor="zero-velocity", rounds=1)
            blas_after = [p["num_threads"] for p in threadpoolctl.threadpool_info() if p["user_api"] == "blas"]
            assert torch.get_num_threads() == 1 and set(blas_after) == {1}
    finally:
        torch.set_num_threads(before)
    assert (result["threads_per_process"], result["torch_threads"], result["blas_threads"]) == (1, 1, 1)


def test_bench_spread_flag_is_refused_for_a_predictor_without_a_spread_and_with_ik(capsys):
    from sim.cli import main

    assert main(["bench", "--spread", "--ik"]) == 2
    assert "--spread" in capsys.readouterr().err
    assert main(["bench", "--spread", "--predictor", "h36m-world", "--steps", "2"]) == 2
    err = capsys.readouterr().err.strip()
    assert "spread" in err and len(err.splitlines()) == 1

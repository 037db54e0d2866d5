"""``unimask bench``: model latency/throughput per preset, and data-path speed.

Timings are medians (and p99) over repeats after warm-up, on however many threads torch uses
(``torch.get_num_threads()``, reported alongside).
"""

from __future__ import annotations

import time
import warnings
from pathlib import Path

import numpy as np
import torch

from unimask.config import preset
from unimask.masks import forecast_mask
from unimask.model import UniMaskM
from unimask.skeleton import fk_torch, h36m_skeleton

__all__ = ["bench_models", "bench_data", "time_call"]


def time_call(fn, repeats: int, warmup: int = 5) -> np.ndarray:
    """Seconds per call, ``repeats`` samples after ``warmup`` untimed calls."""
    for _ in range(warmup):
        fn()
    samples = np.empty(repeats)
    for i in range(repeats):
        t0 = time.perf_counter()
        fn()
        samples[i] = time.perf_counter() - t0
    return samples


@torch.no_grad()
def bench_models(presets: list[str], repeats: int = 50, t_obs: int = 10, t_pred: int = 25,
                 checkpoints: list[str] = ()) -> dict:
    """Parameters, batch-1 latency p50/p99 [ms], batch-256 throughput [windows/s] and the streaming step
    cost [ms] (one new frame in, reconstruction + forecast out) for each preset (forecast task, S3) and
    for each checkpoint (a file or a shipped name), measured in one run so they compare side by side."""
    skeleton = h36m_skeleton(22)
    window = t_obs + t_pred
    results = {name: _bench_model(UniMaskM(preset(name, window=window), skeleton).eval(), skeleton, t_obs, t_pred,
                                  repeats) for name in presets}
    out = {"threads": torch.get_num_threads(), "presets": results}
    if checkpoints:
        from unimask.online import load_checkpoint

        out["checkpoints"] = {}
        for name in checkpoints:
            model, info = load_checkpoint(name)
            out["checkpoints"][name] = _bench_model(model.eval(), model.skeleton, info["t_obs"], info["t_pred"],
                                                    repeats)
    if "base" in results and "tiny" in results:
        out["base_over_tiny_latency"] = round(results["base"]["latency_ms_p50"] / results["tiny"]["latency_ms_p50"], 2)
    return out


def _bench_model(model: UniMaskM, skeleton, t_obs: int, t_pred: int, repeats: int) -> dict:
    window, joints = t_obs + t_pred, skeleton.num_predicted
    x1, v1 = torch.randn(1, window, joints, 3), forecast_mask(1, t_obs, t_pred, joints)
    lat = time_call(lambda: model(x1, v1), repeats) * 1000
    xb, vb = torch.randn(256, window, joints, 3), forecast_mask(256, t_obs, t_pred, joints)
    big = time_call(lambda: model(xb, vb), max(3, repeats // 10), warmup=1)
    return {
        "params": model.num_parameters(),
        "latency_ms_p50": round(float(np.median(lat)), 3),
        "latency_ms_p99": round(float(np.percentile(lat, 99)), 3),
        "throughput_windows_per_s": round(float(256 / np.median(big)), 1),
        "streaming_step_ms_p50": _streaming_step_ms(model, skeleton, t_obs, t_pred, repeats),
    }


def _streaming_step_ms(model: UniMaskM, skeleton, t_obs: int, t_pred: int, repeats: int) -> float:
    from unimask.online import StreamingPredictor

    stream = StreamingPredictor.from_model(model, t_obs=t_obs, t_pred=t_pred)
    rng = np.random.default_rng(0)
    poses = rng.normal(size=(repeats + 20, skeleton.num_predicted, 3))
    mask = np.ones(skeleton.num_predicted, bool)
    counter = iter(range(10**9))

    def step():
        k = next(counter)
        stream.observe(poses[k % len(poses)], mask, k / 25.0)
        stream.predict()

    return round(float(np.median(time_call(step, repeats, warmup=t_obs)) * 1000), 3)


def bench_data(root: Path | None, batch: int = 4096, repeats: int = 20) -> dict:
    """Batched torch FK throughput [poses/s] (32 joints, float32) and, given the Human3.6M folder, the time
    to load the training split and index all its training windows [s]."""
    skeleton = h36m_skeleton(32)
    rot = torch.linalg.matrix_exp(_skew(torch.randn(batch, 32, 3) * 0.3))
    fk_s = time_call(lambda: fk_torch(skeleton, rot), repeats)
    result = {"threads": torch.get_num_threads(),
              "fk_torch_poses_per_s": round(batch / float(np.median(fk_s)))}
    if root is not None:
        from unimask.data import h36m
        from unimask.data.windows import WindowSource

        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            seqs = h36m.load_split(root, "train")
        t1 = time.perf_counter()
        source = WindowSource.from_sequences(seqs, h36m_skeleton(22), 35, 1)
        t2 = time.perf_counter()
        gen = torch.Generator().manual_seed(0)
        sample_s = time_call(lambda: source.sample(256, 35, gen), repeats)
        result.update({"train_files": len(seqs), "train_windows": int(len(source.starts)),
                       "load_and_fk_s": round(t1 - t0, 2), "index_windows_s": round(t2 - t1, 3),
                       "sample_batch256_ms": round(float(np.median(sample_s)) * 1000, 3)})
    return result


def _skew(v: torch.Tensor) -> torch.Tensor:
    x, y, z = v.unbind(-1)
    zero = torch.zeros_like(x)
    return torch.stack([torch.stack([zero, -z, y], -1), torch.stack([z, zero, -x], -1),
                        torch.stack([-y, x, zero], -1)], -2)

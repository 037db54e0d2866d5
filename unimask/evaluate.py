"""Protocol evaluation: every predictor scored on the same windows and masks in one run.

Tasks (all on protocol test windows, positions in mm, predicted joints only fed to the predictors):
- forecast: observe ``t_obs`` frames, predict ``t_pred``; MPJPE at 80 … 1000 ms.
- occluded: as forecast, each observed joint hidden with probability ``occlusion``.
- completion: as forecast, a fraction ``completion`` of the future patches visible.
- inbetween: ``t_obs`` past frames and one keyframe ``transition`` frames later; mean MPJPE over the
  transition frames.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from unimask import masks
from unimask.baselines import Predictor
from unimask.data import cmu, h36m
from unimask.data.expmap import Sequence
from unimask.data.windows import PROTOCOL_CONTEXT, protocol_windows
from unimask.metrics import HORIZONS_MS, horizon_frames, mpjpe_at, per_frame_mpjpe
from unimask.skeleton import Skeleton, cmu_skeleton, h36m_skeleton, twins

__all__ = ["TASKS", "DATASETS", "EvalSpec", "evaluate", "expand_to_full", "load_test_sequences"]

TASKS = ("forecast", "occluded", "completion", "inbetween")
DATASETS = ("h36m", "cmu", "synthetic", "dynamic_handover")
_FULL_JOINTS = {"h36m": 32, "cmu": 38, "synthetic": 32, "dynamic_handover": 32}
HAND = "R_Wrist_End"  # the right hand's end: the hand that offers (givers) or takes (receivers) the object


@dataclass(frozen=True)
class EvalSpec:
    """What to evaluate. Frame counts at the dataset's 25 Hz."""

    dataset: str = "h36m"
    task: str = "forecast"
    t_obs: int = 10
    t_pred: int = 25
    occlusion: float = 0.2
    completion: float = 0.1
    transition: int = 15
    joints: int | None = None  # scored joints: the full skeleton (default) or only the predicted ones
    seed: int = 0
    fps: float = 25.0
    frame: str = "benchmark"  # "world": root motion kept, windows relative to the reference joint

    def __post_init__(self) -> None:
        if self.dataset not in DATASETS:
            raise ValueError(f"unknown dataset {self.dataset!r}; expected one of {', '.join(DATASETS)}")
        if self.task not in TASKS:
            raise ValueError(f"unknown task {self.task!r}; expected one of {', '.join(TASKS)}")
        if not 0.0 <= self.occlusion <= 1.0 or not 0.0 <= self.completion <= 1.0:
            raise ValueError("occlusion and completion are probabilities in [0, 1]")
        if self.frame not in ("benchmark", "world"):
            raise ValueError(f"unknown frame {self.frame!r}; expected benchmark or world")
        if self.dataset == "dynamic_handover" and self.frame != "world":
            raise ValueError("--dataset dynamic_handover is scored in the world frame (the receivers walk in); "
                             "pass --frame world")
        if self.t_obs > PROTOCOL_CONTEXT:
            raise ValueError(f"t_obs {self.t_obs} exceeds the protocol context of {PROTOCOL_CONTEXT} frames")
        allowed = (_FULL_JOINTS[self.dataset], dataset_skeleton(self.dataset).num_predicted)
        if self.joints is not None and self.frame == "benchmark" and self.joints not in allowed:
            raise ValueError(f"--joints for {self.dataset} must be {allowed[0]} or {allowed[1]}, got {self.joints}")


def dataset_skeleton(dataset: str) -> Skeleton:
    """The predicted-joint skeleton of a dataset."""
    if dataset == "cmu":
        return cmu_skeleton()
    return h36m_skeleton(22)


def scored_joints(spec: EvalSpec, skeleton: Skeleton) -> list[int]:
    if spec.frame == "world":
        return list(range(skeleton.num_predicted))
    full = _FULL_JOINTS[spec.dataset]
    if spec.joints in (None, full):
        return list(range(full))
    if spec.joints == skeleton.num_predicted:
        return list(skeleton.predicted)
    raise ValueError(f"--joints for {spec.dataset} must be {full} or {skeleton.num_predicted}, got {spec.joints}")


def load_test_sequences(dataset: str, root: str | Path | None, seed: int = 0,
                        frame: str = "benchmark", split: str = "test") -> list[Sequence]:
    """The test split in the given frame (built-in synthetic motion needs no root; the real handovers take
    any of their splits, world frame)."""
    if dataset == "dynamic_handover":
        from unimask.data.handover_motion import handover_sequences

        return handover_sequences(root, split)
    if dataset == "h36m":
        return h36m.load_split(root, "test", frame=frame)
    if dataset == "cmu":
        return cmu.load_split(root, "test", frame=frame)
    from unimask.data.synthetic import benchmark_sequences

    return benchmark_sequences(seed=seed, frame=frame)


def expand_to_full(pred: np.ndarray, truth_full: np.ndarray, skeleton: Skeleton, last_observed: int) -> np.ndarray:
    """Predicted joints → the full skeleton: twins copied from their predicted twin, joints that never move
    in the benchmark frame taken from the last observed frame (they are constant, so exact)."""
    full = np.repeat(truth_full[:, last_observed : last_observed + 1], pred.shape[1], axis=1).copy()
    full[:, :, list(skeleton.predicted)] = pred
    for j, twin in twins(skeleton).items():
        full[:, :, j] = full[:, :, twin]
    return full


def _task_mask(spec: EvalSpec, batch: int, skeleton: Skeleton, generator) -> torch.Tensor:
    num_joints = skeleton.num_predicted
    if spec.task == "inbetween":
        return masks.inbetween_mask(batch, spec.t_obs, spec.transition, num_joints)
    visible = masks.forecast_mask(batch, spec.t_obs, spec.t_pred, num_joints)
    if spec.task == "occluded":
        visible = masks.joint_dropout(visible, spec.occlusion, generator)
    if spec.task == "completion":
        visible = masks.completion_mask(batch, spec.t_obs, spec.t_pred, skeleton.partition("S3"), spec.completion,
                                        generator=generator)
    return visible


def _window_slice(spec: EvalSpec) -> slice:
    start = PROTOCOL_CONTEXT - spec.t_obs
    if spec.task == "inbetween":
        return slice(start, start + spec.t_obs + spec.transition + 1)
    return slice(start, PROTOCOL_CONTEXT + spec.t_pred)


def evaluate(spec: EvalSpec, sequences: list[Sequence], predictors: dict[str, Predictor],
             batch_size: int = 512) -> dict:
    """Score every predictor on the same windows and masks.

    Returns:
        The results JSON: dataset, task, horizons, actions, window count and a row per predictor with the
        average over actions and the per-action errors [mm].
    """
    skeleton = dataset_skeleton(spec.dataset)
    joints = scored_joints(spec, skeleton)
    window = _window_slice(spec)
    length = max(PROTOCOL_CONTEXT + spec.t_pred, window.stop)
    per_action = {name: {} for name in predictors}
    hand = {name: {} for name in predictors}  # the right hand's end alone, world frame
    spread_scores = {name: [] for name, p in predictors.items() if hasattr(p, "with_spread")}
    hand_joint = list(skeleton.predicted).index(skeleton.index(HAND)) if spec.frame == "world" else None
    generator = torch.Generator().manual_seed(spec.seed)
    total = 0
    for action in _windows(spec, sequences, length):
        truth = action.windows[:, window]  # (N, T, J_full, 3) [m]; predictors work in metres
        visible = _task_mask(spec, len(truth), skeleton, generator)
        if spec.frame == "world":  # relative to the reference joint in the last observed frame, as in training
            truth = truth - truth[:, spec.t_obs - 1, skeleton.predicted[skeleton.reference_position()]][:, None, None]
        x = torch.from_numpy(truth[:, :, list(skeleton.predicted)]).float()
        total += len(truth)
        past_only = visible.clone()
        past_only[:, spec.t_obs :] = False
        for name, predictor in predictors.items():
            seen = visible if getattr(predictor, "uses_future", True) else past_only
            pred, std = _predict_batched(predictor, x, seen, batch_size)
            if std is not None and spec.task != "inbetween":
                future = slice(spec.t_obs, spec.t_obs + spec.t_pred)
                truth_j = truth[:, future][:, :, list(skeleton.predicted)]
                spread_scores[name].append((truth_j - pred[:, future], std[:, future]))
            if spec.frame == "benchmark":
                scored, target = expand_to_full(pred, truth, skeleton, spec.t_obs - 1), truth
            else:  # the world frame scores the predicted joints only: the others move with the root there
                scored, target = pred, truth[:, :, list(skeleton.predicted)]
            per_action[name][action.action] = _score(spec, scored[:, :, joints], target[:, :, joints]) * 1000.0  # mm
            if hand_joint is not None:
                hand[name][action.action] = _score(spec, scored[:, :, [hand_joint]], target[:, :, [hand_joint]]) * 1000.0
    actions = list(next(iter(per_action.values())).keys())
    result = {
        "dataset": spec.dataset,
        "task": spec.task,
        "actions": actions,
        "windows": total,
        "rows": {name: _averaged(rows, actions) for name, rows in per_action.items()},
    }
    if hand_joint is not None:
        for name, rows in hand.items():
            result["rows"][name]["right_hand"] = _averaged(rows, actions)
    for name, parts in spread_scores.items():
        if parts:
            result["rows"][name]["calibration"] = _calibration_at(spec, parts, hand_joint)
    key = "transition_frames" if spec.task == "inbetween" else "horizons_ms"
    result = {key: [spec.transition] if spec.task == "inbetween" else list(_horizons(spec)), **result}
    extra = {"occluded": {"occlusion": spec.occlusion}, "completion": {"completion_visible": spec.completion}}
    result.update(extra.get(spec.task, {}))
    result["joints"] = len(joints)
    result["frame"] = spec.frame
    return result


def _averaged(rows: dict[str, np.ndarray], actions: list[str]) -> dict:
    return {"average": np.mean([rows[a] for a in actions], 0).round(2).tolist(),
            "per_action": {a: np.round(rows[a], 2).tolist() for a in actions}}


def _windows(spec: EvalSpec, sequences: list[Sequence], length: int):
    """The scored windows per action (real handovers: per role, every 0.2 s of each take)."""
    if spec.dataset == "dynamic_handover":
        from unimask.data.handover_motion import handover_windows

        return handover_windows(sequences, spec.t_obs, length - PROTOCOL_CONTEXT)
    return protocol_windows("cmu" if spec.dataset == "cmu" else "h36m", sequences, length)


def _calibration_at(spec: EvalSpec, parts: list[tuple[np.ndarray, np.ndarray]], hand_joint: int | None) -> dict:
    """Per protocol horizon, how the predictor's Gaussian spread covers the forecast's error on every predicted
    joint axis (and on the right hand's alone): coverage of the 50 % and 90 % intervals, CRPS [mm]."""
    from unimask.hypotheses import calibration

    error = np.concatenate([e for e, _ in parts])
    sigma = np.concatenate([s for _, s in parts])
    out: dict[str, dict] = {"all": {}, "right_hand": {}}
    for h, f in zip(_horizons(spec), horizon_frames(_horizons(spec), spec.fps)):
        for key, joints in (("all", slice(None)), ("right_hand", [hand_joint] if hand_joint is not None else None)):
            if joints is None:
                continue
            scores = calibration(error[:, f - 1, joints], sigma[:, f - 1, joints])
            out[key][str(h)] = {"coverage50": round(scores["coverage50"], 4), "coverage90": round(scores["coverage90"], 4),
                                "crps_mm": round(scores["crps"] * 1000.0, 2)}
    return out


@torch.no_grad()
def _predict_batched(predictor: Predictor, x: torch.Tensor, visible: torch.Tensor,
                     batch_size: int) -> tuple[np.ndarray, np.ndarray | None]:
    """Every frame's prediction, and its standard deviation when the predictor gives one (``with_spread``)."""
    call = getattr(predictor, "with_spread", None)
    outs = [call(x[i : i + batch_size], visible[i : i + batch_size]) if call else
            (predictor(x[i : i + batch_size], visible[i : i + batch_size]), None) for i in range(0, len(x), batch_size)]
    pred = torch.cat([mean for mean, _ in outs]).double().numpy()
    std = None if call is None else torch.cat([s for _, s in outs]).double().numpy()
    if not np.isfinite(pred).all() or (std is not None and not np.isfinite(std).all()):
        raise ValueError(f"predictor {getattr(predictor, 'name', predictor)!r} returned non-finite values")
    return pred, std


def _score(spec: EvalSpec, pred: np.ndarray, truth: np.ndarray) -> np.ndarray:
    if spec.task == "inbetween":
        frames = slice(spec.t_obs, spec.t_obs + spec.transition)
        return np.array([per_frame_mpjpe(pred[:, frames], truth[:, frames]).mean()])
    future = slice(spec.t_obs, spec.t_obs + spec.t_pred)
    return mpjpe_at(pred[:, future], truth[:, future], horizon_frames(_horizons(spec), spec.fps))


def _horizons(spec: EvalSpec) -> tuple[int, ...]:
    """The protocol horizons [ms] that fall within the predicted frames."""
    return tuple(h for h, f in zip(HORIZONS_MS, horizon_frames(HORIZONS_MS, spec.fps)) if f <= spec.t_pred)


def format_table(result: dict) -> str:
    """The results as a text table: one block per predictor, a row per action and the average [mm]."""
    columns = result.get("horizons_ms") or result["transition_frames"]
    unit = "ms" if "horizons_ms" in result else "frames"
    head = f"{'':<24}" + "".join(f"{c:>9}" for c in columns) + f"   ({unit})"
    lines = [
        f"{result['dataset']} · task {result['task']} · {len(result['actions'])} actions · {result['windows']} windows"
        f" · {result['joints']} joints · MPJPE [mm]",
        f"actions: {', '.join(result['actions'])}",
    ]
    for name, row in result["rows"].items():
        lines += ["", f"{name}" + (f" ({row['checkpoint']})" if "checkpoint" in row else ""), head]
        lines += [f"  {a:<22}" + "".join(f"{v:9.1f}" for v in vals) for a, vals in row["per_action"].items()]
        lines.append(f"  {'average':<22}" + "".join(f"{v:9.1f}" for v in row["average"]))
        if "right_hand" in row:
            hand = row["right_hand"]
            lines += [f"  {'right hand, ' + a:<22}" + "".join(f"{v:9.1f}" for v in vals)
                      for a, vals in hand["per_action"].items()]
            lines.append(f"  {'right hand':<22}" + "".join(f"{v:9.1f}" for v in hand["average"]))
    return "\n".join(lines)

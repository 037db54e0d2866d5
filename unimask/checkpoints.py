"""The checkpoint file, in one place: its format, the shipped ones, how a name resolves, the atomic write,
the guarded read, building the model it describes, and ensembles of several.

A checkpoint is a plain dict (``torch.load(..., weights_only=True)``) written by :mod:`unimask.train`: the
weights, the model config, the skeleton, the frame ("benchmark" or "world"), rates and window sizes, the
data it saw, the command that trained it and the code version. Every way a file can fail to be used — it
is missing, truncated, not a checkpoint, lacks a field, or was trained for another skeleton or frame — is
a :class:`CheckpointError` naming the file and the field.

Imports run one way: training, loading (:mod:`unimask.online`), plots and the CLI import this module; it
imports the model and :class:`unimask.ensemble.Ensemble`, which import nothing of these.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import torch

from unimask.config import ModelConfig, model_config_from_dict
from unimask.ensemble import Ensemble
from unimask.fileio import atomic_write
from unimask.model import UniMaskM
from unimask.skeleton import Skeleton

__all__ = ["CHECKPOINT_FORMAT", "CheckpointError", "SHIPPED_DIR", "MODEL_KEYS", "SHARED_KEYS", "resolve_checkpoint",
           "save_checkpoint", "shipped_checkpoints", "read_checkpoint", "load_checkpoint", "model_config_of", "ensemble_payload",
           "build_ensemble"]

SHIPPED_DIR = Path(__file__).resolve().parents[1] / "assets" / "checkpoints"
CHECKPOINT_FORMAT = "unimask-checkpoint/1"
# What building the model needs (besides "model" or "members", the weights).
MODEL_KEYS = ("model_config", "skeleton", "frame", "fps", "t_obs", "t_pred", "window")
# Keys that must agree between ensemble members: they fix what the model reads and returns.
SHARED_KEYS = MODEL_KEYS
# What resuming a run needs from its last.pt.
RESUME_KEYS = ("model", "optimizer", "step", "best_val", "history")
# Per-member provenance kept in an ensemble checkpoint (everything but the weights and the optimiser).
_NOT_PROVENANCE = ("model", "optimizer", "trained", "ema", "best_val")


class CheckpointError(ValueError):
    """A checkpoint that cannot be used as asked; the message names the file and what differs."""


def shipped_checkpoints() -> list[str]:
    return sorted(p.stem for p in SHIPPED_DIR.glob("*.pt"))


def resolve_checkpoint(path_or_name: str | Path) -> Path:
    """A file path, or the name of a shipped checkpoint (e.g. "h36m-forecast")."""
    path = Path(path_or_name).expanduser()
    if path.is_file():
        return path
    shipped = SHIPPED_DIR / f"{path_or_name}.pt"
    if shipped.is_file():
        return shipped
    if path.is_dir():
        raise CheckpointError(f"{path}: is a folder; expected a checkpoint file (e.g. {path / 'best.pt'})")
    raise FileNotFoundError(f"{path}: no such checkpoint; shipped ones: {', '.join(shipped_checkpoints()) or 'none'}")


def save_checkpoint(path: Path, payload: dict) -> None:
    """torch.save through a temporary file and a rename (atomic); the temporary file never outlives a failure."""
    atomic_write(path, lambda tmp: torch.save(payload, tmp))


def read_checkpoint(path_or_name: str | Path, *, require: Iterable[str] = (), device: str = "cpu",
                    unimask_format: bool = True) -> tuple[Path, dict]:
    """The checkpoint's dict, read with ``weights_only=True``; (resolved path, state).

    Args:
        require: keys the caller needs; a missing one is an error naming it.
        unimask_format: the file must carry this project's format tag (False: any dict, e.g. an old file).

    Raises:
        FileNotFoundError: no such file and no such shipped name.
        CheckpointError: truncated, garbage or foreign, or a required key missing.
    """
    path = resolve_checkpoint(path_or_name)
    state = _load(path, device)
    if not isinstance(state, dict):
        raise CheckpointError(f"{path}: holds a {type(state).__name__}; expected a checkpoint dict")
    if unimask_format and state.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not a unimask checkpoint (expected format {CHECKPOINT_FORMAT!r})")
    missing = [key for key in require if key not in state]
    if missing:
        raise CheckpointError(f"{path}: checkpoint lacks {', '.join(map(repr, missing))}; expected a file written "
                              "by `unimask train` or `unimask ensemble`")
    _check_finite_weights(path, state)
    return path, state


def _load(path: Path, device: str) -> object:
    """``torch.load`` of a file, every way it can fail said in words: unreadable, empty, truncated, foreign."""
    try:
        with path.open("rb") as file:
            head = file.read(4)
    except OSError as err:
        raise CheckpointError(f"{path}: cannot read ({err.strerror or err}); expected a readable checkpoint "
                              "file") from None
    if not head:
        raise CheckpointError(f"{path}: the file is empty; expected a checkpoint written by unimask train")
    try:
        return torch.load(path, map_location=device, weights_only=True)
    except Exception as err:  # a truncated or foreign file: say which file, not the unpickler's internals
        reason = str(err).strip().splitlines()[0].split(". ")[0] if str(err).strip() else type(err).__name__
        # torch.save writes a zip archive: one that starts as a zip but does not load was cut short or damaged
        kind = "truncated or damaged" if head == b"PK\x03\x04" else "not a checkpoint file"
        raise CheckpointError(f"{path}: not a loadable checkpoint: {kind} ({type(err).__name__}: "
                              f"{reason[:200]})") from None


def _check_finite_weights(path: Path, state: dict) -> None:
    """Every weight of the model (or of each ensemble member) and its calibrated spread finite: a NaN there
    would come out of every forecast, so it is stopped here, named by the file and the tensor."""
    groups = [("", state.get("model"))] + [(f"members[{k}].", m) for k, m in enumerate(state.get("members") or [])]
    groups.append(("spread.", state.get("spread")))
    for prefix, tensors in groups:
        if not isinstance(tensors, dict):
            continue
        for name, value in tensors.items():
            if isinstance(value, torch.Tensor) and value.is_floating_point() and not torch.isfinite(value).all():
                kind = "NaN" if torch.isnan(value).any() else "inf"
                raise CheckpointError(f"{path}: weight '{prefix}{name}' holds {kind}; every forecast of this model "
                                      "would be non-finite (a diverged training?); expected finite weights")
            if name == "data_std" and isinstance(value, torch.Tensor) and (value <= 0).any():
                raise CheckpointError(f"{path}: weight '{prefix}{name}' (the input's standard deviation) has values "
                                      "<= 0; the model divides by it; expected positive values")


def skeleton_label(skeleton: Skeleton) -> str:
    """E.g. "h36m-22": the tree's name and how many joints a model on it predicts."""
    return f"{skeleton.name}-{skeleton.num_predicted}"


def load_checkpoint(path_or_name: str | Path, *, skeleton: Skeleton | None = None, frame: str | None = None,
                    device: str = "cpu") -> tuple[UniMaskM | Ensemble, dict]:
    """Build the model a checkpoint describes and load its weights (an :class:`Ensemble` for a checkpoint
    written by ``unimask ensemble``).

    Args:
        path_or_name: checkpoint file or shipped name.
        skeleton: if given, must equal the checkpoint's skeleton (the data's).
        frame: if given, must equal the checkpoint's frame ("benchmark" or "world").

    Returns:
        (model in eval mode, the checkpoint's metadata without the weights).
    """
    path, state = read_checkpoint(path_or_name, require=MODEL_KEYS, device=device)
    if "model" not in state and "members" not in state:
        raise CheckpointError(f"{path}: checkpoint lacks 'model' (the weights)")
    ckpt_skeleton = _skeleton_of(path, state)
    if skeleton is not None and (diff := ckpt_skeleton.same_as(skeleton)):
        hint = ("; it is a LaFAN1 inbetweening model: unimask eval --dataset lafan1 --root DIR --task inbetween"
                if state.get("task") == "lafan1-inbetween" else "")
        raise CheckpointError(f"{path}: checkpoint skeleton does not match the one in use: this checkpoint's "
                              f"skeleton is {skeleton_label(ckpt_skeleton)}, the data's is "
                              f"{skeleton_label(skeleton)} ({diff}){hint}")
    if frame is not None and state["frame"] != frame:
        raise CheckpointError(f"{path}: checkpoint was trained in the {state['frame']!r} frame, "
                              f"but this use needs the {frame!r} frame")
    config = model_config_of(path, state)
    weights = state["members"] if "members" in state else [state["model"]]
    members = [UniMaskM(config, ckpt_skeleton) for _ in weights]
    for member, member_weights in zip(members, weights):
        try:
            member.load_state_dict(member_weights)
        except (RuntimeError, TypeError, AttributeError) as err:
            first = str(err).strip().splitlines()[0][:300]
            raise CheckpointError(f"{path}: weights do not fit the recorded model config: {first}") from None
    model = Ensemble(members) if "members" in state else members[0]
    model.to(device).eval()
    meta = {k: v for k, v in state.items() if k not in ("model", "members", "optimizer")}
    meta["path"] = str(path)
    meta["skeleton"] = ckpt_skeleton
    return model, meta


def _skeleton_of(path: Path, state: dict) -> Skeleton:
    try:
        return Skeleton.from_dict(state["skeleton"])
    except (KeyError, TypeError, ValueError) as err:
        raise CheckpointError(f"{path}: field 'skeleton' is malformed ({err}); expected Skeleton.to_dict()") from None


def model_config_of(path: Path, state: dict) -> ModelConfig:
    """The recorded model config; a checkpoint from before an option existed has that option's default."""
    raw = state["model_config"]
    if not isinstance(raw, dict):
        raise CheckpointError(f"{path}: field 'model_config' has a {type(raw).__name__}; expected ModelConfig fields")
    try:
        return model_config_from_dict(raw)
    except (TypeError, ValueError) as err:
        raise CheckpointError(f"{path}: field 'model_config': {err}") from None


# --- ensembles ------------------------------------------------------------------------------------------


def ensemble_payload(paths: list[str | Path], command: str) -> dict:
    """An ensemble checkpoint of the checkpoints at ``paths``, which must agree on ``SHARED_KEYS``.

    Raises:
        CheckpointError: fewer than two members, a member that is itself an ensemble, or a key that differs.
    """
    if len(paths) < 2:
        raise CheckpointError(f"an ensemble needs at least two checkpoints, got {len(paths)}")
    states = []
    for name in paths:
        path, state = read_checkpoint(name, require=(*SHARED_KEYS, "train_config_toml"))
        if "model" not in state:
            raise CheckpointError(f"{path}: not a single-model unimask checkpoint (an ensemble cannot be a member)")
        states.append((path, state))
    (first_path, first), *others = states
    for path, state in others:
        if key := next((k for k in SHARED_KEYS if state[k] != first[k]), None):
            raise CheckpointError(f"{path}: {key!r} differs from {first_path}'s; members must share it")
    return {
        "format": CHECKPOINT_FORMAT,
        **{key: first[key] for key in SHARED_KEYS},
        "members": [state["model"] for _, state in states],
        "member_info": [{"path": str(path), **{k: v for k, v in state.items() if k not in _NOT_PROVENANCE}}
                        for path, state in states],
        "train_command": command,
        "train_config_toml": first["train_config_toml"],
        "data": first.get("data", {}),
        "code_version": first.get("code_version", ""),
        "hardware": "; ".join(sorted({str(state.get("hardware", "")) for _, state in states})),
        "step": max(int(state.get("step", 0)) for _, state in states),
    }


def build_ensemble(paths: list[str | Path], out: str | Path, command: str) -> Path:
    """Write the ensemble of ``paths`` to ``out`` (atomically); returns ``out``."""
    out = Path(out)
    save_checkpoint(out, ensemble_payload(paths, command))
    return out

"""A checkpoint's network as an ONNX model, and ONNX Runtime as the predictor's inference engine.

:meth:`UniMaskM.network` (everything after X_fill: embeddings, transformer, aggregation, Temporal-MLP,
de-normalisation) is exported with torch's ONNX exporter; the fill stays in torch (ONNX has no cumulative
maximum; the fill is a few per cent of a batch-1 call). ONNX Runtime runs the same arithmetic as eager
torch without the overhead between operators: at batch 1 on one thread 1.3-1.9x faster (no faster at
batch 16, where the arithmetic is all), the output equal to within 1e-6 m (``docs/results.md``, "A
faster predictor").

Optional: ``pip install 'unimask-sim[onnx]'`` (onnxruntime, onnx, onnxscript).
"""

from __future__ import annotations

import hashlib
import importlib.util
import io
import json
import logging
import os
import warnings
from contextlib import redirect_stdout
from pathlib import Path

import numpy as np
import torch
from torch import nn

from unimask.checkpoints import CheckpointError
from unimask.fileio import atomic_write
from unimask.fill import fill_missing
from unimask.model import UniMaskM
from unimask.model_predictor import ModelPredictor
from unimask.skeleton import Skeleton, h36m_skeleton

__all__ = ["METADATA_KEYS", "RUNTIMES", "OnnxPredictor", "OnnxUnavailable", "cache_dir", "cached_onnx", "export_onnx", "max_difference",
           "read_metadata", "require_onnx"]

RUNTIMES = ("torch", "onnxruntime")
EXPORT_FORMAT = 2  # of the metadata; part of the cache's file names
CACHE_ENV = "UNIMASK_CACHE_DIR"  # where exported networks are kept (default ~/.cache/unimask)


class OnnxUnavailable(ImportError, ValueError):
    """The ONNX packages are missing. A ValueError too, so that the commands and the scenario checks report
    it as the user's input error it is (one line, exit status 2), with no conversion of their own."""


def require_onnx() -> None:
    """Raise :class:`OnnxUnavailable` with the install command when the ONNX packages are missing."""
    missing = [name for name in ("onnxruntime", "onnx", "onnxscript") if _absent(name)]
    if missing:
        raise OnnxUnavailable(f"the onnxruntime runtime needs {', '.join(missing)}: pip install 'unimask-sim[onnx]'")


def _absent(module: str) -> bool:
    return importlib.util.find_spec(module) is None


class _Network(nn.Module):
    def __init__(self, model: UniMaskM) -> None:
        super().__init__()
        self.model = model

    def forward(self, x_fill: torch.Tensor, visible: torch.Tensor) -> torch.Tensor:
        return self.model.network(x_fill, visible)


def export_onnx(model: UniMaskM, meta: dict, path: str | Path) -> Path:
    """Write ``model``'s network to ``path`` (atomically), inputs ``x_fill`` (B, T, J, C) float32 (filled and
    normalised: :func:`unimask.fill.fill_missing` of ``(x - data_mean) / data_std``) and ``visible`` (B, T, J) bool, output ``prediction`` (B, T, J, C) in
    input units; any batch size. The checkpoint's window, frame, rates and source are in the model's
    metadata (key ``unimask``, JSON)."""
    require_onnx()
    if not isinstance(model, UniMaskM):
        raise CheckpointError(f"{meta.get('path', 'the model')}: an ensemble ({type(model).__name__}); ONNX export "
                              "takes one model (its members have normalisations of their own)")
    T, J, C = model.config.window, model.skeleton.num_predicted, model.config.channels
    example = (torch.zeros(2, T, J, C), torch.ones(2, T, J, dtype=torch.bool))  # batch 2: 1 would be fixed
    batch = torch.export.Dim("batch")
    exporter_log = logging.getLogger("torch.onnx")
    level = exporter_log.level
    exporter_log.setLevel(logging.ERROR)  # it lists the torchvision operators it cannot register
    try:  # quiet: the exporter's progress lines, deprecation warnings of its internals
        with torch.no_grad(), redirect_stdout(io.StringIO()), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            program = torch.onnx.export(_Network(model).eval(), example, dynamo=True, verbose=False,
                                        input_names=["x_fill", "visible"], output_names=["prediction"],
                                        dynamic_shapes=({0: batch}, {0: batch}))
    finally:
        exporter_log.setLevel(level)
    program.model.metadata_props["unimask"] = json.dumps(_portable_meta(model, meta))

    def save_and_read_back(tmp: Path) -> None:  # a file its own reader would refuse is never left at ``path``
        program.save(tmp)
        OnnxPredictor(tmp)

    return atomic_write(path, save_and_read_back)


def _portable_meta(model: UniMaskM, meta: dict) -> dict:
    """What a user of the file alone needs: the windows, the joints and the input's normalisation."""
    skeleton = model.skeleton
    return {"checkpoint": Path(str(meta.get("path", ""))).name, "frame": meta.get("frame"), "fps": meta.get("fps"),
            "t_obs": meta.get("t_obs"), "t_pred": meta.get("t_pred"), "window": model.config.window,
            "channels": model.config.channels,
            "skeleton": skeleton.to_dict(), "predicted_joints": [skeleton.joint_names[j] for j in skeleton.predicted],
            "data_mean": model.data_mean.tolist(), "data_std": model.data_std.tolist(),
            "inputs": "x_fill: (x - data_mean) / data_std with every hidden entry filled as unimask.fill.fill_missing "
                      "does (linear between visible frames of the joint, held before and after them, 0 for a joint "
                      "never visible); x in metres in the skeleton's y-up frame; for the 'world' frame relative to "
                      "the reference joint (predicted_joints[0]) in the last observed frame, as "
                      "unimask.online.StreamingPredictor does; visible: True = observed",
            "output": "prediction: every frame of the window, in x's units and frame", "torch": torch.__version__}


def cache_dir() -> Path:
    """Where exports are kept: ``$UNIMASK_CACHE_DIR``, else ``$XDG_CACHE_HOME/unimask``, else
    ``~/.cache/unimask``."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV]).expanduser()
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache").expanduser() / "unimask"


def cached_onnx(model: UniMaskM, meta: dict) -> Path:
    """The ONNX export of a loaded checkpoint (``load_checkpoint``'s model and meta), made once and kept in
    :func:`cache_dir` under the checkpoint file's content hash, the export's format and torch's version: a
    changed checkpoint, metadata or exporter is exported again."""
    source = Path(meta["path"])
    digest = hashlib.sha256(source.read_bytes()).hexdigest()[:16]
    torch_version = torch.__version__.replace("+", "_")
    path = cache_dir() / "onnx" / f"{source.stem}-{digest}-v{EXPORT_FORMAT}-torch{torch_version}.onnx"
    if path.is_file():
        return path
    try:
        path.parent.mkdir(parents=True, exist_ok=True)  # before the export's 8 s
        return export_onnx(model, meta, path)
    except OSError as err:
        raise OSError(f"{path.parent}: cannot keep the ONNX export there ({err.strerror or err}); set "
                      f"{CACHE_ENV} to a folder you can write") from None


def max_difference(model: UniMaskM, onnx_path: str | Path, windows: int = 16, seed: int = 0) -> float:
    """The largest difference between ONNX Runtime's and torch's output on ``windows`` random forecast
    windows (the first third of the frames observed, one joint in ten hidden among them)."""
    T, J, C = model.config.window, model.skeleton.num_predicted, model.config.channels
    generator = torch.Generator().manual_seed(seed)
    x = model.data_mean + model.data_std * torch.randn(windows, T, J, C, generator=generator)
    visible = torch.rand(windows, T, J, generator=generator) > 0.1
    visible[:, max(1, T // 3):] = False
    with torch.inference_mode():
        expected = model(x, visible)
    got = OnnxPredictor(onnx_path)(x, visible)
    return float((got - expected).abs().max())


METADATA_KEYS = ("frame", "fps", "t_obs", "t_pred", "window", "skeleton", "data_mean", "data_std")


class OnnxPredictor(ModelPredictor):
    """An ONNX model with :func:`export_onnx`'s inputs, output and metadata, run by ONNX Runtime on as many
    threads as torch uses: from the file alone (an exported checkpoint, or a model of your own written to
    the same contract). ``meta`` holds the metadata, its skeleton as a :class:`Skeleton`."""

    name = "model-onnx"

    def __init__(self, onnx_path: str | Path) -> None:
        require_onnx()
        import onnxruntime

        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = torch.get_num_threads()
        options.inter_op_num_threads = 1
        options.log_severity_level = 3  # errors only
        try:
            self.session = onnxruntime.InferenceSession(str(onnx_path), options, providers=["CPUExecutionProvider"])
        except Exception as err:  # onnxruntime raises its own exception types
            raise CheckpointError(f"{onnx_path}: not an ONNX model ONNX Runtime can run ({err})") from None
        meta = read_metadata(onnx_path, self.session.get_modelmeta().custom_metadata_map)
        _check_signature(onnx_path, self.session)
        super().__init__(None, meta)
        self.checkpoint_name = Path(meta.get("checkpoint") or onnx_path).stem
        self._mean, self._std = torch.tensor(meta["data_mean"]), torch.tensor(meta["data_std"])

    def check_use(self, frame: str, skeleton: Skeleton | None = None) -> OnnxPredictor:
        """Itself, if its metadata says ``frame`` and (given) ``skeleton``; else CheckpointError saying what
        differs (as :func:`unimask.checkpoints.load_checkpoint` does for a checkpoint)."""
        path, meta = self.meta["path"], self.meta
        if meta["frame"] != frame:
            raise CheckpointError(f"{path}: the model's frame is {meta['frame']!r}; this use needs {frame!r}")
        if skeleton is not None and (diff := meta["skeleton"].same_as(skeleton)):
            raise CheckpointError(f"{path}: the model's skeleton does not match the one in use ({diff})")
        if int(meta.get("channels", 3)) != 3:
            raise CheckpointError(f"{path}: the model takes {meta['channels']} channels per joint; this use needs "
                                  "positions (3)")
        return self

    def _run(self, x: torch.Tensor, visible: torch.Tensor) -> torch.Tensor:
        """The model on a window; what it returns is checked as it leaves it (shape, finite), so that a model's
        fault is named by its file, not by whatever trips over its output later."""
        path = self.meta["path"]
        x_fill = fill_missing((x - self._mean) / self._std, visible)
        try:
            out = self.session.run(None, {"x_fill": x_fill.numpy(), "visible": visible.numpy()})[0]
        except Exception as err:  # onnxruntime raises its own exception types
            reason = " ".join(str(err).split())[:300]
            raise CheckpointError(f"{path}: ONNX Runtime failed on inputs x_fill {tuple(x_fill.shape)} float32 and "
                                  f"visible {tuple(visible.shape)} bool ({reason})") from None
        if out.shape != tuple(x.shape):
            raise CheckpointError(f"{path}: the model returned prediction of shape {out.shape}; expected "
                                  f"{tuple(x.shape)}, as its input x_fill")
        if not np.isfinite(out).all():
            kind = "NaN" if np.isnan(out).any() else "inf"
            raise CheckpointError(f"{path}: the ONNX model returned {kind} in its prediction")
        return torch.from_numpy(out)


def _check_signature(onnx_path: str | Path, session) -> None:
    """The inputs ``x_fill`` and ``visible`` and the output ``prediction`` that :func:`export_onnx` writes, each
    of rank 4, 3 and 4; CheckpointError names what the file has instead."""
    expected = {"x_fill": 4, "visible": 3}
    found = {i.name: len(i.shape) for i in session.get_inputs()}
    outputs = [o.name for o in session.get_outputs()]
    if found != expected or outputs[:1] != ["prediction"]:
        raise CheckpointError(f"{onnx_path}: the model's inputs are {found or 'none'} and outputs {outputs} (name: "
                              "rank); expected inputs x_fill (B, T, J, C) and visible (B, T, J), output prediction, "
                              "as unimask export writes")


def read_metadata(onnx_path: str | Path, metadata: dict[str, str]) -> dict:
    """The model's ``unimask`` metadata, checked: every key of :data:`METADATA_KEYS`, the skeleton as
    :meth:`Skeleton.to_dict` (or ``"h36m"``), the normalisation one value per channel or per joint and
    channel. Raises CheckpointError naming the file and what is missing or malformed."""
    try:
        meta = json.loads(metadata["unimask"])
    except (KeyError, json.JSONDecodeError) as err:
        raise CheckpointError(f"{onnx_path}: no readable 'unimask' metadata ({type(err).__name__}); expected a "
                              "model written by unimask export, or one with its metadata") from None
    missing = [key for key in METADATA_KEYS if key not in meta]
    if missing:
        raise CheckpointError(f"{onnx_path}: metadata 'unimask' lacks {', '.join(missing)}")
    try:
        skeleton = h36m_skeleton() if meta["skeleton"] == "h36m" else Skeleton.from_dict(meta["skeleton"])
        shape = (skeleton.num_predicted, int(meta.get("channels", 3)))  # 3: positions; LaFAN1's 9: and 6D rotations
        for key in ("data_mean", "data_std"):
            value = np.asarray(meta[key], dtype=np.float32)
            if value.shape not in (shape, shape[1:]) or not np.isfinite(value).all():
                raise ValueError(f"{key} must be finite, {shape} or {shape[1:]}; got shape {value.shape}")
        window, t_obs, t_pred = int(meta["window"]), int(meta["t_obs"]), int(meta["t_pred"])
        if t_obs + t_pred > window or float(meta["fps"]) <= 0:
            raise ValueError(f"t_obs + t_pred ({t_obs} + {t_pred}) exceeds the window ({window}), or fps <= 0")
    except (KeyError, TypeError, ValueError) as err:
        raise CheckpointError(f"{onnx_path}: metadata 'unimask' is malformed: {err}") from None
    return {**meta, "skeleton": skeleton, "window": window, "t_obs": t_obs, "t_pred": t_pred,
            "fps": float(meta["fps"]), "path": str(onnx_path)}

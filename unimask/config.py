"""Model configuration, presets and strict TOML loading into frozen dataclasses.

``load_dataclass`` is generic: any frozen dataclass (nested ones included) can be loaded from a TOML table,
and every mistake — an unknown key, a wrong type, a value a ``__post_init__`` rejects — is a
:class:`ConfigError` naming the file and the dotted key.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, TypeVar, Union

from .fileio import TextFileError, read_text
from .skeleton import PARTITIONS

__all__ = ["ConfigError", "ModelConfig", "PRESETS", "preset", "load_dataclass", "load_toml", "check_range"]

T = TypeVar("T")
TEMPORAL_MLP_INPUTS = ("delta", "motion")
TEMPORAL_MLP_SPATIAL = ("none", "shared", "per_frame")


class ConfigError(ValueError):
    """A configuration that cannot be used; the message names the source file and the key."""


def check_range(name: str, value: float, low: float | None = None, high: float | None = None, unit: str = ""):
    """``value`` if it is a finite number in ``low .. high`` (an end that is None is open); else a ValueError
    "<name> must be ..., got <value>". The one range check of CLI options and config values: NaN and
    infinities never pass (a NaN compares false with every bound, so ``x < low`` alone would let it through).
    """
    unit = f" {unit}" if unit else ""
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    if (low is not None and value < low) or (high is not None and value > high):
        bounds = f"in {low} .. {high}" if low is not None and high is not None else \
            (f">= {low}" if low is not None else f"<= {high}")
        raise ValueError(f"{name} must be {bounds}{unit}, got {value}")
    return value


@dataclass(frozen=True)
class ModelConfig:
    """Architecture of :class:`unimask.model.UniMaskM`.

    Attributes:
        dim: token width D of the encoder and the decoder.
        encoder_depth: transformer blocks in the encoder (0: no encoder).
        decoder_depth: transformer blocks in the decoder (0: no decoder).
        heads: attention heads per block (must divide ``dim``).
        mlp_ratio: hidden width of each block's MLP, as a multiple of ``dim``.
        dropout: dropout probability in the embeddings and the blocks.
        partition: body-part partition of the skeleton, one of S1..S5 (see ``Skeleton.partition``).
        use_pose_decomposition: False = one token per pose (the whole skeleton is one patch).
        use_pose_aggregation: False = each decoded patch token is projected back to its own joints only.
        use_dct: work on DCT coefficients along time (orthonormal DCT-II, inverted on the output).
        use_temporal_mlp: refine the output with residual MLP blocks that mix along time (siMLPe-style).
        temporal_mlp_depth: number of those blocks (read only when ``use_temporal_mlp``).
        temporal_mlp_input: what the Temporal-MLP refines: "delta" (the network's correction only) or
            "motion" (the reference plus the correction, as siMLPe mixes its whole input sequence; this
            gives it a direct path from the observed frames to the predicted ones).
        temporal_mlp_spatial: each Temporal-MLP block also mixes joints and channels after the time mixing,
            as siMLPe's spatial layers do: "none", "shared" (one linear map over J·C for all frames) or
            "per_frame" (one per frame, so each horizon gets its own correction).
        linear_skip_rank: rank of a linear map from the whole filled window to the correction, added to
            the network's (0: none). A linear extrapolation of every joint from every joint's last frames
            beats the tiny transformer at 80 ms; this path gives the model that directly.
        relative_input_gain: also give the network each joint's motion relative to its last visible value,
            times this gain (0: off); normalised poses dwarf a frame's motion, so without it velocities
            reach the network only as small differences of large inputs.
        causal: a token attends only to tokens of its own and earlier frames, and the Temporal-MLP mixes
            only earlier frames into later ones (requires ``use_dct=False``; X_fill still interpolates gaps).
        use_emb_kin: add a learnable embedding per body part (emb_kin) to its tokens.
        window: frames T per input window.
        channels: values C per joint (3 for positions, 6 for 6D rotations, ...).
    """

    dim: int = 512
    encoder_depth: int = 9
    decoder_depth: int = 4
    heads: int = 8
    mlp_ratio: float = 4.0
    dropout: float = 0.1
    partition: str = "S3"
    use_pose_decomposition: bool = True
    use_pose_aggregation: bool = True
    use_dct: bool = True
    use_temporal_mlp: bool = True
    temporal_mlp_depth: int = 4
    temporal_mlp_input: str = "delta"
    temporal_mlp_spatial: str = "none"
    linear_skip_rank: int = 0
    relative_input_gain: float = 0.0
    causal: bool = False
    use_emb_kin: bool = True
    window: int = 35
    channels: int = 3

    def __post_init__(self) -> None:
        positive = ("dim", "heads", "window", "channels")
        for name in positive:
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("encoder_depth", "decoder_depth", "temporal_mlp_depth", "linear_skip_rank"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.dim % self.heads:
            raise ValueError(f"heads ({self.heads}) must divide dim ({self.dim})")
        if self.relative_input_gain < 0:
            raise ValueError(f"relative_input_gain must be >= 0, got {self.relative_input_gain}")
        if self.mlp_ratio <= 0:
            raise ValueError(f"mlp_ratio must be > 0, got {self.mlp_ratio}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout}")
        for name, choices in (("temporal_mlp_input", TEMPORAL_MLP_INPUTS), ("temporal_mlp_spatial", TEMPORAL_MLP_SPATIAL)):
            if getattr(self, name) not in choices:
                raise ValueError(f"{name} must be one of {', '.join(choices)}, got {getattr(self, name)!r}")
        if self.partition not in PARTITIONS:
            raise ValueError(f"partition must be one of {', '.join(PARTITIONS)}, got {self.partition!r}")
        if self.causal and self.use_dct:
            raise ValueError("causal attention needs use_dct=False (DCT coefficients mix all frames)")

    def replace(self, **changes: Any) -> ModelConfig:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


# Options removed from ModelConfig (issue 21: no shipped recipe or paper ablation used them), each with the
# value that leaves the model as it is now. A checkpoint that records one at that value loads; another
# value needs the commit that still had the option, ca88e48, where docs/results.md's experiments with it ran.
REMOVED_MODEL_OPTIONS = {"anchor_observed": False, "temporal_mlp_norm": True}


def model_config_from_dict(raw: dict) -> ModelConfig:
    """A ModelConfig from a checkpoint's record (a field added since has its default; a removed option at
    its neutral value is dropped).

    Raises:
        ValueError: an unknown field, a removed option set to what the code no longer does, a bad value.
    """
    known = {f.name for f in dataclasses.fields(ModelConfig)}
    kept = {}
    for key, value in raw.items():
        if key in REMOVED_MODEL_OPTIONS:
            if value != REMOVED_MODEL_OPTIONS[key]:
                raise ValueError(f"model option {key} = {value!r} was removed; load this checkpoint with commit "
                                 "ca88e48 of unimask-m, which still has it")
        elif key not in known:
            raise ValueError(f"unknown field(s) {key}; expected ModelConfig fields")
        else:
            kept[key] = value
    return ModelConfig(**kept)


PRESETS: dict[str, ModelConfig] = {
    # Parameter counts on the Human3.6M 22-joint skeleton, window 35, channels 3, partition S3.
    # The paper's model, 41.4M: here 42.6M.
    "base": ModelConfig(dim=512, encoder_depth=9, decoder_depth=4, heads=8, dropout=0.1),
    # The paper's light variant, 12.4M: here 11.6M.
    "light": ModelConfig(dim=384, encoder_depth=4, decoder_depth=2, heads=8, dropout=0.1),
    # Real-time on two CPU threads: batch-1 forward (35 frames, 22 joints, S3) median ≈ 3.5 ms against a
    # 5 ms limit (mlp_ratio 4 would take ≈ 4.0-4.4 ms); 0.65M. Measured with torch.set_num_threads(2),
    # torch.inference_mode(), 30 warm-up calls, median of 300:
    #   python -c "import torch,time;from unimask.config import preset;from unimask.model import UniMaskM;
    #   from unimask.skeleton import h36m_skeleton as h;torch.set_num_threads(2);m=UniMaskM(preset('tiny'),h()).eval();
    #   x=torch.randn(1,35,22,3);v=torch.ones(1,35,22,dtype=torch.bool);v[:,10:]=False;ts=[]
    #   with torch.inference_mode():
    #    for i in range(330):t=time.perf_counter();m(x,v);ts.append(time.perf_counter()-t)
    #   print(sorted(ts[30:])[150]*1e3,'ms')"
    "tiny": ModelConfig(dim=128, encoder_depth=2, decoder_depth=2, heads=4, mlp_ratio=2.0, dropout=0.0,
                        temporal_mlp_depth=2),
}


def preset(name: str, **overrides: Any) -> ModelConfig:
    """A preset by name, with fields overridden; the error lists the valid names and fields."""
    if name not in PRESETS:
        raise ConfigError(f"unknown model preset {name!r}; presets: {', '.join(PRESETS)}")
    fields = {f.name for f in dataclasses.fields(ModelConfig)}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise ConfigError(f"unknown ModelConfig field(s) {', '.join(unknown)}; fields: {', '.join(sorted(fields))}")
    try:
        return PRESETS[name].replace(**overrides)
    except ValueError as err:
        raise ConfigError(f"preset {name!r} with {overrides}: {err}") from err


# --- strict TOML loading -----------------------------------------------------------------------------


def _tomllib():
    """tomllib, or ``tomli`` on Python 3.10 (which must then be installed)."""
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover - exercised on Python 3.10 only
        try:
            import tomli as tomllib
        except ImportError as err:
            raise ImportError("reading TOML on Python 3.10 needs the 'tomli' package") from err
    return tomllib


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file (UTF-8); a file that is not UTF-8 or not TOML is a ConfigError naming file and line."""
    tomllib = _tomllib()
    path = Path(path)
    try:
        return tomllib.loads(read_text(path, "TOML file"))
    except TextFileError as err:
        raise ConfigError(str(err)) from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: invalid TOML: {err}") from None


def parse_toml_value(text: str) -> Any:
    """One value in TOML syntax (``0.3``, ``true``, ``[1, 2]``, ``"a"``); anything else is the bare string."""
    tomllib = _tomllib()
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def load_dataclass(cls: type[T], mapping: Mapping[str, Any], source: str, *, prefix: str = "") -> T:
    """Build dataclass ``cls`` from a TOML table, strictly.

    Fields missing from ``mapping`` keep their defaults. Nested dataclass fields take nested tables.
    Integers are accepted for float fields; booleans are never taken for numbers.

    Args:
        cls: a dataclass type.
        mapping: the table, e.g. ``load_toml(path)["model"]``.
        source: where the table came from (a file name), for messages.
        prefix: dotted key of the table itself (e.g. ``"model"``), for messages.

    Raises:
        ConfigError: unknown key (the allowed keys are listed), wrong type (the expected one is named),
            missing required key, or a value rejected by the dataclass's own checks.
    """
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    where = f"[{prefix}]" if prefix else "the top level"
    if not isinstance(mapping, Mapping):
        raise ConfigError(f"{source}: {where} must be a table, got {_toml_type(mapping)}")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = [key for key in mapping if key not in fields]
    if unknown:
        raise ConfigError(f"{source}: unknown key {_dotted(prefix, unknown[0])!r} in {where}; "
                          f"allowed keys: {', '.join(fields)}")
    hints = typing.get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    for name, field in fields.items():
        key = _dotted(prefix, name)
        if name in mapping:
            kwargs[name] = _coerce(mapping[name], hints[name], key, source)
        elif field.default is dataclasses.MISSING and field.default_factory is dataclasses.MISSING:
            raise ConfigError(f"{source}: missing required key {key!r}")
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (ValueError, TypeError) as err:
        raise ConfigError(f"{source}: invalid {where}: {err}") from err


def _dotted(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name


def _toml_type(value: Any) -> str:
    names = {bool: "boolean", int: "integer", float: "float", str: "string", list: "array", dict: "table"}
    return names.get(type(value), type(value).__name__)


def _describe(tp: Any) -> str:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp in (bool, int, float, str):
        return {bool: "boolean", int: "integer", float: "float", str: "string"}[tp]
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in args)
    if origin in (Union, types.UnionType):
        return " or ".join(_describe(a) for a in args if a is not type(None))
    if origin in (tuple, list):
        if origin is tuple and args and args[-1] is not Ellipsis:
            return f"array of {len(args)} ({', '.join(_describe(a) for a in args)})"
        return f"array of {_describe(args[0]) if args else 'values'}"
    if origin is dict:
        return f"table of {_describe(args[1])}" if args else "table"
    if dataclasses.is_dataclass(tp):
        return f"table ({tp.__name__})"
    return getattr(tp, "__name__", str(tp))


def _coerce(value: Any, tp: Any, key: str, source: str) -> Any:
    """Check ``value`` against annotation ``tp``; return it converted (lists → tuples, int → float)."""

    def wrong() -> ConfigError:
        return ConfigError(f"{source}: key {key!r} must be {_describe(tp)}, got {_toml_type(value)} {value!r}")

    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is Any:
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"{source}: key {key!r} must be finite, got {value!r}")
        return value
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise wrong()
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise wrong()
    if tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if not math.isfinite(value):  # TOML has nan and inf; no setting means either
                raise ConfigError(f"{source}: key {key!r} must be a finite float, got {value!r}")
            return float(value)
        raise wrong()
    if tp is str:
        if isinstance(value, str):
            return value
        raise wrong()
    if origin is Literal:
        if any(type(value) is type(a) and value == a for a in args):
            return value
        raise wrong()
    if origin in (Union, types.UnionType):
        for arm in args:
            if arm is type(None):
                continue
            try:
                return _coerce(value, arm, key, source)
            except ConfigError:
                continue
        raise wrong()
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise wrong()
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise wrong()
            return tuple(_coerce(v, a, f"{key}[{i}]", source) for i, (v, a) in enumerate(zip(value, args)))
        item = args[0] if args else Any
        items = [_coerce(v, item, f"{key}[{i}]", source) for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, Mapping):
            raise wrong()
        item = args[1] if args else Any
        return {k: _coerce(v, item, f"{key}.{k}", source) for k, v in value.items()}
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise wrong()
        return load_dataclass(tp, value, source, prefix=key)
    if isinstance(tp, type):
        if isinstance(value, tp):
            return value
        raise wrong()
    raise ConfigError(f"{source}: key {key!r} has an annotation the loader does not support: {tp!r}")

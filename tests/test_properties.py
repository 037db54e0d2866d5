"""Property-based tests of the parsers and of StreamingPredictor's inputs: arbitrary bytes or values give a
valid result or the documented error, never another exception (issue 20). Examples are few and deadlines
off, so that the suite stays fast on CI's two cores."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from unimask.config import ConfigError
from unimask.data import cmu, h36m
from unimask.data.bvh import BVHError, BVHMotion, read_bvh
from unimask.data.expmap import DataError, Sequence

FAST = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    """One folder for the module (pytest removes it); each example writes into its own subfolder."""
    return tmp_path_factory.mktemp("properties")


def _write(root: Path, name: str, data: bytes) -> Path:
    path = Path(tempfile.mkdtemp(dir=root)) / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return path


# --- H3.6M and CMU rows -----------------------------------------------------------------------------------

_NUMBER = st.one_of(st.floats(-10.0, 10.0).map(repr), st.sampled_from(["nan", "inf", "-", "1e400", "x", "", " "]),
                    st.integers(-5, 5).map(str))


def _rows(values_per_row: int):
    """Text of rows that are mostly right: the right count of numbers, sometimes one too few or a bad one."""
    row = st.lists(_NUMBER, min_size=values_per_row - 1, max_size=values_per_row + 1).map(",".join)
    return st.lists(st.one_of(row, st.just(""), st.text(max_size=20)), max_size=6).map(lambda r: "\n".join(r) + "\n")


def _text_or_bytes(text_strategy):
    return st.one_of(text_strategy.map(lambda t: t.encode("utf-8", "surrogatepass")), st.binary(max_size=300))


@FAST
@given(_text_or_bytes(_rows(h36m.VALUES_PER_ROW)))
def test_h36m_rows_parse_or_raise_data_error(work, data):
    path = _write(work, "S5/walking_1.txt", data)
    try:
        sequence = h36m.load_sequence(path)
    except DataError as err:
        assert str(path) in str(err)
        return
    assert isinstance(sequence, Sequence) and sequence.positions.shape[1:] == (32, 3)


@FAST
@given(_text_or_bytes(_rows(cmu.VALUES_PER_ROW)))
def test_cmu_rows_parse_or_raise_data_error(work, data):
    path = _write(work, "test/walking/walking_1.txt", data)
    try:
        sequence = cmu.load_sequence(path)
    except DataError as err:
        assert str(path) in str(err)
        return
    assert sequence.positions.shape[1:] == (38, 3) and sequence.action == "walking"


# --- BVH --------------------------------------------------------------------------------------------------

_VALID_BVH = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT Spine
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Yrotation Xrotation
    End Site
    {
      OFFSET 0 5 0
    }
  }
  JOINT Leg
  {
    OFFSET 3 -10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
  }
}
MOTION
Frames: 2
Frame Time: 0.04
0 90 0 0 0 0 10 20 30 1 2 3
1 90 0 5 0 0 11 21 31 4 5 6
"""
_BVH_WORDS = ["{", "}", "JOINT", "ROOT", "End", "Site", "OFFSET", "CHANNELS", "MOTION", "Frames:", "Frame", "Time:",
              "Xrotation", "Yposition", "Hips", "Spine", "0", "1", "3", "6", "7", "-1", "nan", "1e999", "0.0", "x"]


@st.composite
def _mutated_bvh(draw) -> bytes:
    """A valid file with a few words replaced, deleted or doubled: errors deep inside the grammar."""
    words = _VALID_BVH.replace("\n", " \n ").split(" ")
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(words) - 1))
        action = draw(st.sampled_from(["replace", "delete", "double"]))
        if action == "replace":
            words[i] = draw(st.sampled_from(_BVH_WORDS))
        elif action == "delete":
            del words[i]
        else:
            words.insert(i, words[i])
    return " ".join(words).encode()


@FAST
@given(st.one_of(_mutated_bvh(), st.binary(max_size=400), st.text(max_size=200).map(str.encode)))
def test_bvh_parses_or_raises_bvh_error(work, data):
    path = _write(work, "motion.bvh", data)
    try:
        motion = read_bvh(path)
    except BVHError as err:
        assert str(err).startswith(str(path))
        return
    assert isinstance(motion, BVHMotion) and np.isfinite(motion.positions()).all()


def test_the_unmutated_bvh_reads(work):
    assert read_bvh(_write(work, "motion.bvh", _VALID_BVH.encode())).num_frames == 2


# --- TOML: scenarios and training configs ----------------------------------------------------------------

_TOML_SCALAR = st.one_of(st.integers(-3, 40), st.floats(allow_nan=True, allow_infinity=True, width=32),
                         st.booleans(), st.sampled_from(["", "walk", "h36m-world", "zero-velocity", "teleop", "x/y"]))
_TOML_VALUE = st.one_of(_TOML_SCALAR, st.lists(_TOML_SCALAR, max_size=3))


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, str):
        return '"' + value + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return str(value)


def _document(tables: dict[str, dict]) -> str:
    top = [f"{k} = {_toml(v)}" for k, v in tables.pop("", {}).items()]
    body = [f"[{name}]\n" + "\n".join(f"{k} = {_toml(v)}" for k, v in table.items()) for name, table in tables.items()]
    return "\n".join(top) + "\n" + "\n".join(body) + "\n"


def _tables(sections: dict[str, list[str]]):
    """Documents whose tables are the real sections with real keys (and a stray one) and arbitrary values."""
    def table(keys):
        return st.dictionaries(st.sampled_from([*keys, "stray"]), _TOML_VALUE, max_size=3)

    return st.fixed_dictionaries({}, optional={name: table(keys) for name, keys in sections.items()})


def _scenario_sections() -> dict[str, list[str]]:
    import dataclasses

    from sim.scenario import Scenario

    return {f.name: [g.name for g in dataclasses.fields(f.default_factory)] for f in dataclasses.fields(Scenario)
            if f.name not in ("scenario", "robot", "sweep")}  # robot: MJCF files; sweep: only checked per cell


@FAST
@given(_tables(_scenario_sections()), st.sampled_from(["teleop", "handover", "juggle", 3]))
def test_scenario_values_give_a_scenario_or_a_config_error(work, tables, task):
    from sim.scenario import Scenario, load_scenario

    document = _document({"scenario": {"name": "p", "task": task}, **tables})
    path = _write(work, "scenario.toml", document.encode())
    try:
        scenario, _ = load_scenario(path)
    except ConfigError as err:
        assert str(path) in str(err) or str(err).startswith("[motion]")
        return
    # Accepted: the task was one of the two, and every value the document set is the scenario's, unchanged.
    assert isinstance(scenario, Scenario) and scenario.scenario.task == task in ("teleop", "handover")
    for section, table in tables.items():
        _holds(getattr(scenario, section), table)


def _holds(config, table: dict) -> None:
    """Each key of ``table`` set on ``config`` (a dataclass) to its value: numbers equal, lists as sequences."""
    for key, value in table.items():
        got = getattr(config, key)
        if isinstance(value, list):
            assert [v for v in got] == value, (key, got, value)
        elif isinstance(value, float) and math.isnan(value):
            assert math.isnan(got), (key, got)
        else:
            assert got == value, (key, got, value)


@FAST
@given(_text_or_bytes(st.text(max_size=200)))
def test_arbitrary_scenario_bytes_give_a_config_error(work, data):
    from sim.scenario import load_scenario

    path = _write(work, "scenario.toml", data)
    with pytest.raises(ConfigError, match=str(path)):
        load_scenario(path)  # no [scenario] name and task: never valid


_TRAIN_SECTIONS = {"": ["name", "preset", "seed", "val_every", "log_every", "checkpoint_every_s", "init", "model"],
                   "model": ["dim", "heads", "window", "dropout", "use_dct", "causal"],
                   "optim": ["steps", "lr", "batch_size", "ema_decay"], "data": ["dataset", "t_pred", "frame"],
                   "masks": ["t_obs"]}


@FAST
@given(_tables(_TRAIN_SECTIONS))
def test_train_config_values_give_a_config_or_a_config_error(work, tables):
    from unimask.train import TrainConfig, load_train_config

    model = tables.get("", {}).pop("model", None)
    document = _document(tables) if model is None else f"model = {_toml(model)}\n" + _document(tables)
    path = _write(work, "train.toml", document.encode())
    try:
        cfg = load_train_config(path)
    except ConfigError as err:
        assert str(path) in str(err)
        return
    assert isinstance(cfg, TrainConfig) and cfg.model.window == cfg.window
    for section, table in tables.items():
        _holds(cfg if section == "" else getattr(cfg, section), table)


# --- StreamingPredictor -----------------------------------------------------------------------------------

_J = 22
_COORD = st.one_of(st.floats(-5.0, 5.0), st.sampled_from([math.nan, math.inf, -math.inf, 1e300]))
_POSITIONS = st.one_of(
    st.lists(st.lists(_COORD, min_size=3, max_size=3), min_size=_J, max_size=_J),
    st.lists(st.lists(_COORD, min_size=2, max_size=4), min_size=1, max_size=3),  # wrong shapes
    st.just("not numbers"), st.just([[None, 1, 2]] * _J))
_MASK = st.one_of(st.lists(st.booleans(), min_size=_J, max_size=_J), st.lists(st.booleans(), max_size=3))
_TIME = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.just("soon"), st.just(None))


@FAST
@given(st.lists(st.tuples(_POSITIONS, _MASK, _TIME), min_size=1, max_size=8),
       st.sampled_from(["zero-velocity", "constant-velocity"]))
def test_streaming_predictor_accepts_or_raises_value_error(frames, name):
    from unimask.online import StreamingPredictor

    stream = StreamingPredictor.baseline(name, _J, t_obs=4, t_pred=3)
    accepted, last_t = 0, -math.inf
    for positions, mask, t in frames:
        try:
            stream.observe(positions, mask, t)
        except ValueError:
            continue
        assert math.isfinite(float(t)) and float(t) > last_t  # only finite, increasing times get in
        accepted, last_t = accepted + 1, float(t)
    if not accepted:
        with pytest.raises(RuntimeError, match="before any observe"):
            stream.predict()
        return
    with np.errstate(all="ignore"):  # 1e300 readings may overflow a velocity; shapes still hold
        prediction = stream.predict()
    assert prediction.now.shape == (_J, 3) and prediction.future.shape == (3, _J, 3)

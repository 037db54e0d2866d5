"""Scenarios: strict TOML files that say which task runs on which motion, perception and predictor.

Sections (every key is optional except ``scenario.name`` and ``scenario.task``; the reference with all
keys, types, defaults and ranges is ``docs/scenarios.md``):

- ``[scenario]``: ``name``, ``task`` ("handover" | "teleop"), ``description``, ``seed``, ``control_hz``.
- ``[motion]``: ``source`` ("builtin" | "h36m" | "cmu"), ``name`` (built-in motion), ``params`` (its
  arguments), ``randomize`` (reach_handover: seeded onset, speed and target), ``file`` (a Human3.6M or
  CMU-Mocap exp-map file relative to ``--data-root``), ``start_s``, ``duration_s``, ``smooth_hz`` (low-pass cut-off of a recorded clip, 0 = off),
  ``position`` (x, y) [m].
- ``[perception]``: :class:`sim.tasks.perception.PerceptionConfig`.
- ``[predictor]``: ``name`` (a baseline, a shipped checkpoint or a checkpoint file).
- ``[handover]``: :class:`sim.tasks.handover.HandoverConfig`; ``[teleop]``: :class:`sim.tasks.teleop.TeleopConfig`.
- ``[robot]``: the handover's manipulator: ``name`` ("panda", the default, or "arm7"), or ``mjcf`` (a file)
  with its adapter keys (:class:`RobotConfig`).
- ``[sweep]``: ``seeds`` (how many, from ``scenario.seed`` on) and ``grid``, a table of dotted keys to
  lists of values, e.g. ``"perception.burst_p" = [0.0, 0.3]``.

Errors (unknown keys, wrong types, values out of range, unknown predictors or motions) are
:class:`unimask.config.ConfigError` naming the file, the key and what is allowed.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from sim.assets import DEFAULT_ROBOT, ROBOT_ADAPTERS, RobotAdapter, mjcf_robot
from sim.predictors import check_plugin_params, is_plugin
from sim.tasks.common import BASELINES, PREDICTOR_NAMES
from sim.tasks.handover_config import HandoverConfig
from sim.tasks.perception import PerceptionConfig
from sim.tasks.teleop import TeleopConfig
from unimask.baselines import make_baseline
from unimask.checkpoints import MODEL_KEYS, read_checkpoint, shipped_checkpoints
from unimask.config import ConfigError, check_range, load_dataclass, load_toml
from unimask.data.synthetic import BUILTIN_MOTIONS, Clip, make_clip
from unimask.export import RUNTIMES, OnnxPredictor, require_onnx
from unimask.skeleton import fk, h36m_skeleton, joint_map

# The predictors see Human3.6M's joints (the shipped checkpoints' tree); a clip on another tree is mapped onto it.
PREDICTOR_SKELETON = h36m_skeleton(22)

__all__ = ["SECTIONS", "Scenario", "load_scenario", "parse_scenario", "make_motion", "build_task", "sweep_cells",
           "facing_forward"]


@dataclass(frozen=True)
class ScenarioInfo:
    name: str
    task: Literal["handover", "handover_to_human", "teleop"]
    description: str = ""
    seed: int = 0
    control_hz: float = 25.0

    def __post_init__(self) -> None:
        if not self.name or any(c in self.name for c in "/\\"):
            raise ValueError(f"name must be a non-empty string without slashes, got {self.name!r}")
        check_range("seed", self.seed, 0)
        check_range("control_hz", self.control_hz, 1.0, 500.0, "[Hz]")


RECORDED_FILES = {"h36m": "<subject>/<action>_<take>.txt", "cmu": "<split>/<action>/<action>_<n>.txt",
                  "bvh": "<file>.bvh", "dynamic_handover": "motion_normal_<n>.pkl"}
HANDOVER_SPLITS = ("train", "val", "test", "variation")
# BVH trees whose joints unimask.skeleton.JOINT_ALIASES maps onto Human3.6M's, told apart by joints only
# they have.
BVH_FAMILIES = {"cmu": ("LHipJoint", "LowerBack"), "lafan1": ("LeftToe", "Spine2"), "bandai": ("joint_Root", "UpperArm_L")}


@dataclass(frozen=True)
class MotionConfig:
    source: Literal["builtin", "h36m", "cmu", "bvh", "dynamic_handover"] = "builtin"
    name: str = "reach_handover"
    params: dict[str, Any] = field(default_factory=dict)
    randomize: bool = True
    distribution: Literal["train", "heldout"] = "train"
    file: str = ""
    start_s: float = 0.0
    duration_s: float = 13.5
    position: tuple[float, float] = (0.0, 0.0)
    face_robot: bool = True
    smooth_hz: float = 0.0
    skeleton_map: str = ""
    joint_map: dict[str, str] = field(default_factory=dict)
    up_axis: Literal["y", "z"] = "y"
    scale_m: float = 0.0
    split: str = ""

    def __post_init__(self) -> None:
        if self.source == "builtin" and self.name not in BUILTIN_MOTIONS:
            raise ValueError(f"name {self.name!r} is not a built-in motion; expected one of {', '.join(BUILTIN_MOTIONS)}")
        if self.source == "builtin" and self.file:  # a forgotten source would play the built-in motion instead
            raise ValueError(f"file = {self.file!r} is for a recorded source (source = "
                             f"{' | '.join(map(repr, RECORDED_FILES))}); source 'builtin' plays name = {self.name!r}")
        if self.source != "builtin" and self.params:
            raise ValueError(f"params are a built-in motion's arguments; source {self.source!r} takes none")
        if self.distribution != "train" and not (self.source == "builtin" and self.name == "reach_handover"
                                                 and self.randomize):
            raise ValueError(f"distribution = {self.distribution!r} draws reach_handover's randomised reaches; it needs "
                             f"source 'builtin', name 'reach_handover' and randomize = true")
        if self.source == "dynamic_handover":
            return self._check_dynamic_handover()
        if self.split:
            raise ValueError("split is for source 'dynamic_handover' (the real handover takes)")
        if self.source != "builtin" and not self.file:
            raise ValueError(f"source {self.source!r} needs file = {RECORDED_FILES[self.source]!r} (relative to "
                             "--data-root)")
        if self.start_s < 0 or not 0.5 <= self.duration_s <= 600:
            raise ValueError(f"start_s must be >= 0 and duration_s in 0.5 .. 600 [s], got {self.start_s}, "
                             f"{self.duration_s}")
        if self.source != "bvh" and (self.skeleton_map or self.joint_map or self.scale_m or self.up_axis != "y"):
            raise ValueError("skeleton_map, joint_map, up_axis and scale_m are for source 'bvh'")
        if self.skeleton_map not in ("", "none", *BVH_FAMILIES):
            raise ValueError(f"skeleton_map must be '' (from the file's joint names), 'none' or one of "
                             f"{', '.join(map(repr, BVH_FAMILIES))}, got {self.skeleton_map!r}")
        if self.scale_m < 0:
            raise ValueError(f"scale_m (metres per file unit; 0: guessed from the body's size) must be >= 0, got "
                             f"{self.scale_m}")
        if self.smooth_hz and (self.source == "builtin" or not 0.5 <= self.smooth_hz < 12.5):
            raise ValueError(f"smooth_hz (low-pass cut-off of a recorded clip) must be 0 (off) or in 0.5 .. 12.5 [Hz] "
                             f"with a recorded source (25 fps), got {self.smooth_hz} with source {self.source!r}")


    def _check_dynamic_handover(self) -> None:
        if bool(self.file) == bool(self.split):
            raise ValueError(f"source 'dynamic_handover' needs split (one of {', '.join(HANDOVER_SPLITS)}: seed k plays "
                             f"the split's k-th take) or file = {RECORDED_FILES[self.source]!r}, not both")
        if self.split and self.split not in HANDOVER_SPLITS:
            raise ValueError(f"split must be one of {', '.join(HANDOVER_SPLITS)}, got {self.split!r}")
        if self.skeleton_map or self.joint_map or self.scale_m or self.up_axis != "y":
            raise ValueError("skeleton_map, joint_map, up_axis and scale_m are for source 'bvh'")
        if self.start_s < 0 or not 0.5 <= self.duration_s <= 600:
            raise ValueError(f"start_s must be >= 0 and duration_s in 0.5 .. 600 [s], got {self.start_s}, "
                             f"{self.duration_s}")
        if self.smooth_hz and not 0.5 <= self.smooth_hz < 15.0:
            raise ValueError(f"smooth_hz (low-pass cut-off) must be 0 (off) or in 0.5 .. 15 [Hz] for the 30 fps takes, "
                             f"got {self.smooth_hz}")


@dataclass(frozen=True)
class PredictorConfig:
    name: str = "h36m-world"
    params: dict[str, Any] = field(default_factory=dict)
    runtime: str = "torch"

    def _check_checkpoint_params(self) -> None:
        """A checkpoint takes one parameter, ``spread = true``: its calibrated spread (``unimask calibrate``)."""
        if self.name in PREDICTOR_NAMES or set(self.params) != {"spread"} or self.params["spread"] is not True:
            raise ValueError(f"params: predictor {self.name!r} takes none; only the baselines and plug-ins do "
                             f"({', '.join(BASELINES)}), and a checkpoint takes spread = true")
        if self.runtime != "torch" or Path(self.name).suffix == ".onnx":
            raise ValueError(f"params: spread = true needs the torch runtime and a checkpoint, not {self.name!r} "
                             f"on {self.runtime}")
        _, state = read_checkpoint(self.name, require=MODEL_KEYS)
        if not state.get("spread"):
            raise ValueError(f"params: spread = true, but checkpoint {self.name!r} has no calibrated spread; write "
                             "one with `unimask calibrate CHECKPOINT --root DIR --out FILE`")

    def __post_init__(self) -> None:
        if self.runtime not in RUNTIMES:
            raise ValueError(f"runtime must be one of {', '.join(map(repr, RUNTIMES))}, got {self.runtime!r}")
        if self.runtime == "onnxruntime":
            require_onnx()
        if is_plugin(self.name):
            return check_plugin_params(self.name, self.params)  # imports it: a missing class fails here
        if self.params and self.name in BASELINES:
            make_baseline(self.name, **self.params)  # an unknown or out-of-range parameter fails here
        elif self.params:
            self._check_checkpoint_params()
        if self.name in PREDICTOR_NAMES or self.name in shipped_checkpoints():
            return
        if Path(self.name).suffix == ".onnx" and Path(self.name).is_file():  # an ONNX model: read it now
            OnnxPredictor(self.name).check_use("world")
            return
        if Path(self.name).is_file():  # read now, so a truncated or foreign file fails before any episode
            _, state = read_checkpoint(self.name, require=MODEL_KEYS)
            if self.runtime == "onnxruntime" and "members" in state:
                raise ValueError(f"runtime: {self.name} is an ensemble; the onnxruntime runtime takes one model")
            return
        raise ValueError(f"unknown predictor {self.name!r}; expected one of {', '.join(PREDICTOR_NAMES)}, a shipped "
                         f"checkpoint ({', '.join(shipped_checkpoints())}), a checkpoint file, an ONNX model file "
                         "(unimask export) or a plug-in "
                         "\"module:Class\" (sim.predictors)")


@dataclass(frozen=True)
class RobotConfig:
    """The handover's manipulator: a built-in robot by ``name``, or any MJCF robot by path (``mjcf`` and the
    adapter keys of :func:`sim.assets.mjcf_robot`; the path is relative to the working directory, "~" and
    environment variables expanded). The file is checked when the scenario loads."""

    name: str = ""
    mjcf: str = ""
    gripper_actuator: str = ""
    gripper_open: float | None = None
    gripper_closed: float | None = None
    ee_site: str = ""
    ee_body: str = ""
    ee_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    base_body: str = ""
    finger_bodies: tuple[str, ...] = ()
    velocity_limits: tuple[float, ...] = ()
    mount_pos: tuple[float, float, float] | None = None
    mount_yaw_deg: float = 0.0
    elliptic_friction: bool = True
    gripper_gain_scale: float = 1.0
    finger_solref: tuple[float, float] | None = None
    finger_solimp: tuple[float, float, float] | None = None
    track_feedback: bool = False  # any robot's: joint targets within a lead of the measured joints (RobotAdapter)

    def __post_init__(self) -> None:
        if self.mjcf:
            if self.name:
                raise ValueError(f"give name (a built-in: {', '.join(ROBOT_ADAPTERS)}) or mjcf (a file), not both")
            if self.gripper_open is None or self.gripper_closed is None or not self.gripper_actuator:
                raise ValueError("mjcf needs gripper_actuator, gripper_open and gripper_closed (its control values)")
            self.adapter  # load and check the file now, before any work  # noqa: B018
        elif self.name not in ("", *ROBOT_ADAPTERS):
            raise ValueError(f"name must be one of {', '.join(ROBOT_ADAPTERS)}, got {self.name!r}")
        elif set_keys := [f.name for f in dataclasses.fields(self) if f.name not in ("name", "mjcf", "track_feedback")
                          and getattr(self, f.name) != f.default]:  # a built-in has its own: they would be ignored
            raise ValueError(f"{', '.join(set_keys)}: adapter keys of a robot given by mjcf (a file); the built-in "
                             f"{self.name or DEFAULT_ROBOT!r} has its own; give mjcf = FILE or leave them out")
        if self.track_feedback:
            self.adapter  # checked now: the robot must declare velocity limits  # noqa: B018

    @functools.cached_property
    def adapter(self) -> RobotAdapter:
        """The robot's adapter (the built-in's, or the file's, checked)."""
        if not self.mjcf:
            return dataclasses.replace(ROBOT_ADAPTERS[self.name or DEFAULT_ROBOT], track_feedback=self.track_feedback)
        keys = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name not in ("name", "mjcf")}
        return mjcf_robot(self.mjcf, **keys)  # every other key is one of mjcf_robot's


@dataclass(frozen=True)
class SweepConfig:
    seeds: int = 1
    grid: dict[str, list] = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_range("seeds", self.seeds, 1, 10000)
        for key, values in self.grid.items():
            if not values:
                raise ValueError(f"grid key {key!r} needs at least one value")


@dataclass(frozen=True)
class Scenario:
    scenario: ScenarioInfo
    motion: MotionConfig = field(default_factory=MotionConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    predictor: PredictorConfig = field(default_factory=PredictorConfig)
    handover: HandoverConfig = field(default_factory=HandoverConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    teleop: TeleopConfig = field(default_factory=TeleopConfig)
    sweep: SweepConfig = field(default_factory=SweepConfig)

    @property
    def name(self) -> str:
        return self.scenario.name


# The scenario sections that overrides and sweep grids may name (as "<section>.<key>").
SECTIONS = ("motion", "perception", "predictor", "handover", "teleop", "scenario", "robot")


def parse_scenario(data: dict, source: str, overrides: dict[str, Any] | None = None,
                   overrides_from: str = "--set") -> tuple[Scenario, dict]:
    """Validate a scenario table (after applying dotted-key ``overrides``); returns (scenario, resolved table).
    An error that only the overrides cause is blamed on them, as ``overrides_from`` ("--set", or
    "[sweep.grid] cell" for a sweep's cell) with the key and value."""
    original, data = data, copy.deepcopy(data)
    for key, value in (overrides or {}).items():
        section, _, name = key.partition(".")
        if section not in (*SECTIONS, "sweep") or not name or "." in name:
            raise ConfigError(f"{source}: override {key!r} must be '<section>.<key>' with section one of "
                              f"{', '.join(SECTIONS)}, sweep")
        table = data.setdefault(section, {})
        if not isinstance(table, dict):
            raise ConfigError(f"{source}: [{section}] must be a table")
        table[name] = value
    try:
        scenario = load_dataclass(Scenario, data, source)
    except ConfigError as err:
        raise _blamed_on_set(err, original, source, overrides or {}, overrides_from) from None
    if scenario.scenario.task == "handover_to_human" and scenario.motion.source != "dynamic_handover":
        raise ConfigError(f"{source}: task 'handover_to_human' needs 'motion.source' = 'dynamic_handover' (recorded "
                          f"receivers), got {scenario.motion.source!r}")
    if scenario.scenario.task == "handover" and scenario.motion.source in ("cmu", "bvh"):
        raise ConfigError(f"{source}: 'motion.source' = {scenario.motion.source!r} runs in teleop only: the "
                          "handover needs a clip on the Human3.6M tree (source 'builtin' or 'h36m'), whose hand "
                          "joints it grasps at")
    if scenario.motion.source == "dynamic_handover":
        _check_real_handover(scenario, source)
    for key in scenario.sweep.grid:  # each grid key must name a real field; values are checked per cell
        section, _, name = key.partition(".")
        allowed = {f.name for f in dataclasses.fields(type(getattr(scenario, section, None)))} \
            if section in SECTIONS else set()
        if name not in allowed:
            raise ConfigError(f"{source}: [sweep.grid] key {key!r} is not a scenario key; use '<section>.<key>' "
                              f"with section one of {', '.join(SECTIONS)}")
    return scenario, data


def _blamed_on_set(err: ConfigError, original: dict, source: str, overrides: dict[str, Any],
                   overrides_from: str = "--set") -> ConfigError:
    """The error, blamed on the overrides (``--set``, or a sweep's grid cell) when the file alone is valid: on
    the override whose key the message names (or on all of them), with its value."""
    if not overrides:
        return err
    try:
        load_dataclass(Scenario, original, source)
    except ConfigError:
        return err  # the file's own error
    reason = str(err).removeprefix(f"{source}: ")
    named = [k for k in overrides if k in reason]  # 'handover.timeout_s'
    in_table = [k for k in overrides if f"[{k.partition('.')[0]}]" in reason]  # "invalid [predictor]: ..."
    blamed = named or in_table or list(overrides)
    if overrides_from == "--set":  # each one is an option of its own: --set a=1, --set b=2
        named = ", ".join(f"--set {k}={overrides[k]!r}" for k in blamed)
    else:
        named = f"{overrides_from} " + ", ".join(f"{k}={overrides[k]!r}" for k in blamed)
    return ConfigError(f"{named} (on {source}): {reason}")


def _check_real_handover(scenario: Scenario, source: str) -> None:
    """The real handover takes run in the handover tasks, and the scenario's seed must name a take of its split."""
    if scenario.scenario.task == "teleop":
        raise ConfigError(f"{source}: 'motion.source' = 'dynamic_handover' runs in task 'handover' (its givers) or "
                          "'handover_to_human' (its receivers), not 'teleop'")
    # The seed itself; a sweep's range is checked by the sweep before it starts (a cell's resolved scenario
    # keeps the sweep's seeds, and must load again).
    check_seed(scenario, scenario.scenario.seed, source, f"'scenario.seed' = {scenario.scenario.seed}")


def check_seed(scenario: Scenario, seed: int, source: str, what: str = "") -> None:
    """A seed the scenario can play: with the real handover takes' ``split``, seed k plays the split's k-th take."""
    from unimask.data.dynamic_handover import SPLITS

    split = scenario.motion.split
    if scenario.motion.source == "dynamic_handover" and split and not 0 <= seed < len(SPLITS[split]):
        raise ConfigError(f"{source}: {what or f'seed {seed}'} names takes past the end of split {split!r}, which has "
                          f"{len(SPLITS[split])} (seed k plays its k-th take)")


def scenario_toml(scenario: Scenario, seed: int | None = None, comment: str = "") -> str:
    """``scenario`` as TOML with every default made explicit (and ``seed`` as its seed), so that the file
    loads back to the same scenario and ``unimask-sim run FILE`` repeats the episode."""
    import tomli_w

    if seed is not None:
        scenario = dataclasses.replace(scenario, scenario=dataclasses.replace(scenario.scenario, seed=seed))
    header = "".join(f"# {line}\n" for line in comment.splitlines())
    return header + tomli_w.dumps(_toml_ready(dataclasses.asdict(scenario)))


def _toml_ready(value):
    """TOML has no null: keys whose value is None are left out (their default is None)."""
    if isinstance(value, dict):
        return {k: _toml_ready(v) for k, v in value.items() if v is not None}
    if isinstance(value, (list, tuple)):
        return [_toml_ready(v) for v in value]
    return value


def load_scenario(path: str | Path, overrides: dict[str, Any] | None = None) -> tuple[Scenario, dict]:
    """Read and validate a scenario file; returns (scenario, resolved table)."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{path}: is a folder; expected a scenario TOML file (e.g. scenarios/handover.toml)")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such scenario file")
    data = load_toml(path)
    if not data:
        raise ConfigError(f"{path}: the file is empty; a scenario needs at least [scenario] name and task "
                          "(docs/scenarios.md)")
    return parse_scenario(data, str(path), overrides)


def sweep_cells(scenario: Scenario) -> list[tuple[dict[str, Any], int]]:
    """Every (overrides, seed) of the sweep: the grid's cartesian product times ``sweep.seeds`` seeds."""
    import itertools

    keys = list(scenario.sweep.grid)
    seeds = range(scenario.scenario.seed, scenario.scenario.seed + scenario.sweep.seeds)
    combos = itertools.product(*(scenario.sweep.grid[k] for k in keys)) if keys else [()]
    return [(dict(zip(keys, combo)), seed) for combo in combos for seed in seeds]


# --- motion and task ---------------------------------------------------------------------------------


def make_motion(scenario: Scenario, seed: int, data_root: str | Path | None = None) -> Clip:
    """The scenario's clip for ``seed`` (built-in, optionally randomised, or a Human3.6M file)."""
    motion = scenario.motion
    if motion.source == "builtin":
        params = dict(motion.params)
        params.setdefault("seed", seed)
        params.setdefault("duration", motion.duration_s)
        if motion.name == "reach_handover":
            if scenario.scenario.task == "handover":
                params.setdefault("hand", scenario.handover.hand)
            if motion.randomize:  # onset and speed drawn from the seed; the target is drawn by the generator
                for key, value in _reach_draws(seed, motion.distribution).items():
                    params.setdefault(key, value)
        try:
            return make_clip(motion.name, **params)
        except (ValueError, TypeError) as err:
            raise ConfigError(f"[motion] {motion.name} with params {params}: {err}") from err
    if motion.source == "dynamic_handover":
        return _handover_take(scenario, seed, data_root)
    return _recorded_motion(motion, data_root)


def _handover_take(scenario: Scenario, seed: int, data_root: str | Path | None) -> Clip:
    """The take's giver (the human of the human-to-robot handover; the receiver for ``handover_to_human``, whole),
    fitted onto the Human3.6M tree, cut and
    smoothed as ``[motion]`` says. The dataset's frame is kept (the giver faces +x, where the receiver was),
    so the robot takes the receiver's side. The giver's motion ends at the recorded receiver's first contact
    and holds that pose: what the giver's hand does afterwards is the recorded receiver pulling the object
    away, which the robot does not do (Handover-Sim's recorded humans hold their last frame the same way)."""
    from sim.clips import load_handover_take, smooth_clip

    motion = scenario.motion
    path = _recorded_path(motion, data_root) if motion.file else _split_take(motion.split, seed, data_root)
    giver = scenario.scenario.task == "handover"
    clip = load_handover_take(path, "giver" if giver else "receiver")
    if motion.smooth_hz:
        clip = smooth_clip(clip, motion.smooth_hz)
    contact = int(round(clip.events["contact"] * clip.fps))
    first, last = _cut(motion, clip, contact + 1, path, "the recorded contact") if giver else \
        _cut(motion, clip, clip.num_frames, path, "the end")
    events = {k: v - first / clip.fps for k, v in clip.events.items()}
    return dataclasses.replace(clip, local_rot=clip.local_rot[first:last].copy(), root_pos=clip.root_pos[first:last],
                               events=events)


def check_takes(scenario: Scenario, seeds: list[int], data_root: str | Path | None) -> None:
    """Read every take the seeds will play (1 ms a take), so a missing, truncated or hostile file fails before
    any work is done or written; nothing for the other motion sources."""
    from unimask.data.dynamic_handover import read_take

    motion = scenario.motion
    if motion.source != "dynamic_handover":
        return
    check_seed(scenario, max(seeds), "sweep", f"seeds {min(seeds)}..{max(seeds)} ('scenario.seed', 'sweep.seeds')")
    for seed in seeds if motion.split else seeds[:1]:
        read_take(_split_take(motion.split, seed, data_root) if motion.split else _recorded_path(motion, data_root))


def _split_take(split: str, seed: int, data_root: str | Path | None) -> Path:
    """Seed k of a split: the split's k-th take under ``--data-root``."""
    from unimask.data.dynamic_handover import SPLITS

    if data_root is None:
        raise ConfigError("[motion] source 'dynamic_handover' needs --data-root, e.g. --data-root "
                          "~/datasets/dynamic_handover/data/whole_motions (README, Datasets)")
    names = SPLITS[split]
    if not 0 <= seed < len(names):
        raise ConfigError(f"[motion] split {split!r} has {len(names)} takes; seed {seed} names none (seed k plays "
                          "the k-th take)")
    path = Path(data_root).expanduser() / names[seed]
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such take (split {split!r}, seed {seed}); fetch the dataset as the "
                                "README's Datasets section says")
    return path


def _reach_draws(seed: int, distribution: str) -> dict[str, Any]:
    """Seeded reach timing. "train": onset 0.5–2 s, speed 0.8–1.25, a direct reach: what the shipped
    checkpoints were co-trained on. "heldout": onset 0.5–2 s, speed outside that range (0.65–0.8 or
    1.25–1.5), and a third each of direct reaches, reaches that pause part-way (0.3–0.8 s at 30–60 % of the
    way) and reaches that pause, are withdrawn to rest and offered again."""
    rng = np.random.default_rng([seed, 7])
    draws: dict[str, Any] = {"reach_start": float(rng.uniform(0.5, 2.0))}
    if distribution == "train":
        return {**draws, "speed": float(rng.uniform(0.8, 1.25))}
    slow = bool(rng.integers(2))
    draws["speed"] = float(rng.uniform(0.65, 0.8) if slow else rng.uniform(1.25, 1.5))
    kind = int(rng.integers(3))  # 0 direct, 1 hesitant, 2 withdrawn and re-offered
    hesitation, fraction = float(rng.uniform(0.3, 0.8)), float(rng.uniform(0.3, 0.6))
    if kind:
        draws.update(hesitation=hesitation, hesitation_fraction=fraction, withdraw=kind == 2)
    return draws


def _recorded_motion(motion: MotionConfig, data_root: str | Path | None) -> Clip:
    from sim.clips import load_cmu_clip, load_h36m_clip, smooth_clip

    path = _recorded_path(motion, data_root)
    clip = _bvh_motion(motion, path) if motion.source == "bvh" else \
        (load_h36m_clip if motion.source == "h36m" else load_cmu_clip)(path)
    if motion.smooth_hz:  # the whole take, so that the cut's edges are filtered like its middle
        clip = smooth_clip(clip, motion.smooth_hz)
    first, last = _cut(motion, clip, clip.num_frames, path, "the end")
    root = clip.root_pos[first:last].copy()
    root[:, [0, 2]] -= root[0, [0, 2]]  # start on the scenario's position, keep the height
    clip = dataclasses.replace(clip, local_rot=clip.local_rot[first:last].copy(), root_pos=root)
    return facing_forward(clip, motion.joint_map) if motion.face_robot else clip


def _cut(motion: MotionConfig, clip: Clip, end: int, path: Path, what: str) -> tuple[int, int]:
    """The frames [first, last) that ``[motion] start_s`` and ``duration_s`` keep of ``clip``, ending by frame
    ``end`` (``what`` names that frame for the error)."""
    first = int(round(motion.start_s * clip.fps))
    last = min(end, first + int(round(motion.duration_s * clip.fps)))
    if last - first < 2:
        raise ConfigError(f"[motion] start_s = {motion.start_s} is past {what} of {path} ({end / clip.fps:.2f} s)")
    return first, last


def _recorded_path(motion: MotionConfig, data_root: str | Path | None) -> Path:
    """The recorded file: ``file`` under ``--data-root`` (a BVH file may also be given by an absolute path)."""
    dataset, example_root = {"h36m": ("Human3.6M", "~/datasets/mocap/h3.6m/dataset"),
                             "cmu": ("CMU-Mocap", "~/datasets/mocap/cmu"),
                             "bvh": ("BVH", "~/datasets/lafan1"),
                             "dynamic_handover": ("handover take",
                                                  "~/datasets/dynamic_handover/data/whole_motions")}[motion.source]
    file = Path(motion.file).expanduser()
    if data_root is None and not (motion.source == "bvh" and file.is_absolute()):
        raise ConfigError(f"[motion] source {motion.source!r} (file {motion.file!r}) needs --data-root, e.g. "
                          f"--data-root {example_root}")
    path = file if file.is_absolute() else Path(data_root).expanduser() / file
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such {dataset} file ([motion] file = {motion.file!r} under --data-root)")
    return path


def _bvh_motion(motion: MotionConfig, path: Path) -> Clip:
    """A BVH file as a clip on its own tree, named by its family (for the joint aliases), with the user's
    ``joint_map`` in ``meta``; a tree that cannot be mapped onto the predictors' joints is an error."""
    from sim.clips import bvh_clip
    from unimask.data.bvh import read_bvh

    bvh = read_bvh(path, scale=motion.scale_m or None)
    names = set(bvh.skeleton.joint_names)
    family = motion.skeleton_map or next((f for f, marks in BVH_FAMILIES.items() if names.issuperset(marks)), "none")
    try:
        clip = bvh_clip(bvh, f"bvh_{path.stem}", motion.up_axis, family="" if family == "none" else family)
        joint_map(clip.skeleton, PREDICTOR_SKELETON, motion.joint_map)
    except ValueError as err:
        raise ConfigError(f"[motion] file {path} (skeleton_map {family!r}): {err}; map them with [motion] joint_map "
                          f"= {{ <Human3.6M joint> = \"<file joint>\" }}; the file's joints: "
                          f"{', '.join(bvh.skeleton.joint_names)}") from None
    return dataclasses.replace(clip, meta={**clip.meta, "source": str(path), "joint_map": dict(motion.joint_map)})


def facing_forward(clip: Clip, aliases: dict[str, str] | None = None) -> Clip:
    """The clip turned about the vertical so that its first frame faces the skeleton's +z, which the scene
    places towards the robot (the built-in motions start that way). Facing: the horizontal normal of the
    line between the hips (on another tree, the joints that stand for Human3.6M's hips)."""
    sk = clip.skeleton
    first = fk(sk, clip.local_rot[0], clip.root_pos[0])
    hips = joint_map(sk, PREDICTOR_SKELETON, aliases)[[PREDICTOR_SKELETON.index(n) for n in ("LeftUpLeg", "RightUpLeg")]]
    across = first[hips[0]] - first[hips[1]]
    forward = np.cross(across, [0.0, 1.0, 0.0])
    heading = float(np.arctan2(forward[0], forward[2]))
    c, s = np.cos(-heading), np.sin(-heading)
    turn = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])  # rotation by -heading about y
    local = clip.local_rot.copy()
    local[:, 0] = turn @ local[:, 0]
    return dataclasses.replace(clip, local_rot=local, root_pos=clip.root_pos @ turn.T)


# Where a real giver's hand end at the recorded contact is put: 0.60 m in front of the built-in robots' mount
# (x 1.10 m), on its centre line. The object is then about 0.5 m in front of the mount at the giver's hand height
# (about 1.2 m, 0.45 m above the table): in the Panda's reach, 0.2 m beyond its ready pose (ready_m).
HANDOVER_POINT_XY = (0.50, 0.0)


def giver_position(clip: Clip, offset: tuple[float, float] = (0.0, 0.0)) -> tuple[float, float]:
    """(x, y) of the clip's origin [m] that puts its recorded handover point (``meta["handover_point"]``, skeleton
    frame) at :data:`HANDOVER_POINT_XY`, shifted by ``offset`` ([motion] position)."""
    return _origin_putting(clip.meta["handover_point"], HANDOVER_POINT_XY, offset, turned=False)


# Robot-to-human: the recorded object's first position is put at the built-in robots' ready pose (0.30 m in
# front of the mount at x 1.10 m), where the robot holds the object out; the take is turned by 180 deg, so the
# receiver walks in from -x towards the robot, as towards the giver.
RECEIVER_OBJECT_XY = (0.80, 0.0)


def receiver_position(clip: Clip, offset: tuple[float, float] = (0.0, 0.0)) -> tuple[float, float]:
    """(x, y) of a receiver clip's origin [m], turned 180 deg, that puts the take's first object position
    (``meta["object_start"]``) at :data:`RECEIVER_OBJECT_XY`, shifted by ``offset`` ([motion] position)."""
    return _origin_putting(clip.meta["object_start"], RECEIVER_OBJECT_XY, offset, turned=True)


def _origin_putting(point_skel, at_xy: tuple[float, float], offset: tuple[float, float],
                    turned: bool) -> tuple[float, float]:
    """(x, y) of a clip's origin that puts its point ``point_skel`` (skeleton frame) at ``at_xy`` in the world,
    the clip placed as it is or ``turned`` by 180 deg about the vertical, then shifted by ``offset``."""
    from sim.human import R_WORLD_FROM_SKEL

    point = (R_WORLD_FROM_SKEL @ np.asarray(point_skel, float))[:2] * (-1.0 if turned else 1.0)
    return (at_xy[0] - point[0] + offset[0], at_xy[1] - point[1] + offset[1])


def task_class(name: str) -> type:
    """The class implementing the task ``name`` ("handover" or "teleop"; see :class:`sim.tasks.protocol.Task`)."""
    from sim.tasks.handover import HandoverTask
    from sim.tasks.handover_to_human import HandoverToHumanTask
    from sim.tasks.teleop import TeleopTask

    return {"handover": HandoverTask, "handover_to_human": HandoverToHumanTask, "teleop": TeleopTask}[name]


def build_task(scenario: Scenario, seed: int, data_root: str | Path | None = None):
    """The scenario's task object (HandoverTask or TeleopTask) for ``seed``."""
    from sim.tasks.handover import HandoverTask
    from sim.tasks.handover_to_human import HandoverToHumanTask
    from sim.tasks.teleop import TeleopTask

    clip = make_motion(scenario, seed, data_root)
    position = scenario.motion.position
    if scenario.scenario.task == "handover_to_human":
        return HandoverToHumanTask(clip, PREDICTOR_SKELETON, scenario.perception, scenario.predictor.name,
                                   scenario.handover, robot=scenario.robot.adapter, control_hz=scenario.scenario.control_hz,
                                   human_position=receiver_position(clip, position), human_yaw_deg=180.0,
                                   robot_faces=(0.0, 0.0), seed=seed, predictor_params=dict(scenario.predictor.params),
                                   predictor_runtime=scenario.predictor.runtime)
    if "handover_point" in clip.meta:  # a real giver: its recorded handover point in front of the robot
        position = giver_position(clip, position)
    kwargs = {"control_hz": scenario.scenario.control_hz, "human_position": position, "seed": seed,
              "predictor_params": dict(scenario.predictor.params), "predictor_runtime": scenario.predictor.runtime}
    # The predictors see Human3.6M's joints with their own bone lengths, whatever the replayed human's tree and
    # proportions (a person fitted from keypoints is on the Human3.6M tree with theirs).
    predictor_skeleton = PREDICTOR_SKELETON
    if scenario.scenario.task == "handover":
        return HandoverTask(clip, predictor_skeleton, scenario.perception, scenario.predictor.name, scenario.handover,
                            robot=scenario.robot.adapter, **kwargs)
    return TeleopTask(clip, predictor_skeleton, scenario.perception, scenario.predictor.name, scenario.teleop, **kwargs)

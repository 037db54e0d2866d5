"""Command line: ``unimask-sim run | sweep | compare | bench | view | robot | human``.

Bad arguments and bad input exit with status 2 and one line on stderr (as ``unimask``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import sys
import time
from pathlib import Path

from unimask.cliutil import (
    CliParser,
    UsageError,
    check_output_dir,
    check_output_file,
    float_option,
    int_option,
    run_cli,
    write_json_atomic,
)

__all__ = ["main", "build_parser"]


def build_parser() -> CliParser:
    parser = CliParser(prog="unimask-sim", description="MuJoCo testbed for motion predictors in closed loop.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=CliParser)
    ru = sub.add_parser("run", help="run one scenario headless: metrics.json, steps.csv, plots (and a video)")
    ru.add_argument("scenario", type=Path, help="scenario TOML file (see scenarios/ and docs/scenarios.md)")
    ru.add_argument("--out", type=Path, help="output folder (default: runs/<scenario name>/seed_<N>)")
    ru.add_argument("--seed", type=int_option(0), help="seed (default: the scenario's)")
    ru.add_argument("--video", action="store_true", help="also write video.mp4 (MuJoCo offscreen, EGL or OSMesa)")
    ru.add_argument("--data-root", type=existing_folder, help="dataset folder for scenarios that replay recorded motion")
    ru.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="override a scenario key (TOML value syntax), e.g. --set perception.burst_p=0.3")
    sw = sub.add_parser("sweep", help="run a scenario's [sweep] grid × seeds in parallel, resumable, aggregated")
    sw.add_argument("scenario", type=Path)
    sw.add_argument("--out", type=Path, help="output folder (default: runs/<scenario name>-sweep)")
    sw.add_argument("--workers", type=int_option(1, 1024), default=1, help="parallel processes (or Ray workers)")
    sw.add_argument("--backend", choices=("process", "ray"), default="process",
                    help="run cells in local processes or as Ray tasks (pip install 'unimask-sim[ray]')")
    sw.add_argument("--data-root", type=existing_folder)
    sw.add_argument("--batch", type=int_option(1, 256), default=1,
                    help="seeds of a grid point stepped together in one process, with one batched predictor call "
                         "per control step (default 1: each episode exactly as `unimask-sim run` runs it)")
    sw.add_argument("--seeds", type=int_option(1, 10000), help="episodes per grid point (default: the scenario's sweep.seeds)")
    sw.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    co = sub.add_parser("compare", help="paired-by-seed differences of every predictor in a sweep against a baseline "
                                        "predictor, or against the same predictor in another sweep")
    co.add_argument("sweep_dir", type=Path, help="a finished sweep's folder (or its episodes.csv)")
    baseline = co.add_mutually_exclusive_group(required=True)
    baseline.add_argument("--baseline", help="the predictor the others are compared against")
    baseline.add_argument("--against", type=Path,
                          help="another sweep's folder or episodes.csv (another robot, scenario or code version): "
                               "each predictor against itself there, on the seeds both ran")
    co.add_argument("--seeds", type=int_option(1), help="only seeds 0 … N-1 (to pair with a sweep that ran fewer)")
    co.add_argument("--metrics", nargs="+", help="only these metrics in the printed table (JSON has all)")
    co.add_argument("--json", type=Path, help="write the comparison here")
    be = sub.add_parser("bench", help="median cost per control step of each stage of a task, and the real-time factor")
    be.add_argument("--task", default="handover", choices=("handover", "teleop"),
                    help="the task timed: scenarios/handover.toml, or scenarios/teleop_latency.toml on the walk")
    be.add_argument("--predictor", default="h36m-world",
                    help="a baseline, an oracle, a shipped checkpoint name or a checkpoint file")
    be.add_argument("--steps", type=int_option(1), default=250)
    be.add_argument("--runtime", nargs="+", default=["torch"], choices=("torch", "onnxruntime"),
                    help="what runs a checkpoint's network (onnxruntime: pip install 'unimask-sim[onnx]'); "
                         "two: both timed on the same episodes, their steps alternating ('runtimes' in the JSON)")
    be.add_argument("--spread", action="store_true",
                    help="time the checkpoint's calibrated spread (predictor.params = {spread = true}) against its "
                         "plain forecast, their steps alternating ('spread' in the JSON: medians and ratios)")
    be.add_argument("--threads", type=int_option(1, 1024),
                    help="torch intra-op threads of the control loop (default 1, or $UNIMASK_SIM_TORCH_THREADS)")
    be.add_argument("--envs", type=int_option(1, 256),
                    help="also time N Gymnasium environments batched together against one alone ('vector' in the JSON)")
    be.add_argument("--workers", type=int_option(1, 256),
                    help="with --envs: processes the N environments are split over (each batches its share)")
    be.add_argument("--ik", action="store_true", help="time the handover's arm IK instead (default scenario)")
    be.add_argument("--robot", choices=("panda", "arm7"), help="with --ik: the robot (default panda)")
    be.add_argument("--episodes", type=int_option(1), help="with --ik: episodes timed (default 5)")
    be.add_argument("--json", type=Path, help="write the results here")
    vi = sub.add_parser("view", help="watch a scenario live, or replay a run folder, in MuJoCo's interactive viewer")
    vi.add_argument("target", type=Path, help="a scenario TOML file, or a run folder (it has scenario.toml)")
    vi.add_argument("--seed", type=int_option(0), help="seed (default: the scenario's, or the run's)")
    vi.add_argument("--speed", type=float_option(0.01, 100.0), default=1.0, help="playback speed (1 = real time)")
    vi.add_argument("--data-root", type=existing_folder)
    vi.add_argument("--rerun", type=Path, metavar="OUT.rrd",
                    help="write the episode as a Rerun recording instead (needs rerun-sdk; no display needed)")
    ro = sub.add_parser("robot", help="built-in robot models")
    ro_sub = ro.add_subparsers(dest="robot_command", required=True, parser_class=CliParser)
    ex = ro_sub.add_parser("export", help="write a built-in robot as MJCF")
    ex.add_argument("robot", choices=("panda",), help="the built-in robot")
    ex.add_argument("--out", type=Path, required=True, help="XML file to write")
    hu = sub.add_parser("human", help="build the MJCF human of a skeleton and export it as XML")
    hu.add_argument("--skeleton", choices=("h36m", "cmu"), default="h36m")
    hu.add_argument("--bvh", type=Path, help="take the skeleton from this BVH file instead")
    hu.add_argument("--out", type=Path, required=True, help="XML file to write")
    hu.add_argument("--jointed", action="store_true",
                    help="the jointed tree (free root, ball joints) instead of the testbed's mocap bodies")
    return parser


def existing_folder(text: str) -> Path:
    """An argparse ``type`` for a folder that exists (argparse names the option in the message)."""
    path = Path(text).expanduser()
    if not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: {'is a file' if path.exists() else 'no such folder'}; expected "
                                         "the dataset folder")
    return path


def parse_sets(items: list[str]) -> dict:
    """``--set section.key=value`` options → overrides (values in TOML syntax; bare words are strings)."""
    from unimask.config import parse_toml_value

    overrides = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise UsageError(f"--set {item!r}: expected SECTION.KEY=VALUE")
        overrides[key.strip()] = parse_toml_value(text)
    return overrides


def _cmd_run(args) -> None:
    from sim.report import write_text
    from sim.runner import run_scenario, summary_table
    from sim.scenario import check_seed, check_takes, load_scenario
    from sim.sweep_report import cell_name

    sets = parse_sets(args.set)
    scenario, _ = load_scenario(args.scenario, sets)
    seed = scenario.scenario.seed if args.seed is None else args.seed
    check_seed(scenario, seed, "--seed")
    check_takes(scenario, [seed], args.data_root)
    # A run with overrides gets its own default folder (named after them), never a default run's.
    out = args.out or Path("runs") / scenario.name / (cell_name(sets, seed) if sets else f"seed_{seed}")
    check_output_dir(out, "--out")
    with staged_output(out) as staging:
        write_text(staging / "command.txt", args.command_line + "\n")
        metrics = run_scenario(scenario, seed, staging, video=args.video, data_root=args.data_root,
                               progress=sys.stderr.isatty())  # no progress bar in a log, before an error line
    print(summary_table(metrics))
    print(f"wrote {out}/metrics.json, steps.csv, timing.json, scenario.toml, command.txt, plots"
          + (", video.mp4" if args.video else ""))


@contextlib.contextmanager
def staged_output(out: Path):
    """A fresh folder beside ``out`` for a run to write into. When the run finishes, its files replace those
    of the same names in ``out``, ``metrics.json`` (the mark of a finished run) last; when it fails (a bad
    input found as the episode is built, a plug-in failing mid-episode, Ctrl-C), the folder is removed and
    ``out`` is as it was: a finished run there keeps its files, and no half-written folder is left."""
    out = Path(out).expanduser()
    staging = out.parent / f".{out.name}.partial{os.getpid()}"
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    try:
        yield staging
        _move_into(staging, out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def _move_into(staging: Path, out: Path) -> None:
    """Every file under ``staging`` renamed into ``out`` at the same relative path, ``metrics.json`` last (and
    an old one removed first, so that it never vouches for the new files while they move)."""
    (out / "metrics.json").unlink(missing_ok=True)
    files = sorted((p for p in staging.rglob("*") if p.is_file()), key=lambda p: p.name == "metrics.json")
    for path in files:
        target = out / path.relative_to(staging)
        target.parent.mkdir(parents=True, exist_ok=True)
        os.replace(path, target)


def _cmd_sweep(args) -> None:
    from sim.report import write_text
    from sim.scenario import check_takes, load_scenario, scenario_toml, sweep_cells
    from sim.sweep import check_resumable, run_sweep
    from sim.sweep_report import summary_markdown

    sets = parse_sets(args.set)
    if args.seeds is not None:
        sets["sweep.seeds"] = args.seeds
    scenario, data = load_scenario(args.scenario, sets)
    shadowed = sorted(set(sets) & set(scenario.sweep.grid))
    if shadowed:
        raise UsageError(f"--set {', '.join(shadowed)}: the sweep's grid sets {'it' if len(shadowed) == 1 else 'them'} "
                         "in every cell; change the grid instead (--set 'sweep.grid={...}')")
    out = args.out or Path("runs") / f"{scenario.name}-sweep"
    check_output_dir(out, "--out")
    check_resumable(data, str(args.scenario), out)  # before anything in it is rewritten
    check_takes(scenario, sorted({seed for _, seed in sweep_cells(scenario)}), args.data_root)
    write_text(out / "command.txt", args.command_line + "\n")
    write_text(out / "scenario.toml", scenario_toml(scenario, comment="the sweep's scenario, --set applied; "
                                                    "each cell's own is in cells/*/seed_*/scenario.toml"))
    ran: list[str] = []
    start = time.perf_counter()
    summary = run_sweep(data, str(args.scenario), out, workers=args.workers, backend=args.backend,
                        data_root=args.data_root, on_cell=ran.append, batch=args.batch)
    seconds = time.perf_counter() - start
    if summary:
        print(summary_markdown(summary, scenario.scenario.task, list(scenario.sweep.grid)))
    print(f"ran {len(ran)} episodes in {seconds:.1f} s ({len(ran) / max(seconds, 1e-9):.2f} episodes/s, "
          f"{args.workers} worker(s); finished cells are skipped)")
    print(f"wrote {out}/episodes.csv, summary.csv, sweep.png ({len(summary)} grid points)")


_COMPARE_DEFAULT = ("success", "time_to_handover_restricted_s", "time_to_transfer_restricted_s", "miss_distance_m",
                    "min_robot_human_distance_m", "forecast_mm.400",
                    "tracking_error_mean_m", "tracking_error_root_relative_mean_m")


def _cmd_compare(args) -> None:
    from sim.sweep_report import compare_sweep

    check_output_file(args.json, "--json")
    result = compare_sweep(args.sweep_dir, args.baseline, against=args.against, seeds=args.seeds)
    shown = args.metrics or [m for m in _COMPARE_DEFAULT if m in result["metrics"]]
    for metric in shown:
        if metric not in result["metrics"]:
            raise ValueError(f"--metrics {metric!r}: not a metric of {result['episodes']}; "
                             f"metrics: {', '.join(result['metrics'])}")
        print(f"{metric} (minus {result['baseline']}, paired by seed, 95 % bootstrap interval)")
        for name, d in result["metrics"][metric].items():
            lo, hi = d["ci95"]
            interval = "n/a" if lo is None else f"{lo:+.4f} … {hi:+.4f}"
            mean = "n/a" if d["diff_mean"] is None else f"{d['diff_mean']:+.4f}"
            print(f"  {name:<28} {mean:>9}  [{interval}]  n={d['n']}  lower in {d['lower']}, higher in {d['higher']}")
    if args.json:
        write_json_atomic(args.json, result)
        print(f"wrote {args.json}")


def _cmd_bench(args) -> None:
    from sim.bench import bench_ik, bench_task, bench_vector

    check_output_file(args.json, "--json")
    _check_bench_flags(args)
    if args.threads is not None:
        from sim.tasks.scene import TORCH_THREADS_ENV

        os.environ[TORCH_THREADS_ENV] = str(args.threads)  # read when the first scene is built
    if args.ik:
        result = [bench_ik(args.robot or "panda", args.episodes or 5, clearance) for clearance in (0.05, 0.0)]
    else:
        result = bench_task(args.task, args.predictor, args.steps, runtime=args.runtime, spread=args.spread)
        if args.envs:
            result["vector"] = bench_vector(args.task, args.envs, predictor=args.predictor, workers=args.workers or 1,
                                            runtime=args.runtime[0])
        if result["machine"]["busy"]:
            print(f"unimask-sim bench: warning: other processes kept {100 * result['machine']['cpu_busy_before']:.0f} "
                  "% of the machine busy; timings are slower and noisier than on an idle machine", file=sys.stderr)
    print(json.dumps(result, indent=2))
    if args.json:
        write_json_atomic(args.json, result)


def _check_bench_flags(args) -> None:
    """Flags that only work together, and --predictor, checked before anything is timed (as a scenario's
    ``predictor.name``, blamed on the flag)."""
    from sim.scenario import PredictorConfig

    if not args.ik and (args.robot or args.episodes):
        raise UsageError(f"{'--robot' if args.robot else '--episodes'} is for --ik (the IK's timing); add --ik")
    if args.ik and args.spread:
        raise UsageError("--spread times a predictor's spread, --ik the IK alone: give one of them")
    if args.ik and args.envs:
        raise UsageError("--envs times the Gymnasium environments, --ik the IK alone: give one of them")
    if args.workers is not None and not args.envs:
        raise UsageError("--workers splits --envs N environments over processes; add --envs")
    if args.ik:
        return
    for runtime in args.runtime:
        try:
            PredictorConfig(name=args.predictor, runtime=runtime)
        except ValueError as err:
            raise UsageError(f"--predictor {args.predictor} (--runtime {runtime}): {err}") from None


def _cmd_robot(args) -> None:
    from sim.panda import panda_xml
    from sim.report import write_text

    check_output_file(args.out, "--out")
    write_text(args.out, panda_xml())
    print(f"wrote {args.out} (Franka Emika Panda, built from its published kinematics and limits)")


def _cmd_human(args) -> None:
    from sim.human import build_human_spec, export_xml
    from sim.report import write_text
    from unimask.skeleton import cmu_skeleton, h36m_skeleton

    check_output_file(args.out, "--out")
    if args.bvh is not None:
        from sim.clips import bvh_clip
        from unimask.data.bvh import read_bvh

        motion = read_bvh(args.bvh)
        # bone lengths as the replay uses them (position channels, where the file has them, over OFFSET)
        skeleton = bvh_clip(motion, args.bvh.stem).skeleton
        if motion.frame_offsets is not None:
            print(f"{args.bvh}: bone lengths from the first frame's position channels, not the OFFSET lines")
    else:
        skeleton = h36m_skeleton(32) if args.skeleton == "h36m" else cmu_skeleton(38)
    write_text(args.out, export_xml(build_human_spec(skeleton, kinematic=not args.jointed)))
    kind = "a jointed tree" if args.jointed else "mocap bodies"
    print(f"wrote {args.out} ({skeleton.num_joints} joints as {kind})")


def _cmd_view(args) -> None:
    from sim.viewer import view

    if args.rerun is not None:
        from sim.rerun_log import record_rerun

        check_output_file(args.rerun, "--rerun")
        steps = record_rerun(args.target, args.rerun, seed=args.seed, data_root=args.data_root)
        print(f"wrote {args.rerun} ({steps} control steps; open it with: rerun {args.rerun})")
        return
    view(args.target, seed=args.seed, data_root=args.data_root, speed=args.speed)


COMMANDS = {"run": _cmd_run, "view": _cmd_view, "sweep": _cmd_sweep, "compare": _cmd_compare, "bench": _cmd_bench, "robot": _cmd_robot,
            "human": _cmd_human}


def blaming_plugins(command):
    """``command``, with an exception raised inside a user's plug-in (a policy's ``__call__``, a predictor's
    constructor) reported as the plug-in's, in one line naming it ("module:Class"), not as a traceback."""
    def run(args) -> None:
        from sim.plugins import plugin_blame

        try:
            command(args)
        except Exception as exc:
            blame = plugin_blame(exc)
            if blame is None:
                raise
            raise UsageError(blame) from exc

    return run


def main(argv: list[str] | None = None) -> int:
    return run_cli("unimask-sim", {name: blaming_plugins(command) for name, command in COMMANDS.items()},
                   build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())

"""Command line: ``unimask eval | train | bench``.

Bad arguments, unknown subcommands and bad input files exit with status 2 and one line on stderr.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

from unimask.cliutil import (
    CliParser,
    UsageError,
    check_output_file,
    float_option,
    int_option,
    run_cli,
    write_json_atomic,
)

# The shared helpers are re-exported: ``from unimask.cli import CliParser`` keeps working.
__all__ = ["main", "build_parser", "UsageError", "CliParser", "write_json_atomic", "run_cli"]


def build_parser() -> CliParser:
    parser = CliParser(prog="unimask", description="UNIMASK-M: train, evaluate and benchmark motion predictors.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=CliParser)

    ev = sub.add_parser("eval", help="score predictors on a benchmark protocol")
    ev.add_argument("--dataset", choices=("h36m", "cmu", "synthetic", "lafan1", "dynamic_handover"),
                    default="synthetic",
                    help="h36m, cmu, lafan1 (BVH inbetweening) or dynamic_handover (real handovers, --frame world) "
                         "need --root; synthetic is the built-in motion (default)")
    ev.add_argument("--split", choices=("train", "val", "test", "variation"),
                    help="dynamic_handover only: the takes to score (default test)")
    ev.add_argument("--root", type=Path, help="dataset folder, e.g. ~/datasets/mocap/h3.6m/dataset")
    ev.add_argument("--predictor", action="append",
                    choices=("zero-velocity", "constant-velocity", "lsq-velocity", "kalman", "interpolation"),
                    help="baseline(s) to score (repeatable; default zero-velocity and constant-velocity)")
    ev.add_argument("--checkpoint", type=Path, help="a trained model, or the name of a shipped one")
    ev.add_argument("--task", choices=("forecast", "occluded", "completion", "inbetween"), default="forecast")
    ev.add_argument("--occlusion", type=float_option(0.0, 1.0), default=0.2, help="joint dropout probability (task occluded)")
    ev.add_argument("--completion", type=float_option(0.0, 1.0), default=0.1, help="fraction of future patches visible")
    ev.add_argument("--transition", type=_lengths, default=(15,),
                    help="inbetween transition length [frames]; lafan1 takes a list, e.g. 5,15,30,45")
    ev.add_argument("--joints", type=int_option(1), help="scored joints: 32 or 22 (h36m), 38 or 25 (cmu)")
    ev.add_argument("--seed", type=int_option(0), default=0, help="seed of the occlusion/completion masks")
    ev.add_argument("--frame", choices=("benchmark", "world"), default="benchmark",
                    help="benchmark: root zeroed (the published tables); world: root motion kept (the testbed)")
    ev.add_argument("--hypotheses", type=int_option(2, 64),
                    help="also score --checkpoint's forecast as the mean of this many turned hypotheses, with their "
                         "spread (scaled as the checkpoint's calibration says, if it has one; else raw)")
    ev.add_argument("--json", type=Path, help="write the results here")

    ca = sub.add_parser("calibrate", help="fit a world-frame checkpoint's forecast spread on real handover takes")
    ca.add_argument("checkpoint", help="a checkpoint file or the name of a shipped one (e.g. h36m-world)")
    ca.add_argument("--root", type=Path, required=True, help="the real handover dataset's data/whole_motions folder")
    ca.add_argument("--split", choices=("train", "val"), default="val", help="the takes to fit on (default val)")
    ca.add_argument("--hypotheses", type=int_option(2, 64), default=8, help="turned copies per window (default 8)")
    ca.add_argument("--out", type=Path, required=True, help="the calibrated checkpoint to write")

    tr = sub.add_parser("train", help="train a model from a TOML config")
    tr.add_argument("config", type=Path, help="TOML file, e.g. configs/h36m-world.toml")
    tr.add_argument("--out", type=Path, help="run folder (default: from the config)")
    tr.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    tr.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    tr.add_argument("--precision", choices=("fp32", "bf16"), default="fp32")
    tr.add_argument("--root", type=Path, help="dataset folder (overrides the config's data.root)")
    tr.add_argument("--handover-root", type=Path,
                    help="the real handover dataset's data/whole_motions folder (overrides data.handover_root)")
    tr.add_argument("--steps", type=int_option(1), help="override the number of optimisation steps")
    tr.add_argument("--until", type=int_option(1), help="stop after this step (resume later with --resume)")

    en = sub.add_parser("ensemble", help="combine checkpoints of one architecture into one that averages them")
    en.add_argument("checkpoints", nargs="+", help="two or more checkpoint files (e.g. runs/NAME/best.pt)")
    en.add_argument("--out", type=Path, required=True, help="ensemble checkpoint to write")

    ex = sub.add_parser("export", help="write a checkpoint's network as an ONNX model (ONNX Runtime, robots)")
    ex.add_argument("checkpoint", help="a checkpoint file or the name of a shipped one (e.g. h36m-world)")
    ex.add_argument("--out", type=Path, required=True, help="the .onnx file to write")

    cu = sub.add_parser("curves", help="plot a checkpoint's training curves as PNG")
    cu.add_argument("checkpoint", type=Path)
    cu.add_argument("--out", type=Path, required=True)

    be = sub.add_parser("bench", help="measure speed")
    be.add_argument("what", nargs="?", choices=("model", "data"), default="model")
    be.add_argument("--root", type=Path, help="Human3.6M folder (bench data: time to prepare training windows)")
    be.add_argument("--presets", nargs="+", default=["tiny", "light", "base"])
    be.add_argument("--checkpoints", nargs="+", default=[],
                    help="also time these checkpoints (files or shipped names, e.g. h36m-forecast)")
    be.add_argument("--repeats", type=int_option(1), default=50)
    be.add_argument("--json", type=Path, help="write the results here")
    return parser


def _lengths(text: str) -> tuple[int, ...]:
    try:
        values = tuple(int(v) for v in text.split(","))
    except ValueError:
        values = ()
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: expected whole numbers of frames ≥ 1, e.g. 15 or 5,15,30,45")
    return values


def _cmd_eval_lafan1(args) -> None:
    from unimask.lafan1_eval import evaluate_lafan1, format_lafan1
    from unimask.lafan1_model import load_inbetween

    if args.root is None or args.task != "inbetween":
        raise UsageError("--dataset lafan1 needs --root DIR (the LaFAN1 BVH folder) and --task inbetween")
    predictor = None if args.checkpoint is None else load_inbetween(args.checkpoint)
    result = evaluate_lafan1(args.root, args.transition, predictor)
    print(format_lafan1(result))
    if args.json:
        write_json_atomic(args.json, result)
        print(f"wrote {args.json}")


def _cmd_eval(args) -> None:
    from unimask.baselines import make_baseline
    from unimask.evaluate import EvalSpec, dataset_skeleton, evaluate, format_table, load_test_sequences

    if args.dataset == "lafan1":
        return _cmd_eval_lafan1(args)
    if args.hypotheses and (args.checkpoint is None or args.frame != "world"):
        raise UsageError("--hypotheses needs --checkpoint and --frame world (the hypotheses turn the world-frame window)")
    if len(args.transition) != 1:
        raise UsageError(f"--transition: --dataset {args.dataset} takes one length, got {len(args.transition)}")
    if args.dataset in ("h36m", "cmu") and args.root is None:
        raise UsageError(f"--dataset {args.dataset} needs --root DIR (the exp-map release folder)")
    if args.dataset == "dynamic_handover":
        if args.root is None or args.frame != "world":
            raise UsageError("--dataset dynamic_handover needs --root DIR (the dataset's data/whole_motions) and "
                             "--frame world")
        from unimask.data.dynamic_handover import split_files

        split_files(args.root.expanduser(), args.split or "test")  # a missing take is named before any work
    elif args.split is not None:
        raise UsageError(f"--split is for --dataset dynamic_handover, not {args.dataset}")
    check_output_file(args.json, "--json")
    names = args.predictor or ["zero-velocity", "constant-velocity"]
    if args.task == "inbetween" and not args.predictor:
        names = ["zero-velocity", "interpolation"]
    predictors = {name: make_baseline(name) for name in names}
    t_obs, t_pred, checkpoint_name = 10, 25, None
    if args.checkpoint is not None:
        from unimask.online import load_predictor

        model_predictor = load_predictor(args.checkpoint, frame=args.frame, skeleton=dataset_skeleton(args.dataset))
        predictors["model"] = model_predictor
        checkpoint_name = model_predictor.checkpoint_name
        t_obs, t_pred = int(model_predictor.meta["t_obs"]), int(model_predictor.meta["t_pred"])
        if args.hypotheses:
            from unimask.hypotheses import HypothesesPredictor

            spread = model_predictor.meta.get("spread") or {}
            scale = spread.get("scale", 1.0) if spread.get("hypotheses") == args.hypotheses else 1.0
            predictors[f"model+{args.hypotheses} hypotheses"] = HypothesesPredictor(
                model_predictor, args.hypotheses, scale)
        if args.task == "inbetween" and t_obs + args.transition[0] + 1 > model_predictor.window:
            raise UsageError(f"--transition {args.transition[0]}: {args.checkpoint} takes {model_predictor.window} "
                             f"frames, so at most {model_predictor.window - t_obs - 1}")
    spec = EvalSpec(dataset=args.dataset, task=args.task, occlusion=args.occlusion, completion=args.completion,
                    transition=args.transition[0], joints=args.joints, seed=args.seed, t_obs=t_obs, t_pred=t_pred,
                    frame=args.frame)
    sequences = load_test_sequences(args.dataset, args.root, seed=args.seed, frame=args.frame,
                                    split=args.split or "test")
    result = evaluate(spec, sequences, predictors)
    if checkpoint_name:
        result["rows"]["model"]["checkpoint"] = checkpoint_name
    print(format_table(result))
    if args.json:
        write_json_atomic(args.json, result)
        print(f"wrote {args.json}")


def _cmd_train(args) -> None:
    from unimask.train import train_from_cli
    train_from_cli(args)


def _cmd_bench(args) -> None:
    from unimask import bench

    check_output_file(args.json, "--json")
    result = bench.bench_data(args.root) if args.what == "data" else bench.bench_models(
        args.presets, args.repeats, checkpoints=args.checkpoints)
    print(json.dumps(result, indent=2))
    if args.json:
        write_json_atomic(args.json, result)


def _cmd_ensemble(args) -> None:
    from unimask.checkpoints import build_ensemble

    check_output_file(args.out, "--out", inputs=args.checkpoints)
    command = shlex.join(["unimask", "ensemble", *args.checkpoints, "--out", str(args.out)])
    print(f"wrote {build_ensemble(args.checkpoints, args.out, command)}")


def _cmd_export(args) -> None:
    from unimask.checkpoints import load_checkpoint, resolve_checkpoint
    from unimask.export import export_onnx, max_difference, require_onnx

    source = resolve_checkpoint(args.checkpoint)
    check_output_file(args.out, "--out", inputs=[source])
    require_onnx()  # before the checkpoint is read
    model, meta = load_checkpoint(source)
    path = export_onnx(model, meta, args.out)
    print(f"wrote {path} (ONNX Runtime against torch on 16 forecast windows: at most "
          f"{max_difference(model, path):.1e} apart, in the checkpoint's units)")


def _cmd_calibrate(args) -> None:
    from unimask.calibrate import calibrate_checkpoint
    from unimask.checkpoints import resolve_checkpoint
    from unimask.data.dynamic_handover import split_files

    source = resolve_checkpoint(args.checkpoint)
    check_output_file(args.out, "--out", inputs=[source])
    split_files(args.root.expanduser(), args.split)  # a missing take is named before any work
    command = shlex.join(["unimask", "calibrate", str(args.checkpoint), "--root", str(args.root), "--split", args.split,
                          "--hypotheses", str(args.hypotheses), "--out", str(args.out)])
    record = calibrate_checkpoint(str(source), args.root.expanduser(), args.out, split=args.split,
                                  hypotheses=args.hypotheses, command=command)
    for label in ("raw", "calibrated"):
        cells = "  ".join(f"{h} ms: {v['coverage50']:.2f}/{v['coverage90']:.2f}/{v['crps']:.1f}"
                          for h, v in record[label].items())
        print(f"{label:>10} (coverage 50 % / 90 % / CRPS mm)  {cells}")
    print(f"wrote {args.out}")


def _cmd_curves(args) -> None:
    from unimask.plots import plot_training_curves

    check_output_file(args.out, "--out", inputs=[args.checkpoint])
    print(f"wrote {plot_training_curves(args.checkpoint, args.out)}")


COMMANDS = {"eval": _cmd_eval, "train": _cmd_train, "ensemble": _cmd_ensemble, "bench": _cmd_bench,
            "curves": _cmd_curves, "export": _cmd_export, "calibrate": _cmd_calibrate}


def main(argv: list[str] | None = None) -> int:
    return run_cli("unimask", COMMANDS, build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())

"""Command line: ``unimask-sim bench | human``.

Bad arguments and bad input exit with status 2 and one line on stderr (as ``unimask``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from unimask.cli import CliParser, run_cli, write_json_atomic

__all__ = ["main", "build_parser"]


def build_parser() -> CliParser:
    parser = CliParser(prog="unimask-sim", description="MuJoCo testbed for motion predictors in closed loop.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=CliParser)
    be = sub.add_parser("bench", help="median cost per control step of each stage, and the real-time factor")
    be.add_argument("--predictor", default="h36m-world",
                    help="zero-velocity, constant-velocity, a shipped checkpoint name or a checkpoint file")
    be.add_argument("--steps", type=int, default=250)
    be.add_argument("--json", type=Path, help="write the results here")
    hu = sub.add_parser("human", help="build the MJCF human of a skeleton and export it as XML")
    hu.add_argument("--skeleton", choices=("h36m", "cmu"), default="h36m")
    hu.add_argument("--bvh", type=Path, help="take the skeleton from this BVH file instead")
    hu.add_argument("--out", type=Path, required=True, help="XML file to write")
    return parser


def _cmd_bench(args) -> None:
    from sim.bench import bench_loop

    result = bench_loop(args.predictor, args.steps)
    print(json.dumps(result, indent=2))
    if args.json:
        write_json_atomic(args.json, result)


def _cmd_human(args) -> None:
    from sim.human import build_human_spec, export_xml
    from unimask.skeleton import cmu_skeleton, h36m_skeleton

    if args.bvh is not None:
        from unimask.data.bvh import read_bvh

        skeleton = read_bvh(args.bvh).skeleton
    else:
        skeleton = h36m_skeleton(32) if args.skeleton == "h36m" else cmu_skeleton(38)
    xml = export_xml(build_human_spec(skeleton))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_name(f".{args.out.name}.tmp")
    tmp.write_text(xml)
    tmp.replace(args.out)
    print(f"wrote {args.out} ({skeleton.num_joints} joints)")


COMMANDS = {"bench": _cmd_bench, "human": _cmd_human}


def main(argv: list[str] | None = None) -> int:
    return run_cli("unimask-sim", COMMANDS, build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())

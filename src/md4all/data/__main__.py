"""Data command line: ``python -m md4all.data <command> ...``.

Commands:
    synthetic   generate the synthetic world (nuScenes format) into ``--out``
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from collections.abc import Sequence
from pathlib import Path


def _add_synthetic(commands: argparse._SubParsersAction) -> None:
    p = commands.add_parser(
        "synthetic",
        help="generate the synthetic world (nuScenes format)",
        description="Generate the seeded synthetic world into --out.",
    )
    p.add_argument("--out", type=Path, required=True, help="world root folder (created)")
    p.add_argument("--preset", default="default", choices=("default", "tiny"))
    p.add_argument("--seed", type=int, default=None, help="master seed (default: the preset's)")
    p.add_argument("--workers", type=int, default=2, help="render processes (default 2)")
    p.set_defaults(handler=_run_synthetic)


def _run_synthetic(args: argparse.Namespace) -> int:
    from md4all.data.synthetic import WorldConfig, generate_world, read_world_info

    overrides = {} if args.seed is None else {"seed": args.seed}
    config = WorldConfig.preset(args.preset, **overrides)
    start = time.perf_counter()
    try:
        root = generate_world(args.out, config, workers=args.workers)
    except FileExistsError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    info = read_world_info(root) or {}
    print(f"synthetic world: {root} ({time.perf_counter() - start:.1f} s)")
    print(json.dumps(info.get("counts", {}), indent=1))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m md4all.data",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="command")
    _add_synthetic(commands)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    return args.handler(args)


if __name__ == "__main__":
    sys.exit(main())

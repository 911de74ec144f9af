"""``python -m swarmctl.study.random_missions``: options and what they run."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

from swarmctl.argv import ArgumentParser, integer, seed
from swarmctl.errors import ConfigError
from swarmctl.study.random_missions.fly import MissionResult, fly_mavsdk, run_benchmark
from swarmctl.study.random_missions.generate import (
    CONFIGS,
    DEFAULT_CONFIGS,
    MAVSDK_VEHICLES,
    MAX_VEHICLES,
    generate,
    mission_text,
)
from swarmctl.study.random_missions.table import format_table, format_worst

__all__ = [
    "build_parser",
    "main",
]


def _vehicles(text: str) -> tuple[int, int]:
    try:
        low, _, high = text.partition("..")
        pair = (int(low), int(high or low))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: allowed: N or LOW..HIGH") from None
    if not 2 <= pair[0] <= pair[1] <= MAX_VEHICLES:
        raise argparse.ArgumentTypeError(f"{text!r}: allowed: 2 <= LOW <= HIGH <= {MAX_VEHICLES}")
    return pair


def _configs(text: str) -> tuple[str, ...]:
    chosen = tuple(c.strip() for c in text.split(",") if c.strip())
    unknown = [c for c in chosen if c not in CONFIGS]
    if unknown or not chosen:
        raise argparse.ArgumentTypeError(f"{text!r}: allowed: a comma-separated list of {', '.join(CONFIGS)}")
    return tuple(dict.fromkeys(chosen))


def _load_results(paths: Sequence[str]) -> list[MissionResult]:
    """Flights saved by ``--json``, one list per file, as :class:`MissionResult`."""
    out: list[MissionResult] = []
    for path in paths:
        try:
            rows = json.loads(Path(path).read_text())
        except (OSError, ValueError) as exc:
            raise ConfigError(f"--from {path}: cannot read it ({exc}); allowed: a file written by --json") from None
        for row in rows:
            for key in ("vehicles_range", "formations", "settle_s", "spacing_m"):
                row[key] = tuple(row[key])
            out.append(MissionResult(**row))
    return out


def build_parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(
        prog="python -m swarmctl.study.random_missions",
        description="Fly many random missions (formations, moves, altitudes) on the mock and print how close they came.",
    )
    parser.add_argument("--count", type=integer(1), default=40, help="missions to fly, indices FIRST..FIRST+COUNT-1 (40)")
    parser.add_argument("--first", type=integer(0), default=0, help="index of the first mission (0): runs in chunks")
    parser.add_argument(
        "--from", dest="saved", nargs="+", metavar="JSON",
        help="print the table of flights saved with --json (several chunks together) instead of flying",
    )
    parser.add_argument(
        "--vehicles", type=_vehicles, default=(2, 50), metavar="LOW..HIGH", help="N per mission (2..50)"
    )
    parser.add_argument("--seed", type=seed, default=1, help="(1)")
    parser.add_argument(
        "--jobs", type=integer(1, 64), default=min(2, os.cpu_count() or 1), help="flights in parallel (2)"
    )
    parser.add_argument(
        "--configs", type=_configs, default=DEFAULT_CONFIGS, help="comma-separated: planned,paper (default), unplanned"
    )
    parser.add_argument("--json", metavar="FILE", help="write every flight's result as JSON")
    parser.add_argument("--worst", type=integer(0), default=0, metavar="K", help="list the K worst flights")
    parser.add_argument(
        "--only",
        type=integer(0),
        metavar="INDEX",
        help="fly only mission INDEX (with --mavsdk: of the MAVSDK sample)",
    )
    parser.add_argument(
        "--write-mission", metavar="FILE", help="with --only: write its YAML (one file per config) and exit"
    )
    parser.add_argument(
        "--mavsdk", type=integer(0), default=0, metavar="K",
        help="also fly K missions of 4-10 vehicles over MAVSDK against `swarmctl sim`, in real time",
    )  # fmt: skip
    return parser


def _write_missions(args: argparse.Namespace) -> list[Path]:
    vehicles = MAVSDK_VEHICLES if args.mavsdk else args.vehicles
    draw = generate(args.seed, args.only, vehicles)
    target = Path(args.write_mission)
    written = []
    for config in args.configs:
        path = (
            target if len(args.configs) == 1 else target.with_name(f"{target.stem}-{config}{target.suffix}")
        )
        path.write_text(mission_text(draw, config))
        written.append(path)
    return written


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    for name in ("count", "first", "worst", "mavsdk"):
        if getattr(args, name) < 0:
            parser.error(f"--{name} {getattr(args, name)}: allowed: 0 or more")
    if args.jobs < 1:
        parser.error(f"--jobs {args.jobs}: allowed: 1 or more")
    if args.write_mission and args.only is None:
        parser.error("--write-mission needs --only INDEX (the mission to write)")
    if args.write_mission:
        for path in _write_missions(args):
            print(path)
        return 0

    def progress(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    if args.saved:
        try:
            saved = _load_results(args.saved)
        except ConfigError as exc:
            print(str(exc), file=sys.stderr)
            return 2
        print(f"{len(saved)} saved flights from {len(args.saved)} file(s)\n")
        print(format_table(saved))
        if args.worst:
            print(f"\nthe {args.worst} worst flights\n")
            print(format_worst(saved, args.worst))
        return 0
    results: list[MissionResult] = []
    # --only with --mavsdk names a mission of the MAVSDK sample (N 4..10): that one flies on both backends.
    if (args.count or args.only is not None) and not (args.mavsdk and args.only is not None):
        started = time.perf_counter()
        indices = list(range(args.first, args.first + args.count)) if args.only is None else [args.only]
        results = run_benchmark(
            args.count, args.vehicles, args.seed, args.configs, args.jobs, indices, progress
        )
        missions = len(results) // len(args.configs)
        low, high = args.vehicles
        cpu = sum(r.cpu_s for r in results)
        print(f"mock, --speed max: {len(results)} flights of {missions} missions (seed {args.seed}, "
              f"N {low}..{high}) in {time.perf_counter() - started:.0f} s of wall time on {args.jobs} "
              f"processes; CPU {cpu:.0f} s, {cpu / max(1, len(results)):.1f} s per flight\n")  # fmt: skip
        print(format_table(results))
    if args.mavsdk:
        sample = list(range(args.mavsdk)) if args.only is None else [args.only]
        started = time.perf_counter()
        flown = fly_mavsdk(sample, args.seed, args.configs, progress)
        wall = time.perf_counter() - started
        same = run_benchmark(0, MAVSDK_VEHICLES, args.seed, args.configs, args.jobs, sample)
        print(f"\nMAVSDK + swarmctl sim in real time: {len(flown)} flights of {len(sample)} missions "
              f"(N 4..10) in {wall:.0f} s, and the same missions on the mock\n")  # fmt: skip
        print(format_table([*flown, *same]))
        results += [*flown, *same]
    if args.worst:
        print(f"\nthe {args.worst} worst flights\n")
        print(format_worst(results, args.worst))
    if args.json:
        Path(args.json).write_text(json.dumps([asdict(r) for r in results], indent=2) + "\n")
    return 0

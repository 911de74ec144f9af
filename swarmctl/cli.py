"""The ``swarmctl`` command line: fly, validate, sim, experiments, bench.

Exit codes: 0 the mission completed, 1 it was aborted (the swarm was landed), 2 bad input (nothing flew),
130 interrupted by Ctrl-C, 143 by SIGTERM. Errors are one line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import sys
import time
from pathlib import Path
from typing import Any, TextIO

from swarmctl import __version__
from swarmctl.errors import ConfigError, SwarmError

__all__ = ["main"]

BACKENDS = ("mock", "mavsdk")


class Progress:
    """Live progress on a terminal (one status line, rewritten at most 4 times a second of wall time) and one
    line per event; without a terminal, only the event lines."""

    def __init__(self, stream: TextIO, live: bool | None = None) -> None:
        self.stream = stream
        self.live = stream.isatty() if live is None else live
        self._last = 0.0
        self._shown = False
        self.run: Any = None

    def event(self, text: str) -> None:
        self._clear()
        print(text, file=self.stream, flush=True)

    def tick(self, fleet: Any) -> None:
        if not self.live or self.run is None:
            return
        wall = time.monotonic()
        if wall - self._last < 0.25:
            return
        self._last = wall
        from swarmctl.clock import now

        err = fleet.formation_error_m
        sep = fleet.min_separation_m
        line = (
            f"t={now() - self.run.t0:7.1f}s  {self.run.current}  "
            f"err={err:5.2f} m  min sep={sep:5.2f} m  ticks={fleet.stats.ticks}"
        )
        print("\r\x1b[2K" + line[:160], end="", file=self.stream, flush=True)
        self._shown = True

    def _clear(self) -> None:
        if self._shown:
            print("\r\x1b[2K", end="", file=self.stream)
            self._shown = False

    def close(self) -> None:
        self._clear()
        self.stream.flush()


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="swarmctl",
        description="Fly a swarm of PX4 quadrotors in formation (virtual leader-follower, ADRC, repulsion).",
    )
    parser.add_argument("--version", action="version", version=f"swarmctl {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging on stderr")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    fly = sub.add_parser("fly", help="fly a mission script", description="Fly a mission script.")
    fly.add_argument("mission", help="mission file (YAML), see missions/README.md")
    fly.add_argument(
        "--backend", choices=BACKENDS, help="vehicle backend (default: mock; mavsdk with --connect or --px4)"
    )
    fly.add_argument(
        "--connect", action="append", metavar="URL", default=[],
        help="MAVSDK connection URL of one vehicle, e.g. udpin://0.0.0.0:14540 (repeat per vehicle)",
    )
    fly.add_argument(
        "--px4", type=int, metavar="N",
        help="N local PX4 SITL (or `swarmctl sim`) vehicles on udp 14540..14540+N-1, sysid K+1",
    )
    fly.add_argument(
        "--speed", default="1", help="simulated time factor for the mock backend: a number >= 1, or 'max'"
    )
    fly.add_argument("--log", metavar="DIR", help="write the flight log (ticks.csv, events.csv) to DIR")
    fly.add_argument("--summary", metavar="FILE", help="write the flight summary as JSON to FILE")
    fly.add_argument("--seed", type=int, help="override the mission's seed (simulated backends)")
    fly.add_argument("--quiet", action="store_true", help="no progress output")

    validate = sub.add_parser("validate", help="check a mission file without flying")
    validate.add_argument("mission", nargs="+")
    validate.add_argument("--vehicles", type=int, help="number of vehicles available (connections)")

    sim = sub.add_parser("sim", help="run N PX4-like MAVLink vehicles (see `swarmctl sim --help`)", add_help=False)
    sim.add_argument("args", nargs=argparse.REMAINDER)

    exp = sub.add_parser("experiments", help="the paper's experiments, closed loop without asyncio", add_help=False)
    exp.add_argument("args", nargs=argparse.REMAINDER)

    bench = sub.add_parser("bench", help="benchmarks: control step, mock mission real-time factor")
    bench.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    bench.add_argument("--quick", action="store_true", help="fewer repetitions")
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = _parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        if args.command == "fly":
            return _fly(args)
        if args.command == "validate":
            from swarmctl.mission import validate_command

            return max(validate_command(path, args.vehicles) for path in args.mission)
        if args.command == "sim":
            from swarmctl.sim import main as sim_main

            return sim_main(args.args)
        if args.command == "experiments":
            from swarmctl.control.experiments import main as experiments_main

            return int(experiments_main(args.args) or 0)
        if args.command == "bench":
            from swarmctl.bench import main as bench_main

            return bench_main(json_path=args.json, quick=args.quick)
    except ConfigError as exc:
        print(f"swarmctl: {exc}", file=sys.stderr)
        return 2
    except SwarmError as exc:
        print(f"swarmctl: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("swarmctl: interrupted", file=sys.stderr)
        return 130
    parser.error(f"unknown command {args.command!r}")
    return 2


def _backend_choice(args: argparse.Namespace) -> tuple[str, list[str]]:
    """The one place that decides which backend flies: --backend, --connect, --px4."""
    urls = list(args.connect)
    if args.px4 is not None:
        if urls:
            raise ConfigError("--px4 and --connect exclude each other; give one of them")
        if not 1 <= args.px4 <= 10:
            raise ConfigError(f"--px4 {args.px4}: allowed 1..10 (PX4 SITL instances use ports 14540..14549)")
        from swarmctl.vehicles.mavsdk import px4_sitl_urls

        urls = px4_sitl_urls(args.px4)
    backend = args.backend or ("mavsdk" if urls else "mock")
    if backend == "mavsdk" and not urls:
        raise ConfigError("--backend mavsdk needs the vehicles: --connect URL (one per vehicle) or --px4 N")
    if backend == "mock" and urls:
        raise ConfigError("--connect/--px4 fly real or simulated PX4 through MAVSDK; drop --backend mock")
    return backend, urls


def _fly(args: argparse.Namespace) -> int:
    from swarmctl import clock
    from swarmctl.mission import load_mission

    backend, urls = _backend_choice(args)
    try:
        speed = clock.parse_speed(args.speed)
    except ValueError as exc:
        raise ConfigError(f"--speed: {exc}") from None
    if backend != "mock" and speed != 1.0:
        raise ConfigError("--speed: only the mock backend can fly faster than real time; use --speed 1")
    mission = load_mission(args.mission, vehicles_available=len(urls) if urls else None)
    if args.seed is not None:
        from dataclasses import replace

        mission = replace(mission, seed=args.seed)
    progress = Progress(sys.stderr, live=None if not args.quiet else False)
    if args.quiet:
        progress.event = lambda text: None  # type: ignore[method-assign]
    summary: dict[str, object] = {}
    try:
        code = clock.run(_fly_backend(backend, urls, mission, args, progress, summary), speed)
    finally:
        progress.close()
        if args.summary and summary:
            Path(args.summary).parent.mkdir(parents=True, exist_ok=True)
            Path(args.summary).write_text(json.dumps(summary, indent=2) + "\n")
    if not args.quiet:
        _print_result(summary, sys.stderr)
    return code


def open_backend(backend: str, urls: list[str], mission: Any) -> Any:
    """An async context manager whose value has ``.vehicles``: the mock swarm or the MAVSDK swarm."""
    if backend == "mock":
        from swarmctl.vehicles.mock import mock_swarm_for

        return mock_swarm_for(mission)
    from swarmctl.frames import GeoPoint
    from swarmctl.vehicles.mavsdk import MavsdkSwarm

    origin = None if mission.origin is None else GeoPoint(mission.origin.lat, mission.origin.lon, mission.origin.alt)
    return MavsdkSwarm(urls[: mission.vehicles], origin=origin)


async def _fly_backend(
    backend: str, urls: list[str], mission: Any, args: argparse.Namespace, progress: Progress,
    summary: dict[str, object],
) -> int:
    from swarmctl.log import FlightLog
    from swarmctl.replay import MissionRun, build_fleet, fly_mission

    async with open_backend(backend, urls, mission) as swarm:
        log = FlightLog(args.log, [v.name for v in swarm.vehicles])
        try:
            fleet = build_fleet(mission, swarm.vehicles, log)
            fleet.on_tick = progress.tick
            run = MissionRun(mission, fleet, backend, on_event=progress.event)
            progress.run = run
            code = await fly_mission(run)
            summary.update(run.summary())
        finally:
            log.close()
    return code


def _print_result(summary: dict[str, Any], stream: TextIO) -> None:
    if not summary:
        return
    sep = summary.get("min_separation_m")
    steps = [s for s in summary["steps"] if s["kind"] == "formation"]
    settled = sum(1 for s in steps if s["t_settled_s"] is not None)
    print(
        f"{summary['mission']}: {summary['outcome']} in {summary['duration_s']:.1f} s; "
        f"formations settled {settled}/{len(steps)}; min separation "
        f"{'n/a' if sep is None else f'{sep:.2f} m'}; collisions {summary['collisions']}; "
        f"all landed {'yes' if summary['all_landed'] else 'NO'}; loop {summary['loop']['ticks']} ticks, "
        f"{summary['loop']['overruns']} overruns",
        file=stream,
    )
    if summary.get("error"):
        print(f"error: {summary['error']}", file=stream)


if __name__ == "__main__":
    raise SystemExit(main())

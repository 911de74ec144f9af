"""The ``swarmctl`` command line: fly, validate, sim, experiments, bench, plot, compare.

Exit codes: 0 the mission completed, 1 it was aborted (the swarm was landed), 2 bad input, or a plan the
pre-flight check refuses (:mod:`swarmctl.preflight`; nothing flew), 3 the mission flew but vehicles collided and it
did not expect them to (instead of 0 or 1), 130 interrupted by Ctrl-C, 143 by SIGTERM (decided in one place:
:func:`swarmctl.replay.exit_code`). Errors are one line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import logging
import math
import sys
import time
from collections.abc import Callable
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
        try:
            self._clear()
            print(text, file=self.stream, flush=True)
        except OSError:  # a closed pipe (`| head`) must not stop the flight; the log has the events
            self.live = False

    def tick(self, fleet: Any) -> None:
        if not self.live or self.run is None:
            return
        wall = time.monotonic()
        if wall - self._last < 0.25:
            return
        self._last = wall
        from swarmctl.clock import now

        def metres(value: float) -> str:  # NaN while landing (no slots), inf before two vehicles are seen
            return f"{value:5.2f} m" if math.isfinite(value) else "   -  "

        line = (
            f"t={now() - self.run.t0:7.1f}s  {self.run.current}  err={metres(fleet.formation_error_m)}  "
            f"min sep={metres(fleet.min_separation_m)}  ticks={fleet.stats.ticks}"
        )
        try:
            print("\r\x1b[2K" + line[:160], end="", file=self.stream, flush=True)
        except OSError:
            self.live = False
            return
        self._shown = True

    def _clear(self) -> None:
        if self._shown:
            print("\r\x1b[2K", end="", file=self.stream)
            self._shown = False

    def close(self) -> None:
        try:
            self._clear()
            self.stream.flush()
        except OSError:
            pass


def _add_backend_arguments(parser: argparse.ArgumentParser) -> None:
    """The options that choose what flies (read in one place: :func:`_backend_choice`)."""
    parser.add_argument(
        "--backend", choices=BACKENDS, help="vehicle backend (default: mock; mavsdk with --connect or --px4)"
    )
    parser.add_argument(
        "--connect", action="append", metavar="URL", default=[],
        help="MAVSDK connection URL of one vehicle, e.g. udpin://0.0.0.0:14540 (repeat per vehicle)",
    )
    parser.add_argument(
        "--px4", type=int, metavar="N",
        help="N local PX4 SITL (or `swarmctl sim`) vehicles on udp 14540..14540+N-1, sysid K+1",
    )


def _add_view_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--view", nargs="?", const="127.0.0.1:0", metavar="HOST:PORT",
        help="serve a live web view of the swarm (default 127.0.0.1 and a free port; the URL is printed)",
    )
    parser.add_argument(
        "--view-public", action="store_true", help="allow --view to bind an address other than loopback"
    )


def _check_view(args: argparse.Namespace) -> None:
    """A bad or non-loopback --view (without --view-public) is refused before anything connects."""
    if getattr(args, "view", None) is not None:
        from swarmctl.view.server import check_bind, parse_view_address

        check_bind(parse_view_address(args.view), args.view_public)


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
    _add_backend_arguments(fly)
    fly.add_argument(
        "--speed", default="1", help="simulated time factor for the mock backend: a number >= 1, or 'max'"
    )
    fly.add_argument("--log", metavar="DIR", help="write the flight log (ticks.csv, events.csv) to DIR")
    fly.add_argument("--summary", metavar="FILE", help="write the flight summary as JSON to FILE")
    fly.add_argument("--seed", type=int, help="override the mission's seed (simulated backends)")
    fly.add_argument(
        "--on-interrupt", choices=("land", "hold"), default="land",
        help="what every vehicle does on Ctrl-C or SIGTERM in flight (default: land)",
    )
    fly.add_argument("--quiet", action="store_true", help="no progress output")
    fly.add_argument(
        "--interactive", action="store_true",
        help="fly the mission with the shell's prompt: pause, resume, or take over with any command",
    )
    fly.add_argument(
        "--no-preflight", action="store_true",
        help="skip the pre-flight conflict check (the mission's plan predicted on the PX4-like model before "
        "anything connects); for users who know what they are doing: a plan that collides then flies",
    )
    _add_view_arguments(fly)

    shell = sub.add_parser(
        "shell", help="fly the swarm by hand: an interactive command shell (or a script on stdin)",
        description="Fly the swarm by hand, one command at a time; `help` lists the commands. From a pipe or a "
        "file, commands run line by line. End of input lands the swarm and exits 0; Ctrl-C lands and exits 130.",
    )
    _add_backend_arguments(shell)
    shell.add_argument(
        "--vehicles", type=int, metavar="N", help="number of vehicles (default: one per connection, mock: 4)"
    )
    shell.add_argument("--log", metavar="DIR", help="write the flight log (ticks.csv, events.csv) to DIR")
    shell.add_argument("--summary", metavar="FILE", help="write the session summary as JSON to FILE")
    shell.add_argument(
        "--speed", default="1",
        help="simulated time factor for the mock backend with scripted input: a number >= 1, or 'max'",
    )
    _add_view_arguments(shell)
    fly.add_argument(
        "--plot", action="store_true", help="at the end of the flight, draw the figures into the --log DIR"
    )

    validate = sub.add_parser(
        "validate", help="check a mission file without flying: its syntax, then its predicted flight",
        description="Check mission files without flying: the syntax and limits, then the pre-flight prediction "
        "(the plan flown on the PX4-like model: closest approach per step). Exit 2 if a file is invalid, or if "
        "its prediction comes closer than collision_distance_m and it does not declare expect_collisions: true.",
    )
    validate.add_argument("mission", nargs="+")
    validate.add_argument("--vehicles", type=int, help="number of vehicles available (connections)")
    validate.add_argument(
        "--no-predict", action="store_true", help="check the syntax and limits only (no prediction)"
    )
    validate.add_argument(
        "--plot", metavar="DIR",
        help="draw the predicted flight into DIR: its log and figures (a subdirectory per file if several)",
    )

    # Listed for --help only: main() hands their arguments to their own parsers.
    sub.add_parser("sim", help="run N PX4-like MAVLink vehicles (see `swarmctl sim --help`)", add_help=False)
    sub.add_parser("experiments", help="the paper's experiments, closed loop without asyncio", add_help=False)

    bench = sub.add_parser("bench", help="benchmarks: control step, mock mission real-time factor")
    bench.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    bench.add_argument("--quick", action="store_true", help="fewer repetitions")

    from swarmctl.plot import add_arguments as add_plot_arguments

    plot = sub.add_parser(
        "plot", help="figures (PNG and SVG) from a flight log",
        description="Trajectories, per-axis response, formation error and disturbance estimate of a flight log.",
    )
    add_plot_arguments(plot)

    from swarmctl.compare import add_arguments as add_compare_arguments

    compare = sub.add_parser(
        "compare", help="ADRC against P and PID under wind, gusts and noise (markdown table, figures)",
        description="Fly missions with ADRC, P and PID under wind, gusts and noise; print a markdown table.",
    )
    add_compare_arguments(compare)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    # `sim` and `experiments` own their options (including --help): hand them everything after the name.
    delegated = {"sim": "swarmctl.sim", "experiments": "swarmctl.control.experiments"}
    if argv and argv[0] in delegated:
        import importlib

        try:
            return int(importlib.import_module(delegated[argv[0]]).main(argv[1:]) or 0)
        except ConfigError as exc:
            print(f"swarmctl: {exc}", file=sys.stderr)
            return 2
    parser = _parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        if args.command == "fly":
            return _fly(args)
        if args.command == "shell":
            return _shell(args)
        if args.command == "validate":
            return _validate(args)
        if args.command == "bench":
            from swarmctl.bench import main as bench_main

            return bench_main(json_path=args.json, quick=args.quick)
        if args.command == "plot":
            from swarmctl.plot import describe, plot_log

            print(describe(plot_log(args.logdir, args.out, args.vehicle)))
            return 0
        if args.command == "compare":
            from swarmctl.compare import run as compare_run

            return compare_run(args)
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
    if urls:
        from swarmctl.vehicles.mavsdk import parse_connection_url

        seen: dict[object, str] = {}
        for url in urls:  # malformed or repeated URLs are refused before anything is opened
            endpoint = parse_connection_url(url)
            if endpoint in seen:
                raise ConfigError(f"--connect {url}: {endpoint} is also given as {seen[endpoint]!r}; one per vehicle")
            seen[endpoint] = url
    return backend, urls


MAX_SEED = 2**32 - 1


def check_outputs(args: argparse.Namespace) -> None:
    """Refuse, before anything connects, an output the flight could not write at its end: ``--log DIR`` must
    be (or become) a writable directory, ``--summary FILE`` a writable file that is not a directory.

    The checks write: the log directory is created, and a probe file is made and removed in it, since
    permissions alone do not tell (root may write almost anywhere by mode, yet not into /proc).
    """
    log = getattr(args, "log", None)
    summary = getattr(args, "summary", None)
    if log is not None:
        if not log.strip():
            raise ConfigError("--log: the directory name is empty; allowed: a directory (created if missing)")
        _check_directory(Path(log), "--log")
    if summary is not None:
        path = Path(summary)
        if summary == "" or path.is_dir() or summary.endswith("/"):
            raise ConfigError(f"--summary {summary}: is a directory; allowed: a file name, e.g. summary.json")
        if path.exists():
            try:
                with open(path, "a"):
                    pass
            except OSError as exc:
                raise ConfigError(f"--summary {summary}: cannot write ({_reason(exc)}); allowed: a writable file") from None
        else:
            _check_directory(path.parent, f"--summary {summary}: its directory")
        if log is not None and path.resolve() in {(Path(log) / n).resolve() for n in ("ticks.csv", "events.csv")}:
            raise ConfigError(f"--summary {summary}: is a file of the --log directory; allowed: another file")


def _reason(exc: OSError) -> str:
    return exc.strerror or type(exc).__name__


def _check_directory(path: Path, what: str) -> None:
    """``path`` exists (created if missing) as a directory in which files can be created; else ConfigError."""
    import tempfile

    shown = what if what.endswith("directory") else f"{what} {path}"
    if path.exists() and not path.is_dir():
        raise ConfigError(f"{shown}: is not a directory; allowed: a directory (created if missing)")
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".swarmctl-probe-"):
            pass
    except OSError as exc:
        raise ConfigError(
            f"{shown}: cannot write there ({_reason(exc)}); allowed: a writable directory"
        ) from None


def _check_vehicles(vehicles: int | None) -> None:
    from swarmctl.mission import MAX_VEHICLES

    if vehicles is not None and not 1 <= vehicles <= MAX_VEHICLES:
        raise ConfigError(f"--vehicles {vehicles}: out of range; allowed: an integer 1..{MAX_VEHICLES}")


def _check_seed(seed: int | None) -> None:
    if seed is not None and not 0 <= seed <= MAX_SEED:
        raise ConfigError(f"--seed {seed}: out of range; allowed: an integer 0..{MAX_SEED}")


def _fly(args: argparse.Namespace) -> int:
    from swarmctl import clock
    from swarmctl.mission import load_mission

    if args.plot and not args.log:
        raise ConfigError("--plot draws the figures from the flight log: give --log DIR too")
    _check_seed(args.seed)
    backend, urls = _backend_choice(args)
    try:
        speed = clock.parse_speed(args.speed)
    except ValueError as exc:
        raise ConfigError(f"--speed: {exc}") from None
    if backend != "mock" and speed != 1.0:
        raise ConfigError("--speed: only the mock backend can fly faster than real time; use --speed 1")
    mission = load_mission(args.mission, vehicles_available=len(urls) if urls else None)
    for warning in mission.warnings:
        print(warning, file=sys.stderr)
    if backend != "mock" and mission.faults:
        raise ConfigError(
            f"{mission.source}:{mission.faults[0].line}: faults: can only be injected into the mock swarm; "
            "allowed: drop the faults section, or give `swarmctl sim` its --fault options"
        )
    if args.seed is not None:
        from dataclasses import replace

        mission = replace(mission, seed=args.seed)
    check_outputs(args)
    _check_view(args)
    if not args.no_preflight and not _preflight(mission, args.quiet):
        return 2
    if args.interactive or args.view is not None:  # the page's commands go through the shell's session
        from swarmctl.shell import shell_main

        return shell_main(args, backend, urls, speed, mission)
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
        with contextlib.suppress(OSError):  # stderr closed (`| head`): the summary file has it all
            _print_result(summary, sys.stderr)
    if args.plot:
        _plot_flight(args, mission)
    return code


def _preflight(mission: Any, quiet: bool) -> bool:
    """``fly``'s pre-flight check, before anything connects: predict the plan, say the result in one line; on a
    conflict the mission does not expect, print the one refusal line and return False (nothing flies)."""
    from swarmctl.preflight import predict

    prediction = predict(mission)
    if prediction.refused:  # the one line (a prediction cut short by the conflict itself needs no more)
        print(prediction.refusal(), file=sys.stderr)
        return False
    warning = prediction.incomplete()
    if warning is not None:
        print(warning, file=sys.stderr)
    if not quiet:
        print(f"pre-flight: {prediction.verdict()}", file=sys.stderr)
    return True


def _validate(args: argparse.Namespace) -> int:
    """``swarmctl validate``: each file's ok line (or its error), then its prediction unless ``--no-predict``."""
    from swarmctl.mission import validate_command

    _check_vehicles(args.vehicles)
    if args.plot is not None:
        if args.no_predict:
            raise ConfigError("--plot draws the predicted flight; allowed: --plot DIR without --no-predict")
        if not args.plot.strip():
            raise ConfigError("--plot: the directory name is empty; allowed: a directory (created if missing)")
        _check_directory(Path(args.plot), "--plot")
    codes = []
    used: set[str] = set()
    for k, path in enumerate(args.mission):
        plot_dir = None
        if args.plot is not None and len(args.mission) > 1:  # one subdirectory per file, named after it
            name = Path(path).stem or "mission"
            name = name if name not in used else f"{name}-{k + 1}"
            used.add(name)
            plot_dir = Path(args.plot) / name
        elif args.plot is not None:
            plot_dir = Path(args.plot)
        check = None if args.no_predict else functools.partial(_predicted, plot_dir=plot_dir)
        codes.append(validate_command(path, args.vehicles, check))
    return max(codes)


def _predicted(mission: Any, plot_dir: Path | None = None) -> int:
    """The prediction of a valid mission: a line per step, the verdict (and with ``plot_dir`` its log and
    figures there); 2 and the refusal line on a conflict the mission does not expect."""
    from swarmctl.preflight import predict

    prediction = predict(mission, log_dir=plot_dir)
    print("\n".join(prediction.step_lines()))
    warning = prediction.incomplete()
    if warning is not None and not prediction.refused:  # a refusal is one line (the step lines show the rest)
        print(warning, file=sys.stderr)
    print(f"  {prediction.verdict()}")
    if plot_dir is not None:
        from swarmctl.preview import plot_prediction

        try:
            for figure in plot_prediction(prediction, mission, plot_dir):
                print(f"  {figure}")
        except ConfigError as exc:  # e.g. the prediction ended before the formation loop ran
            print(f"swarmctl: no figures: {exc}", file=sys.stderr)
    if prediction.refused:
        print(prediction.refusal(), file=sys.stderr)
        return 2
    return 0


def _plot_flight(args: argparse.Namespace, mission: Any) -> None:
    """``fly --plot``: record what the figures need to know about the mission, then draw them into the log."""
    from swarmctl.plot import describe, plot_log, write_mission_info

    write_mission_info(args.log, mission)
    try:
        report = plot_log(args.log)
    except ConfigError as exc:  # e.g. aborted before the formation loop ran: the flight's exit code stands
        print(f"swarmctl: no figures: {exc}", file=sys.stderr)
        return
    if not args.quiet:
        print(describe(report), file=sys.stderr)


def _shell(args: argparse.Namespace) -> int:
    from swarmctl import clock
    from swarmctl.shell import shell_main

    backend, urls = _backend_choice(args)
    _check_view(args)
    try:
        speed = clock.parse_speed(args.speed)
    except ValueError as exc:
        raise ConfigError(f"--speed: {exc}") from None
    if backend != "mock" and speed != 1.0:
        raise ConfigError("--speed: only the mock backend can fly faster than real time; use --speed 1")
    _check_vehicles(args.vehicles)
    check_outputs(args)
    return shell_main(args, backend, urls, speed)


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
    from swarmctl.log import FlightLog, console_listener
    from swarmctl.replay import MissionRun, build_fleet, fly_mission

    async with open_backend(backend, urls, mission) as swarm:
        log = FlightLog(args.log, [v.name for v in swarm.vehicles])
        log.listener = console_listener(progress.event, log.names)
        try:
            fleet = build_fleet(mission, swarm.vehicles, log)
            fleet.on_tick = progress.tick
            fleet.on_connect_progress = connect_reporter(progress.event, backend, urls)
            run = MissionRun(mission, fleet, backend, on_event=progress.event)
            progress.run = run
            code = await fly_mission(run, interrupt_action=args.on_interrupt)
            summary.update(run.summary())
        finally:
            log.close()
    return code


def _natural(name: str) -> tuple[str, int]:
    """``uav2`` before ``uav10``: the order of the fleet's default names."""
    stem = name.rstrip("0123456789")
    digits = name[len(stem):]
    return stem, int(digits) if digits else -1


def connect_reporter(
    write: Callable[[str], None], backend: str, urls: list[str]
) -> Callable[[list[str], list[str]], None]:
    """The line a connect still waiting shows: ``2/4 connected; waiting for uav3 on udp 14542, ...``."""

    def where(name: str) -> str:
        index = int(name.removeprefix("uav")) - 1 if name.removeprefix("uav").isdigit() else -1
        if backend == "mock" or not 0 <= index < len(urls):
            return name
        from swarmctl.vehicles.mavsdk import parse_connection_url

        endpoint = parse_connection_url(urls[index])
        kind = endpoint.kind.split("-")[0]
        return f"{name} on {kind} {endpoint.port}" if endpoint.port else f"{name} on {endpoint}"

    def report(connected: list[str], waiting: list[str]) -> None:
        from swarmctl.fleet.plural import names_text

        total = len(connected) + len(waiting)
        if len(waiting) > 3:  # short at any N: the names only (the ports follow from them)
            awaited = names_text(waiting, sorted([*connected, *waiting], key=_natural))
        else:
            awaited = ", ".join(where(n) for n in waiting)
        write(f"{len(connected)}/{total} connected; waiting for {awaited}")

    return report


def _collisions_text(summary: dict[str, Any]) -> str:
    """``collisions 1 (unexpected: exit 3)``, ``collisions 1 (expected)``, ``collisions 0``; then near misses."""
    from swarmctl.replay import EXIT_CODES

    collisions = summary["collisions"]
    why = ""
    if collisions and summary.get("unexpected_collisions"):
        code = summary.get("exit_code")
        why = f" (unexpected: exit {code})" if code == EXIT_CODES["collided"] else " (unexpected)"
    elif collisions:
        why = " (expected)"
    return f"collisions {collisions}{why}; near misses {summary.get('near_misses', 0)}"


def _print_result(summary: dict[str, Any], stream: TextIO) -> None:
    if not summary:
        return
    sep = summary.get("min_separation_m")
    steps = [s for s in summary["steps"] if s["kind"] == "formation"]
    settled = sum(1 for s in steps if s["t_settled_s"] is not None)
    print(
        f"{summary['mission']}: {summary['outcome']} in {summary['duration_s']:.1f} s; "
        f"formations settled {settled}/{len(steps)}; min separation "
        f"{'n/a' if sep is None else f'{sep:.2f} m'}; {_collisions_text(summary)}; "
        f"all landed {'yes' if summary['all_landed'] else 'NO'}; loop {summary['loop']['ticks']} ticks, "
        f"{summary['loop']['overruns']} overruns",
        file=stream,
    )
    if summary.get("error"):
        print(f"error: {summary['error']}", file=stream)


if __name__ == "__main__":
    raise SystemExit(main())

"""The ``swarmctl`` command line: fly, validate, sim, experiments, bench, plot, compare.

Exit codes: 0 the mission completed, 1 it was aborted (the swarm was landed), 2 bad input, or a plan the
pre-flight check refuses (:mod:`swarmctl.mission.preflight`; nothing flew), 3 the mission flew but vehicles collided and it
did not expect them to (instead of 0 or 1), 130 interrupted by Ctrl-C, 143 by SIGTERM (decided in one place:
:func:`swarmctl.mission.replay.exit_code`). Errors are one line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import logging
import os
import sys
from collections.abc import AsyncIterator, Callable
from pathlib import Path
from typing import TYPE_CHECKING

from swarmctl import __version__
from swarmctl.argv import MAX_SEED, ArgumentParser
from swarmctl.backends import BACKENDS, open_backend
from swarmctl.errors import ConfigError, SwarmError
from swarmctl.outputs import (
    Progress,
    check_directory,
    check_outputs,
    connect_reporter,
    plot_flight,
    prediction_report,
    preflight_report,
    print_result,
    write_summary,
)

if TYPE_CHECKING:
    from swarmctl.mission import Mission
    from swarmctl.mission.replay import MissionRun
    from swarmctl.view.server import ViewServer

    SubParsers = argparse._SubParsersAction[ArgumentParser]  # what add_subparsers returns

__all__ = ["main"]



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
    elif getattr(args, "view_public", False):
        raise ConfigError("--view-public lets --view bind a public address: give --view ADDRESS too")


def _parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(
        prog="swarmctl",
        description="Fly a swarm of PX4 quadrotors in formation (virtual leader-follower, ADRC, repulsion).",
    )
    parser.add_argument("--version", action="version", version=f"swarmctl {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging on stderr")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_fly_parser(sub)
    _add_shell_parser(sub)
    _add_validate_parser(sub)
    _add_tool_parsers(sub)
    return parser


def _add_fly_parser(sub: SubParsers) -> None:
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
    fly.add_argument(
        "--plot", action="store_true", help="at the end of the flight, draw the figures into the --log DIR"
    )


def _add_shell_parser(sub: SubParsers) -> None:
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


def _add_validate_parser(sub: SubParsers) -> None:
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


def _add_tool_parsers(sub: SubParsers) -> None:
    # Listed for --help only: main() hands their arguments to their own parsers.
    sub.add_parser("sim", help="run N PX4-like MAVLink vehicles (see `swarmctl sim --help`)", add_help=False)
    sub.add_parser("experiments", help="the paper's experiments, closed loop without asyncio", add_help=False)

    bench = sub.add_parser("bench", help="benchmarks: control step, mock mission real-time factor")
    bench.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    bench.add_argument("--quick", action="store_true", help="fewer repetitions")
    bench.add_argument("--mavsdk-scale", metavar="N@HZ,...", help="only this: N vehicles at HZ over MAVSDK")
    bench.add_argument("--results", metavar="DIR", help="also put what is printed into DIR/results.md (docs/)")

    from swarmctl.report.plot import add_arguments as add_plot_arguments

    plot = sub.add_parser(
        "plot", help="figures (PNG and SVG) from a flight log",
        description="Trajectories, per-axis response, formation error and disturbance estimate of a flight log.",
    )
    add_plot_arguments(plot)

    from swarmctl.study.compare import add_arguments as add_compare_arguments

    compare = sub.add_parser(
        "compare", help="ADRC against P and PID under wind, gusts and noise (markdown table, figures)",
        description="Fly missions with ADRC, P and PID under wind, gusts and noise; print a markdown table.",
    )
    add_compare_arguments(compare)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    # `sim` and `experiments` own their options (including --help): hand them everything after the name.
    delegated = {"sim": "swarmctl.sim", "experiments": "swarmctl.study.experiments"}
    if argv and argv[0] in delegated:
        import importlib

        try:
            return int(importlib.import_module(delegated[argv[0]]).main(argv[1:]) or 0)
        except ConfigError as exc:
            return _failed(exc)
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
            from swarmctl.study.bench import main as bench_main

            return bench_main(
                json_path=args.json, quick=args.quick, mavsdk_scale=args.mavsdk_scale, results=args.results
            )
        if args.command == "plot":
            from swarmctl.report.plot import describe, plot_log

            print(describe(plot_log(args.logdir, args.out, args.vehicle)))
            return 0
        if args.command == "compare":
            from swarmctl.study.compare import run as compare_run

            return compare_run(args)
    except SwarmError as exc:  # bad input (ConfigError) exits 2, a flight error 1
        return _failed(exc)
    except KeyboardInterrupt:
        print("swarmctl: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # What reads our output went away (`| head`): nothing more to say, and Python's own flush at exit must
        # not fail on the closed pipe either. 141: as a program ended by SIGPIPE.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    parser.error(f"unknown command {args.command!r}")
    return 2


def _failed(exc: SwarmError) -> int:
    """An error the user is told: one line on stderr, then its exit code."""
    print(f"swarmctl: {exc}", file=sys.stderr)
    return exc.exit_code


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
        for url in urls:  # malformed or repeated URLs (a port listened on twice) are refused before anything opens
            endpoint = parse_connection_url(url)
            if endpoint.occupies in seen:
                raise ConfigError(
                    f"--connect {url}: {endpoint} is also given as {seen[endpoint.occupies]!r}; one per vehicle"
                )
            seen[endpoint.occupies] = url
    return backend, urls


def _check_vehicles(vehicles: int | None) -> None:
    from swarmctl.mission import MAX_VEHICLES

    if vehicles is not None and not 1 <= vehicles <= MAX_VEHICLES:
        raise ConfigError(f"--vehicles {vehicles}: out of range; allowed: an integer 1..{MAX_VEHICLES}")


def _check_seed(seed: int | None) -> None:
    if seed is not None and not 0 <= seed <= MAX_SEED:
        raise ConfigError(f"--seed {seed}: out of range; allowed: an integer 0..{MAX_SEED}")


def _speed(text: str, backend: str) -> float:
    """``--speed``: a time factor >= 1 or ``max``; faster than real time only on the mock backend."""
    from swarmctl import clock

    try:
        speed = clock.parse_speed(text)
    except ValueError as exc:
        raise ConfigError(f"--speed: {exc}") from None
    if backend != "mock" and speed != 1.0:
        raise ConfigError("--speed: only the mock backend can fly faster than real time; use --speed 1")
    return speed


def _fly(args: argparse.Namespace) -> int:
    from swarmctl import clock
    from swarmctl.mission import load_mission

    if args.plot and not args.log:
        raise ConfigError("--plot draws the figures from the flight log: give --log DIR too")
    _check_seed(args.seed)
    backend, urls = _backend_choice(args)
    speed = _speed(args.speed, backend)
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
    if args.no_preflight:
        if not args.quiet:
            print("pre-flight: skipped (--no-preflight): the plan is not checked for conflicts", file=sys.stderr)
    elif not preflight_report(mission, args.quiet):
        return 2
    if args.interactive or args.view is not None:  # the page's commands go through the shell's session
        return _run_shell(args, backend, urls, speed, mission)
    progress = Progress(sys.stderr, live=None if not args.quiet else False)
    if args.quiet:
        progress.event = lambda text: None  # type: ignore[method-assign]
    summary: dict[str, object] = {}
    try:
        code = clock.run(_fly_backend(backend, urls, mission, args, progress, summary), speed)
    finally:
        progress.close()
        write_summary(args.summary, summary)
    with contextlib.suppress(OSError):  # stderr closed (`| head`): the summary file has it all
        if not args.quiet:
            print_result(summary, sys.stderr)
        elif summary.get("error"):  # quiet hides the progress and the result, never why a flight failed
            print(f"error: {summary['error']}", file=sys.stderr)
    if args.plot:
        plot_flight(args.log, mission, args.quiet)
    return code


def _validate(args: argparse.Namespace) -> int:
    """``swarmctl validate``: each file's ok line (or its error), then its prediction unless ``--no-predict``."""
    from swarmctl.mission import validate_command

    _check_vehicles(args.vehicles)
    if args.plot is not None:
        if args.no_predict:
            raise ConfigError("--plot draws the predicted flight; allowed: --plot DIR without --no-predict")
        if not args.plot.strip():
            raise ConfigError("--plot: the directory name is empty; allowed: a directory (created if missing)")
        check_directory(Path(args.plot), "--plot")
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
        check = None if args.no_predict else functools.partial(prediction_report, plot_dir=plot_dir)
        codes.append(validate_command(path, args.vehicles, check))
    return max(codes)


def _shell(args: argparse.Namespace) -> int:
    backend, urls = _backend_choice(args)
    _check_view(args)
    speed = _speed(args.speed, backend)
    _check_vehicles(args.vehicles)
    check_outputs(args)
    return _run_shell(args, backend, urls, speed)


def _run_shell(
    args: argparse.Namespace, backend: str, urls: list[str], speed: float, mission: Mission | None = None
) -> int:
    """``swarmctl shell`` (``mission`` None) and ``swarmctl fly MISSION --interactive`` (or ``--view``): a shell
    session; returns the exit code."""
    from swarmctl import clock

    watch_only = mission is not None and not getattr(args, "interactive", False)  # fly --view: the page commands, no prompt
    terminal = sys.stdin.isatty() and sys.stdout.isatty() and not watch_only
    if terminal and speed != 1.0:
        raise ConfigError("--speed: faster than real time only for scripted input (stdin not a terminal)")
    base = mission if mission is not None else _shell_mission(args, urls)
    lines = "watch" if watch_only else "terminal" if terminal else "script"
    summary: dict[str, object] = {}
    try:
        code = clock.run(_shell_flight(args, backend, urls, base, mission, lines, summary), speed)
    finally:
        write_summary(args.summary, summary)
    print_result(summary, sys.stdout)
    return code


def _shell_mission(args: argparse.Namespace, urls: list[str]) -> Mission:
    """The mission ``swarmctl shell`` flies: ``--vehicles`` vehicles (default one per connection, mock 4)."""
    from swarmctl.shell import shell_mission

    available = len(urls) if urls else None
    vehicles = args.vehicles if args.vehicles is not None else (available or 4)
    if not 1 <= vehicles <= 1000:
        raise ConfigError(f"--vehicles {vehicles}: allowed 1..1000")
    if available is not None and vehicles > available:
        raise ConfigError(f"--vehicles {vehicles}: only {available} connection{'s' if available > 1 else ''} given; one per vehicle")
    return shell_mission(vehicles)


async def _shell_flight(
    args: argparse.Namespace, backend: str, urls: list[str], base: Mission, mission: Mission | None, lines: str,
    summary: dict[str, object],
) -> int:
    """Open the backend, the log and the web view (``--view``), then the session with its ``lines``."""
    from swarmctl.console import ConsoleWriter
    from swarmctl.view.server import start_view

    write = ConsoleWriter()  # to the sys.stdout of the moment: above the prompt inside patch_stdout
    try:
        async with _flight(args, backend, urls, base, write) as run:
            view = await start_view(args, run, write)  # None without --view
            try:
                code = await _shell_session(run, view, write, mission, lines)
                summary.update(run.summary())
            finally:
                if view is not None:
                    await view.close()
    finally:
        write.close()
    return code


async def _shell_session(
    run: MissionRun, view: ViewServer | None, write: Callable[[str], None], mission: Mission | None, lines: str
) -> int:
    """The session, its lines typed at the terminal, sent by the web page only (``fly --view``) or read from
    stdin (a script)."""
    from swarmctl.shell import PromptSource, ScriptSource, Shell, history_path, run_session, status_line
    from swarmctl.view.server import WatchSource, attaching

    if lines == "terminal":
        from prompt_toolkit.patch_stdout import patch_stdout

        shells: list[Shell] = []

        def toolbar() -> str:
            return status_line(run.fleet, shells[0].formation, shells[0].flight.shown_state) if shells else ""

        prompt = PromptSource(toolbar, history_path())
        with patch_stdout():
            return await run_session(run, prompt, write, mission=mission, on_shell=attaching(shells.append, view))
    if lines == "watch":
        watch = WatchSource()
        return await run_session(run, watch, write, mission=mission, on_shell=attaching(watch, view))
    script = ScriptSource(sys.stdin)
    try:
        return await run_session(run, script, write, mission=mission, on_shell=attaching(view))
    finally:
        script.close()


async def _fly_backend(
    backend: str, urls: list[str], mission: Mission, args: argparse.Namespace, progress: Progress,
    summary: dict[str, object],
) -> int:
    from swarmctl.mission.replay import fly_mission

    async with _flight(args, backend, urls, mission, progress.event) as run:
        run.fleet.on_tick = progress.tick
        progress.run = run
        code = await fly_mission(run, interrupt_action=args.on_interrupt)
        summary.update(run.summary())
    return code


@contextlib.asynccontextmanager
async def _flight(
    args: argparse.Namespace, backend: str, urls: list[str], mission: Mission, write: Callable[[str], None]
) -> AsyncIterator[MissionRun]:
    """The run of ``mission`` on the backend opened and its flight log (``--log``); its events, incidents and
    connect progress are written with ``write``."""
    from swarmctl.mission.replay import MissionRun, build_fleet
    from swarmctl.report.log import FlightLog, console_listener

    async with open_backend(backend, urls, mission) as swarm:
        log = FlightLog(args.log, [v.name for v in swarm.vehicles])
        log.listener = console_listener(write, log.names)
        try:
            fleet = build_fleet(mission, swarm.vehicles, log)
            fleet.on_connect_progress = connect_reporter(write, backend, urls)
            yield MissionRun(mission, fleet, backend, on_event=write)
        finally:
            log.close()


if __name__ == "__main__":
    raise SystemExit(main())

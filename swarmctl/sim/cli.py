"""``swarmctl sim``: run N PX4-like MAVLink vehicles until SIGINT/SIGTERM.

Faults (``--fault``, repeatable) are ``AT,SYSID,KIND[,ARG...]`` with AT in simulated seconds since start:

=================================  ===========================================================
``AT,S,drop_link[,DURATION]``      stop sending and receiving (until DURATION passes, else for good)
``AT,S,freeze[,DURATION]``         motion messages stop; ``freeze_repeat`` repeats the last sample
``AT,S,nan[,DURATION]``            float motion fields NaN, GLOBAL_POSITION_INT/GPS_RAW_INT withheld
``AT,S,refuse,MAV_CMD[,TIMES]``    the next TIMES (default 1) commands MAV_CMD get TEMPORARILY_REJECTED
``AT,S,kill``                      the vehicle dies for good
``AT,S,gust,N,E,D,DURATION``       extra drift velocity (m/s) for DURATION seconds
=================================  ===========================================================
"""

from __future__ import annotations

import argparse
import asyncio
import math
import multiprocessing
import multiprocessing.connection
import os
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

from swarmctl import clock
from swarmctl.argv import explained, non_negative_number, seed
from swarmctl.control.dynamics import MODEL_FIELDS, WindParams, model_option
from swarmctl.errors import ConfigError
from swarmctl.settings import parse_assignments
from swarmctl.sim.swarm import DEFAULT_HOME, SimConfig, SimSwarm
from swarmctl.sim.vehicle import SimVehicle

__all__ = ["FaultSpec", "banner", "build_parser", "main", "parse_fault", "parts"]


class _ArgumentError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise _ArgumentError(explained(message, "swarmctl sim"))


def _three_floats(text: str, flag: str) -> tuple[float, float, float]:
    try:
        values = tuple(float(part) for part in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3:
        raise ConfigError(f"{flag} needs 3 comma-separated numbers, got {text!r}")
    return values[0], values[1], values[2]


@dataclass(frozen=True)
class FaultSpec:
    at_s: float
    sysid: int
    kind: str
    args: tuple[float, ...]

    def apply(self, vehicle: SimVehicle) -> None:
        a = self.args
        duration = a[0] if a else None
        if self.kind == "drop_link":
            vehicle.drop_link(duration)
        elif self.kind == "freeze":
            vehicle.freeze_telemetry(duration)
        elif self.kind == "freeze_repeat":
            vehicle.freeze_telemetry(duration, repeat=True)
        elif self.kind == "nan":
            vehicle.nan_telemetry(duration)
        elif self.kind == "refuse":
            vehicle.refuse_command(int(a[0]), int(a[1]) if len(a) > 1 else 1)
        elif self.kind == "kill":
            vehicle.kill()
        elif self.kind == "gust":
            vehicle.gust((a[0], a[1], a[2]), a[3])


_FAULT_ARITY = {
    "drop_link": (0, 1),
    "freeze": (0, 1),
    "freeze_repeat": (0, 1),
    "nan": (0, 1),
    "refuse": (1, 2),
    "kill": (0, 0),
    "gust": (4, 4),
}


_FAULT_ALIASES = {"freeze_telemetry": "freeze", "nan_telemetry": "nan"}
"""A mission's ``faults:`` names for the same faults."""
FAULT_HELP = (
    "inject a fault AT seconds after start into SYSID (repeatable): drop_link[,S], freeze[,S] (or "
    "freeze_telemetry), freeze_repeat[,S], nan[,S] (or nan_telemetry), refuse,MAV_CMD[,TIMES], kill, "
    "gust,VN,VE,VD,S; S: how long, in seconds (default: for good)"
)


def parse_fault(text: str, n: int) -> FaultSpec:
    """Parse ``AT,SYSID,KIND[,ARG...]``; raises ConfigError naming what is allowed."""
    parts = [part.strip() for part in text.split(",")]
    if len(parts) >= 3:
        parts[2] = _FAULT_ALIASES.get(parts[2], parts[2])
    kinds = ", ".join(_FAULT_ARITY)
    if len(parts) < 3 or parts[2] not in _FAULT_ARITY:
        raise ConfigError(f"--fault {text!r}: expected AT,SYSID,KIND[,ARG...] with KIND one of {kinds}")
    try:
        at_s, sysid = float(parts[0]), int(parts[1])
        args = tuple(float(part) for part in parts[3:])
    except ValueError as exc:
        raise ConfigError(f"--fault {text!r}: AT, SYSID and arguments must be numbers") from exc
    low, high = _FAULT_ARITY[parts[2]]
    if not low <= len(args) <= high:
        raise ConfigError(f"--fault {text!r}: {parts[2]} takes {low} to {high} arguments")
    if not 1 <= sysid <= n:
        raise ConfigError(f"--fault {text!r}: SYSID must be 1..{n}")
    kind = parts[2]
    # The limits of a mission's faults: a fault that never ends, or never comes, is refused, not flown.
    if not 0.0 <= at_s <= MAX_FAULT_S:
        raise ConfigError(f"--fault {text!r}: AT must be 0..{MAX_FAULT_S:g} seconds after start")
    if kind == "refuse":
        command, times = args[0], args[1] if len(args) > 1 else 1.0
        if not (command.is_integer() and 0 <= command <= 65535 and times.is_integer() and 1 <= times <= 1000):
            raise ConfigError(f"--fault {text!r}: refuse takes a MAV_CMD number 0..65535 and TIMES 1..1000")
    elif kind == "gust":
        if not all(math.isfinite(v) and abs(v) <= 30.0 for v in args[:3]) or not 0.0 < args[3] <= MAX_FAULT_S:
            raise ConfigError(f"--fault {text!r}: gust takes VN,VE,VD each within +-30 m/s and S > 0 and <= {MAX_FAULT_S:g}")
    elif args and not 0.0 < args[0] <= MAX_FAULT_S:
        raise ConfigError(f"--fault {text!r}: S (how long) must be > 0 and <= {MAX_FAULT_S:g} seconds")
    return FaultSpec(at_s, sysid, kind, args)


MAX_FAULT_S = 3600.0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="swarmctl sim", description="Run N PX4-like MAVLink vehicles (sysid K+1 -> UDP base+K)."
    )
    parser.add_argument("--vehicles", type=int, required=True, help="number of vehicles N")
    parser.add_argument("--base-port", type=int, default=14540, help="vehicle K sends to 127.0.0.1:BASE+K")
    parser.add_argument("--home", default=",".join(map(str, DEFAULT_HOME)), help="LAT,LON,ALT of vehicle 1")
    parser.add_argument("--spacing", type=float, default=5.0, help="spawn spacing, metres")
    parser.add_argument(
        "--layout",
        default="grid",
        help="spawn layout: grid (north first, like PX4 SITL), row (east), column (south) or rows "
        "(east first, rows going south: a mission's spawn grid)",
    )
    parser.add_argument("--speed-factor", type=float, default=1.0, help="simulated seconds per wall second")
    parser.add_argument("--wind", default="0,0,0", help="mean wind N,E,D in m/s")
    parser.add_argument("--gust-std", type=float, default=0.0, help="standard deviation of gusts, m/s")
    parser.add_argument(
        "--estimator-drift",
        type=float,
        default=0.0,
        metavar="MPS",
        help="std of each vehicle's velocity-estimate drift, m/s (real PX4 SITL: 0.2)",
    )
    parser.add_argument("--seed", type=seed, default=0)
    parser.add_argument("--boot-delay", type=non_negative_number, default=1.5, help="seconds until ready to arm")
    parser.add_argument(
        "--local-base-port",
        type=int,
        default=None,
        help="first local UDP port (default BASE+40 like PX4's 14580+K up to 40 vehicles, beyond that any free "
        "port; 0 = any free port)",
    )
    parser.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="PX4 parameter")
    parser.add_argument(
        "--model", action="append", default=[], metavar="NAME=VALUE",
        help=f"the PX4 model's airframe and link: {', '.join(MODEL_FIELDS)} (what the fidelity study's --fit fits)",
    )
    parser.add_argument("--fault", action="append", default=[], metavar="AT,SYSID,KIND[,ARG...]", help=FAULT_HELP)
    parser.add_argument(
        "--sysids",
        default=None,
        metavar="FIRST-LAST",
        help="simulate only these sysids of the N, where the whole swarm would put them (another process or "
        "machine runs the others); default all",
    )
    parser.add_argument(
        "--processes",
        default="auto",
        metavar="P",
        help=f"spread the vehicles over P processes (auto: one per {VEHICLES_PER_PROCESS} vehicles, at most one "
        "per core)",
    )
    return parser


VEHICLES_PER_PROCESS = 50
"""``--processes auto`` gives each process about this many vehicles: at PX4's stream rates one simulator process
on a slow core keeps up with about this many (at 100 it used 92 % of a core and ran behind)."""


def _sysids(text: str | None, n: int) -> tuple[int, int] | None:
    if text is None:
        return None
    first, sep, last = text.partition("-")
    try:
        span = (int(first), int(last) if sep else int(first))
    except ValueError:
        raise ConfigError(
            f"--sysids must be FIRST-LAST (or one sysid) with 1 <= FIRST <= LAST <= {n}, got {text!r}"
        ) from None
    return span


def _processes(text: str, vehicles: int) -> int:
    if text == "auto":
        return max(1, min(os.cpu_count() or 1, math.ceil(vehicles / VEHICLES_PER_PROCESS)))
    try:
        processes = int(text)
    except ValueError:
        processes = 0
    if not 1 <= processes <= vehicles:
        raise ConfigError(f"--processes must be auto or an integer from 1 to {vehicles} (the vehicles), got {text!r}")
    return processes


LAUNCHER_PARAMS = {"COM_OBL_RC_ACT": 5.0}
"""What ``sitl/px4_sitl.py`` sets on every PX4 instance and this simulator models (an offboard loss holds, as
PX4 with no RC does not Return then), so that `swarmctl sim` stands in for the launcher's instances; the
launcher's other defaults are about RC and the GCS link, which the simulator has not (its NAV_DLL_ACT is 0)."""


def _config(args: argparse.Namespace) -> tuple[SimConfig, list[FaultSpec], int]:
    home = _three_floats(args.home, "--home")
    wind_mean = _three_floats(args.wind, "--wind")
    params = {**LAUNCHER_PARAMS, **parse_assignments(args.param, "--param")}
    model = model_option(args.model)  # refused here, before a vehicle starts
    try:
        wind = WindParams(mean=wind_mean, gust_std=args.gust_std)
    except ValueError as exc:
        raise ConfigError(f"--wind/--gust-std: {exc}") from exc
    config = SimConfig(
        n=args.vehicles,
        base_port=args.base_port,
        home=home,
        spacing_m=args.spacing,
        layout=args.layout,
        speed_factor=args.speed_factor,
        wind=wind,
        seed=args.seed,
        params=params,
        model=model,
        boot_delay_s=args.boot_delay,
        local_base_port=args.local_base_port,
        estimator_drift_mps=args.estimator_drift,
        sysids=_sysids(args.sysids, args.vehicles),
    )
    faults = [parse_fault(text, config.n) for text in args.fault]
    for fault, text in zip(faults, args.fault, strict=True):
        if fault.sysid - 1 not in config.hosted:
            raise ConfigError(f"--fault {text!r}: sysid {fault.sysid} is not simulated here ({config.hosted_text()})")
    return config, faults, _processes(args.processes, len(config.hosted))


def banner(config: SimConfig, processes: int = 1) -> str:
    """The line that says the simulator serves (tools wait for ``swarmctl sim: N vehicle``)."""
    hosted = config.hosted
    first_port, count = config.base_port + hosted.start, len(hosted)
    spread = f", {processes} processes" if processes > 1 else ""
    # A model other than the shipped one is said where the simulator starts, so no flight of it passes unnoticed.
    model = "; model " + ", ".join(f"{name}={value:g}" for name, value in config.model.items()) if config.model else ""
    return (
        f"swarmctl sim: {count} vehicles, {config.hosted_text()} -> udp {config.host}:{_ports(first_port, count)} "
        f"(connect with udpin://0.0.0.0:PORT; {config.ports_text()}{spread}{model}); Ctrl-C stops"
    )


def _ports(first: int, count: int) -> str:
    return str(first) if count == 1 else f"{first}..{first + count - 1}"


async def run(
    config: SimConfig, faults: Sequence[FaultSpec], stop: asyncio.Event, announce: Callable[[str], None]
) -> None:
    async with SimSwarm(config.n, config=config) as swarm:
        for fault in faults:

            def apply(f: FaultSpec = fault) -> None:
                f.apply(swarm.vehicle(f.sysid))

            swarm.schedule(fault.at_s, apply)
        announce(banner(config))
        await stop.wait()


def _serve(config: SimConfig, faults: Sequence[FaultSpec], announce: Callable[[str], None]) -> int:
    """Run one simulator process until SIGINT/SIGTERM; the exit code."""

    async def _main() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        await run(config, faults, stop, announce)

    try:
        clock.run(_main(), 1.0)
    except ConfigError as exc:
        print(f"swarmctl sim: {exc}", file=sys.stderr, flush=True)
        return exc.exit_code
    except KeyboardInterrupt:
        return 0
    return 0


def _serve_part(config: SimConfig, faults: Sequence[FaultSpec], served: Any, parent: int) -> None:
    """A part of the swarm in a process of its own (``--processes``): says it serves on ``served`` (a queue), and
    stops when its parent ``parent`` is gone (killed, it could not stop its parts): no orphan keeps the ports."""

    def watch_parent() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=watch_parent, name="parent-watch", daemon=True).start()
    sys.exit(_serve(config, faults, served.put))


PART_START_TIMEOUT_S = 60.0
"""How long a part may take to start serving: Python, numpy and pymavlink load slowly on a busy machine."""


def parts(hosted: range, processes: int) -> list[tuple[int, int]]:
    """``hosted`` (indices) cut into ``processes`` runs of sysids (first, last), sizes differing by at most one."""
    size, extra = divmod(len(hosted), processes)
    spans, first = [], hosted.start + 1
    for k in range(processes):
        last = first + size + (k < extra) - 1
        spans.append((first, last))
        first = last + 1
    return spans


def _run_parts(config: SimConfig, faults: Sequence[FaultSpec], processes: int) -> int:
    """The swarm spread over ``processes`` child processes, each one part of its sysids (``--sysids``), until
    SIGINT/SIGTERM or until one of them ends: then the others are stopped too. The exit code."""
    context = multiprocessing.get_context("spawn")  # a fresh interpreter: no event loop or sockets inherited
    served = context.Queue()
    stopping = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stopping.set())
    children = []
    for first, last in parts(config.hosted, processes):
        part = replace(config, sysids=(first, last))
        mine = [fault for fault in faults if first <= fault.sysid <= last]
        child = context.Process(
            target=_serve_part, args=(part, mine, served, os.getpid()), name=f"swarmctl-sim-{first}-{last}"
        )
        child.start()
        children.append((part, child))
    try:
        deadline, serving = time.monotonic() + PART_START_TIMEOUT_S, 0
        while serving < len(children) and not stopping.is_set():
            try:
                served.get(timeout=0.2)
                serving += 1
            except queue.Empty:
                if (ended := _ended(children)) is not None:
                    return ended
                if time.monotonic() > deadline:
                    print(
                        f"swarmctl sim: {len(children) - serving} of {len(children)} processes did not start serving "
                        f"within {PART_START_TIMEOUT_S:g} s; stopping",
                        file=sys.stderr,
                        flush=True,
                    )
                    return 1
        if serving == len(children):
            print(banner(config, processes), file=sys.stderr, flush=True)
        while not stopping.is_set():
            multiprocessing.connection.wait([child.sentinel for _, child in children], timeout=0.5)
            if (ended := _ended(children)) is not None:
                return 0 if stopping.is_set() else ended
        return 0
    finally:
        for _, child in children:
            if child.is_alive():
                child.terminate()  # SIGTERM: the part stops its loop and closes its sockets
        for _, child in children:
            child.join(10.0)
            if child.is_alive():
                child.kill()
                child.join()


def _ended(children: Sequence[tuple[SimConfig, Any]]) -> int | None:
    """None while every part runs; else the exit code for the first that ended (said on stderr unless 0)."""
    for part, child in children:
        if child.exitcode is not None:
            if child.exitcode != 0:
                print(
                    f"swarmctl sim: the process simulating {part.hosted_text()} ended with code {child.exitcode}; "
                    f"stopping the others",
                    file=sys.stderr,
                    flush=True,
                )
            return child.exitcode if child.exitcode > 0 else 1 if child.exitcode < 0 else 0
    return None


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``swarmctl sim``; returns the exit code (0 after SIGINT/SIGTERM, 2 on bad input)."""
    try:
        args = build_parser().parse_args(argv)
        config, faults, processes = _config(args)
    except _ArgumentError as exc:
        print(f"swarmctl sim: {exc}", file=sys.stderr)
        return 2
    except ConfigError as exc:
        print(f"swarmctl sim: {exc}", file=sys.stderr)
        return exc.exit_code
    if processes > 1:
        return _run_parts(config, faults, processes)
    return _serve(config, faults, lambda line: print(line, file=sys.stderr, flush=True))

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
import signal
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from swarmctl import clock
from swarmctl.control.dynamics import WindParams
from swarmctl.errors import ConfigError
from swarmctl.sim.swarm import DEFAULT_HOME, SimConfig, SimSwarm
from swarmctl.sim.vehicle import SimVehicle

__all__ = ["FaultSpec", "build_parser", "main", "parse_fault"]


class _ArgumentError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise _ArgumentError(message)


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


def parse_fault(text: str, n: int) -> FaultSpec:
    """Parse ``AT,SYSID,KIND[,ARG...]``; raises ConfigError naming what is allowed."""
    parts = [part.strip() for part in text.split(",")]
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
    return FaultSpec(at_s, sysid, parts[2], args)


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
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--boot-delay", type=float, default=1.5, help="seconds until ready to arm")
    parser.add_argument(
        "--local-base-port",
        type=int,
        default=None,
        help="first local UDP port (default BASE+40 like PX4's 14580+K up to 40 vehicles, beyond that any free "
        "port; 0 = any free port)",
    )
    parser.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="PX4 parameter")
    parser.add_argument("--fault", action="append", default=[], metavar="AT,SYSID,KIND[,ARG...]")
    return parser


def _config(args: argparse.Namespace) -> tuple[SimConfig, list[FaultSpec]]:
    home = _three_floats(args.home, "--home")
    wind_mean = _three_floats(args.wind, "--wind")
    params: dict[str, float] = {}
    for item in args.param:
        name, sep, value = item.partition("=")
        try:
            params[name.strip()] = float(value)
        except ValueError:
            sep = ""
        if not sep:
            raise ConfigError(f"--param {item!r}: expected NAME=VALUE with a number")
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
        boot_delay_s=args.boot_delay,
        local_base_port=args.local_base_port,
        estimator_drift_mps=args.estimator_drift,
    )
    faults = [parse_fault(text, config.n) for text in args.fault]
    return config, faults


async def run(
    config: SimConfig, faults: Sequence[FaultSpec], stop: asyncio.Event, announce: Callable[[str], None]
) -> None:
    async with SimSwarm(config.n, config=config) as swarm:
        for fault in faults:

            def apply(f: FaultSpec = fault) -> None:
                f.apply(swarm.vehicles[f.sysid - 1])

            swarm.schedule(fault.at_s, apply)
        last = config.base_port + config.n - 1
        announce(
            f"swarmctl sim: {config.n} vehicles, sysid 1..{config.n} -> udp {config.host}:"
            f"{config.base_port}..{last} (connect with udpin://0.0.0.0:PORT; {config.ports_text()}); Ctrl-C stops"
        )
        await stop.wait()


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``swarmctl sim``; returns the exit code (0 after SIGINT/SIGTERM, 2 on bad input)."""
    try:
        args = build_parser().parse_args(argv)
        config, faults = _config(args)
    except _ArgumentError as exc:
        print(f"swarmctl sim: {exc}", file=sys.stderr)
        return 2
    except ConfigError as exc:
        print(f"swarmctl sim: {exc}", file=sys.stderr)
        return exc.exit_code

    async def _main() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        await run(config, faults, stop, lambda line: print(line, file=sys.stderr, flush=True))

    try:
        clock.run(_main(), 1.0)
    except ConfigError as exc:
        print(f"swarmctl sim: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        return 0
    return 0

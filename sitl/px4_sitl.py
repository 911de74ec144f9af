#!/usr/bin/env python3
"""Start, stop and list N headless PX4 SITL quadrotors from your own PX4-Autopilot build, for ``swarmctl fly``.

    python sitl/px4_sitl.py start --vehicles 4 --px4-dir ~/PX4-Autopilot [--home LAT,LON,ALT] [--spacing 10]
                                  [--layout grid|row|column] [--param NAME=VALUE ...] [--gazebo] [--run-dir DIR]
                                  [--ready-timeout 60]
    python sitl/px4_sitl.py status [--run-dir DIR]
    python sitl/px4_sitl.py stop   [--run-dir DIR] [--timeout 10]

Instance K (0-based) is started exactly as PX4's own multi-instance scripts do, headless with the SIH
quadrotor (no Gazebo needed):

    PX4_SYS_AUTOSTART=10040 PX4_SIMULATOR=sihsim PX4_SIM_MODEL=sihsim_quadx \
    PX4_HOME_LAT=... PX4_HOME_LON=... PX4_HOME_ALT=... PX4_PARAM_<NAME>=<value> ... \
        <PX4_DIR>/build/px4_sitl_default/bin/px4 -i K -d <PX4_DIR>/build/px4_sitl_default/etc

in its own working directory ``<run-dir>/instance_K`` (PX4 keeps its parameters and logs there), with spawn
points spread on a grid ``--spacing`` metres apart around ``--home``. PX4 then sends its API link to
127.0.0.1:14540+K with MAV_SYS_ID K+1; ``swarmctl fly MISSION --px4 N`` listens on exactly those ports.
With ``--gazebo`` the model is ``gz_x500`` (PX4_SYS_AUTOSTART=4001) and the grid goes into PX4_GZ_MODEL_POSE;
instance 0 starts the Gazebo server, the others join it (PX4_GZ_STANDALONE=1).

PIDs (with each process's start time, so a reused PID is never signalled) are recorded in
``<run-dir>/px4_sitl_state.json``; ``stop`` sends SIGTERM to each recorded process group, then SIGKILL after
``--timeout`` seconds. Standard library only, so it runs with any Python >= 3.10.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

API_BASE_PORT = 14540
"""PX4 SITL instance K sends its API/offboard link to 127.0.0.1:14540+K ..."""
MAX_INSTANCES = 10
"""... but only for K <= 9: PX4's px4-rc.mavlink sends every instance from 10 on to 14549, so one port per
vehicle (what swarmctl needs) exists for at most 10 instances."""

LOCAL_PORT_OFFSET = 40
"""PX4 instance K binds its own end of the API link on 14540+K+40: bound means PX4 is up, taken before PX4 starts
means something else (another PX4, `swarmctl sim`) holds it and PX4 could not serve the vehicle."""
READY_TIMEOUT_S = 60.0

STATE_FILE = "px4_sitl_state.json"
INSTANCE_MARKER = ".swarmctl-px4-sitl"
DEFAULT_HOME = (47.397742, 8.545594, 488.0)
"""PX4's default SITL home (Zurich), the one the recordings in this project were made at."""
EARTH_RADIUS_M = 6_371_000.0
"""The sphere PX4's MapProjection uses (same as swarmctl.frames)."""

FORMATION_DEFAULTS: dict[str, str] = {
    # Offboard loss (no setpoint for COM_OF_LOSS_T = 1 s) without RC: Hold in place instead of PX4's default
    # Return. N vehicles returning at once climb to the same RTL altitude and fly the same way home; holding keeps
    # the formation's separation, and PX4 re-enters OFFBOARD by itself when setpoints resume.
    "COM_OBL_RC_ACT": "5",
    # No RC transmitter or joystick in SITL: disable stick input, so there is no "no RC" preflight failure and no
    # manual-control-loss failsafe (PX4 >= 1.14; on older PX4 use 1).
    "COM_RC_IN_MODE": "4",
    # RC loss action: there is no RC to lose.
    "NAV_RCL_ACT": "0",
    # GCS data-link loss action off: the ground control links of SITL usually have no QGroundControl; offboard
    # loss (above) is the failsafe that protects a formation, within a second instead of COM_DL_LOSS_T = 10 s.
    "NAV_DLL_ACT": "0",
}
"""Parameters set on every instance unless overridden with --param (see sitl/README.md for real vehicles)."""


class LauncherError(Exception):
    """A problem the user can fix; printed as one line."""


@dataclass(frozen=True)
class InstancePlan:
    """Everything needed to start one PX4 instance (pure data, so it can be checked without running PX4)."""

    index: int
    sysid: int
    api_port: int
    home: tuple[float, float, float]
    offset_ne_m: tuple[float, float]
    argv: list[str]
    env: dict[str, str]
    """Only the variables this launcher sets (added to the caller's environment)."""
    cwd: str


@dataclass
class InstanceState:
    index: int
    pid: int
    start_ticks: int | None
    sysid: int
    api_port: int
    home: list[float]
    cwd: str
    log: str


@dataclass
class RunState:
    px4_dir: str
    gazebo: bool
    instances: list[InstanceState] = field(default_factory=list)


# ----------------------------------------------------------------------------------------------------------------
# Planning (pure)


def parse_home(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    try:
        lat, lon, alt = (float(p) for p in parts)
    except ValueError:
        raise LauncherError(f"--home must be LAT,LON,ALT (three numbers), got {text!r}") from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180 and math.isfinite(alt)):
        raise LauncherError(
            f"--home latitude must be in [-90, 90] and longitude in [-180, 180], got {text!r}"
        )
    return lat, lon, alt


def parse_params(items: Sequence[str]) -> dict[str, str]:
    params: dict[str, str] = {}
    for item in items:
        name, sep, value = item.partition("=")
        name = name.strip().upper()
        if not sep or not name or not value.strip() or not name.replace("_", "").isalnum() or not name.isascii():
            raise LauncherError(f"--param must be NAME=VALUE with a PX4 parameter name, got {item!r}")
        if len(name) > 16:
            raise LauncherError(f"--param {item!r}: PX4 parameter names have at most 16 characters")
        try:
            number = float(value)
        except ValueError:
            number = math.nan
        if not math.isfinite(number):
            raise LauncherError(f"--param {item!r}: the value must be a finite number")
        if name == "MAV_SYS_ID":
            raise LauncherError("--param MAV_SYS_ID: each instance K has sysid K+1 (what --px4 N expects); not settable")
        params[name] = value.strip()
    return params


def grid_offsets(count: int, spacing_m: float) -> list[tuple[float, float]]:
    """North/east spawn offsets: a square grid, north varying fastest (instance 1 north of 0, as PX4's tests)."""
    side = max(1, math.ceil(math.sqrt(count)))
    return [((k % side) * spacing_m, (k // side) * spacing_m) for k in range(count)]


MISSION_LAYOUTS = ("grid", "row", "column")


def mission_offsets(count: int, layout: str, spacing_m: float) -> list[tuple[float, float]]:
    """North/east spawn offsets as a mission's ``spawn`` places the mock swarm: centred on --home, a grid's
    rows going south and its columns east, ``row`` a line east, ``column`` a line south (swarmctl's
    ``vehicles.mock.spawn_positions``). Fly the mission with ``origin`` = --home to start where the mock does."""
    if layout not in MISSION_LAYOUTS:
        raise LauncherError(f"--layout must be one of {', '.join(MISSION_LAYOUTS)}, got {layout!r}")
    if layout == "row":
        cells = [(0, k) for k in range(count)]
    elif layout == "column":
        cells = [(k, 0) for k in range(count)]
    else:
        cols = math.ceil(math.sqrt(count))
        cells = [(k // cols, k % cols) for k in range(count)]
    mean_r = sum(r for r, _ in cells) / count
    mean_c = sum(c for _, c in cells) / count
    return [(-(r - mean_r) * spacing_m, (c - mean_c) * spacing_m) for r, c in cells]


def offset_home(
    home: tuple[float, float, float], north_m: float, east_m: float
) -> tuple[float, float, float]:
    """Latitude/longitude ``north_m``/``east_m`` from ``home`` (PX4's azimuthal equidistant reprojection)."""
    lat0, lon0 = math.radians(home[0]), math.radians(home[1])
    x, y = north_m / EARTH_RADIUS_M, east_m / EARTH_RADIUS_M
    c = math.hypot(x, y)
    if c == 0.0:
        return home
    sin_c, cos_c = math.sin(c), math.cos(c)
    lat = math.asin(cos_c * math.sin(lat0) + x * sin_c * math.cos(lat0) / c)
    lon = lon0 + math.atan2(y * sin_c, c * math.cos(lat0) * cos_c - x * math.sin(lat0) * sin_c)
    return math.degrees(lat), math.degrees(lon), home[2]


def px4_paths(px4_dir: Path) -> tuple[Path, Path]:
    build = px4_dir / "build" / "px4_sitl_default"
    return build / "bin" / "px4", build / "etc"


def plan_instances(
    count: int,
    px4_dir: Path,
    run_dir: Path,
    home: tuple[float, float, float] = DEFAULT_HOME,
    spacing_m: float = 10.0,
    params: Mapping[str, str] | None = None,
    gazebo: bool = False,
    layout: str | None = None,
) -> list[InstancePlan]:
    """The commands that start ``count`` instances; raises LauncherError for what cannot work."""
    if not 1 <= count <= MAX_INSTANCES:
        raise LauncherError(
            f"--vehicles must be 1..{MAX_INSTANCES}: PX4 SITL gives a separate API port (14540+K) only to "
            f"instances 0..{MAX_INSTANCES - 1}, got {count}"
        )
    if not (math.isfinite(spacing_m) and spacing_m > 0):
        raise LauncherError(f"--spacing must be a number of metres > 0, got {spacing_m!r}")
    binary, etc_dir = px4_paths(px4_dir)
    merged = {**FORMATION_DEFAULTS, **(params or {})}
    plans = []
    offsets = grid_offsets(count, spacing_m) if layout is None else mission_offsets(count, layout, spacing_m)
    for k, (north, east) in enumerate(offsets):
        spawn = offset_home(home, north, east)
        env = {f"PX4_PARAM_{name}": value for name, value in merged.items()}
        if gazebo:
            env.update(
                PX4_SYS_AUTOSTART="4001",
                PX4_SIM_MODEL="gz_x500",
                # Gazebo's world is ENU: x east, y north. Home comes from the world's spherical coordinates.
                PX4_GZ_MODEL_POSE=f"{east:g},{north:g}",
            )
            if k > 0:
                env["PX4_GZ_STANDALONE"] = "1"  # join the Gazebo server instance 0 started
        else:
            env.update(
                PX4_SYS_AUTOSTART="10040",
                PX4_SIMULATOR="sihsim",
                PX4_SIM_MODEL="sihsim_quadx",
                PX4_HOME_LAT=f"{spawn[0]:.7f}",
                PX4_HOME_LON=f"{spawn[1]:.7f}",
                PX4_HOME_ALT=f"{spawn[2]:.2f}",
            )
        plans.append(
            InstancePlan(
                index=k,
                sysid=k + 1,
                api_port=API_BASE_PORT + k,
                home=spawn,
                offset_ne_m=(north, east),
                argv=[str(binary), "-i", str(k), "-d", str(etc_dir)],
                env=env,
                cwd=str(run_dir / f"instance_{k}"),
            )
        )
    return plans


# ----------------------------------------------------------------------------------------------------------------
# Processes and state


def _start_ticks(pid: int) -> int | None:
    """The process's start time in clock ticks since boot (Linux /proc), to recognise a reused PID."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    # The command name (field 2) may contain spaces: split after its closing parenthesis.
    fields = stat[stat.rindex(")") + 2 :].split()
    return int(fields[19])


def _zombie(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except (OSError, IndexError):
        return False


def _alive(instance: InstanceState) -> bool:
    try:
        os.kill(instance.pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return False  # someone else's process now: not ours
    if instance.start_ticks is not None and _start_ticks(instance.pid) not in (None, instance.start_ticks):
        return False
    # A zombie child of this very process is dead too.
    try:
        waited, _ = os.waitpid(instance.pid, os.WNOHANG)
        if waited == instance.pid:
            return False
    except ChildProcessError:
        pass
    return not _zombie(instance.pid)


def load_state(run_dir: Path) -> RunState | None:
    path = run_dir / STATE_FILE
    try:
        raw = json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as exc:
        raise LauncherError(f"cannot read the state file {path}: {exc}; {_STALE_HINT}") from None
    try:
        state = RunState(
            px4_dir=raw["px4_dir"],
            gazebo=bool(raw.get("gazebo", False)),
            instances=[InstanceState(**item) for item in raw["instances"]],
        )
        for instance in state.instances:  # a pid that is no child of ours would be signalled (0: our own group)
            if not (type(instance.pid) is int and instance.pid > 1 and type(instance.index) is int
                    and isinstance(instance.cwd, str) and isinstance(instance.log, str)
                    and (instance.start_ticks is None or type(instance.start_ticks) is int)):
                raise TypeError(f"instance {instance.index!r}: a field of the wrong kind")
    except (KeyError, TypeError, AttributeError) as exc:
        raise LauncherError(f"the state file {path} is not one this launcher wrote ({exc!r}); {_STALE_HINT}") from None
    return state


_STALE_HINT = "check no PX4 of that run is left (pgrep -a px4), then delete the file"


def save_state(run_dir: Path, state: RunState) -> None:
    path = run_dir / STATE_FILE
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(asdict(state), indent=2) + "\n")
    tmp.replace(path)  # atomic: a crash never leaves half a state file


PREVIOUS_LOGS = "previous-run"
"""``<run-dir>/previous-run/instance_K``: the last run's ``px4.log`` and ULogs, kept when the instance starts again."""


def _prepare_workdir(cwd: Path) -> None:
    # A fresh directory per start: PX4 SITL reloads parameters saved there by an earlier run. Its logs (what a
    # failure is diagnosed from) are kept aside, the last run's only.
    if cwd.exists():
        if not (cwd / INSTANCE_MARKER).exists():
            raise LauncherError(f"{cwd} exists and was not made by this launcher; choose another --run-dir")
        kept = cwd.parent / PREVIOUS_LOGS / cwd.name
        if kept.exists():
            shutil.rmtree(kept)
        kept.mkdir(parents=True)
        for name in ("log", "px4.log"):
            if (cwd / name).exists():
                shutil.move(str(cwd / name), str(kept / name))
        shutil.rmtree(cwd)
    cwd.mkdir(parents=True)
    (cwd / INSTANCE_MARKER).write_text(
        "working directory of one PX4 SITL instance started by sitl/px4_sitl.py\n"
    )


def start(
    plans: Sequence[InstancePlan], run_dir: Path, px4_dir: Path, gazebo: bool = False,
    ready_timeout_s: float = READY_TIMEOUT_S,
) -> RunState:
    """Start every planned instance, record it, and wait until each is up; refuses while a previous run is still
    alive, or when a port PX4 needs is taken."""
    previous = load_state(run_dir)
    if previous is not None and any(_alive(i) for i in previous.instances):
        raise LauncherError(
            f"PX4 instances from {run_dir} are still running; stop them first (stop --run-dir {run_dir})"
        )
    binary, etc_dir = px4_paths(px4_dir)
    if not binary.is_file() or not os.access(binary, os.X_OK):
        raise LauncherError(f"no PX4 SITL binary at {binary}: build it first (cd {px4_dir} && make px4_sitl)")
    if not etc_dir.is_dir():
        raise LauncherError(f"no {etc_dir}: the PX4 SITL build is incomplete (cd {px4_dir} && make px4_sitl)")
    for plan in plans:
        local = plan.api_port + LOCAL_PORT_OFFSET
        if _udp_port_taken(local):
            raise LauncherError(
                f"UDP port {local} is taken (another PX4 SITL, or `swarmctl sim`): PX4 instance {plan.index} binds "
                f"it for its API link and would not serve sysid {plan.sysid}; stop that first"
            )
    run_dir.mkdir(parents=True, exist_ok=True)
    state = RunState(px4_dir=str(px4_dir), gazebo=gazebo)
    try:
        for plan in plans:
            cwd = Path(plan.cwd)
            _prepare_workdir(cwd)
            log_path = cwd / "px4.log"
            with open(log_path, "wb") as log_file:
                process = subprocess.Popen(
                    plan.argv,
                    cwd=cwd,
                    env={**os.environ, **plan.env},
                    stdin=subprocess.DEVNULL,
                    stdout=log_file,
                    stderr=subprocess.STDOUT,
                    # Its own process group: Ctrl-C in this terminal does not reach it, and stop can signal the
                    # group (Gazebo's server is a child of instance 0).
                    start_new_session=True,
                )
            state.instances.append(
                InstanceState(
                    index=plan.index,
                    pid=process.pid,
                    start_ticks=_start_ticks(process.pid),
                    sysid=plan.sysid,
                    api_port=plan.api_port,
                    home=list(plan.home),
                    cwd=str(cwd),
                    log=str(log_path),
                )
            )
            save_state(run_dir, state)
        wait_ready(state, ready_timeout_s)
    except OSError as exc:  # a build that cannot run, a working directory that cannot be made
        stop(run_dir, timeout_s=5.0)
        raise LauncherError(f"cannot start PX4: {exc}") from None
    except BaseException:
        stop(run_dir, timeout_s=5.0)
        raise
    return state


def _udp_port_taken(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        try:
            probe.bind(("0.0.0.0", port))
        except OSError:
            return True
    return False


def _udp_sockets() -> dict[int, set[int]] | None:
    """The bound UDP ports and the inodes of the sockets bound to each, from /proc/net/udp (no probe bind: one
    could take the port from a PX4 binding it at that moment); None where that is not readable (not Linux)."""
    sockets: dict[int, set[int]] = {}
    try:
        for table in ("/proc/net/udp", "/proc/net/udp6"):
            with contextlib.suppress(FileNotFoundError):
                for line in Path(table).read_text().splitlines()[1:]:
                    fields = line.split()
                    sockets.setdefault(int(fields[1].rsplit(":", 1)[1], 16), set()).add(int(fields[9]))
    except (OSError, ValueError, IndexError):
        return None
    return sockets


def _socket_inodes(pid: int) -> set[int] | None:
    """The inodes of the sockets process ``pid`` has open; None where its descriptors cannot be read."""
    inodes: set[int] = set()
    try:
        for fd in os.listdir(f"/proc/{pid}/fd"):
            with contextlib.suppress(OSError):  # a descriptor closed while we read
                target = os.readlink(f"/proc/{pid}/fd/{fd}")
                if target.startswith("socket:["):
                    inodes.add(int(target[8:-1]))
    except (OSError, ValueError):
        return None
    return inodes


def _bound_by(instance: InstanceState, sockets: dict[int, set[int]]) -> bool:
    """The instance's end of its API link is bound, by the instance itself where its descriptors can be read (so
    another program holding the port, started at the same moment, is not taken for it)."""
    port = sockets.get(instance.api_port + LOCAL_PORT_OFFSET)
    if not port:
        return False
    own = _socket_inodes(instance.pid)
    return own is None or bool(port & own)


def _last_line(log: str) -> str:
    try:
        lines = [line.strip() for line in Path(log).read_text(errors="replace").splitlines() if line.strip()]
    except OSError:
        return "no log"
    errors = [line for line in lines if "ERROR" in line]
    return (errors or lines or ["an empty log"])[-1][-200:]


def wait_ready(state: RunState, timeout_s: float) -> None:
    """Return once every instance is up (its process alive and its end of the API link bound); LauncherError
    naming the instance and its log's last error if one ended, or the ones not up within ``timeout_s``."""
    pending = list(state.instances)
    deadline = time.monotonic() + timeout_s
    while pending:
        for instance in state.instances:  # all of them: also one that bound its port and then died
            if not _alive(instance):
                raise LauncherError(
                    f"PX4 instance {instance.index} ended while starting: {_last_line(instance.log)} "
                    f"(log {instance.log})"
                )
        sockets = _udp_sockets()  # where ports cannot be read (None), alive is all that can be checked
        pending = [i for i in pending if sockets is not None and not _bound_by(i, sockets)]
        if not pending:
            return
        if time.monotonic() > deadline:
            names = ", ".join(str(i.index) for i in pending)
            raise LauncherError(
                f"PX4 instance(s) {names} not up within {timeout_s:g} s (no API link bound); see {pending[0].log}"
            )
        time.sleep(0.1)


def _left_running(instance: InstanceState) -> list[int]:
    """What an ended instance left running: the processes of its group (and session, as start_new_session made
    them) whose working directory is still the instance's own. That last test is what makes them ours: a pid
    reused by another program may lead a group and a session of that id too."""
    try:
        os.kill(instance.pid, 0)
        # Some process has the pid: ours only as a zombie (ended, its parent not yet reaping it) of our start time.
        if not _zombie(instance.pid) or _start_ticks(instance.pid) != instance.start_ticks:
            return []
    except ProcessLookupError:
        pass
    except PermissionError:
        return []
    ours = []
    home = Path(instance.cwd).resolve()
    for stat_file in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat_file.read_text().rsplit(")", 1)[1].split()
            pgrp, session = int(fields[2]), int(fields[3])
            if pgrp == instance.pid and session == instance.pid:
                cwd = Path(os.readlink(stat_file.parent / "cwd")).resolve()
                if cwd == home or home in cwd.parents:
                    ours.append(int(stat_file.parent.name))
        except (OSError, ValueError, IndexError):
            continue  # gone meanwhile, or not ours to read
    return ours


def _signal_group(instance: InstanceState, sig: signal.Signals) -> None:
    try:
        os.killpg(instance.pid, sig)
    except ProcessLookupError:
        pass
    except PermissionError:
        os.kill(instance.pid, sig)


def stop(run_dir: Path, timeout_s: float = 10.0) -> list[tuple[int, str]]:
    """SIGTERM every recorded instance still alive, SIGKILL what is left after ``timeout_s``; clears the state.

    Returns (index, how it ended) per instance: ``terminated``, ``killed`` or ``not running``.
    """
    state = load_state(run_dir)
    if state is None:
        return []
    outcome: dict[int, str] = {}
    running = []
    for instance in state.instances:
        if _alive(instance):
            _signal_group(instance, signal.SIGTERM)
            running.append(instance)
        elif left := _left_running(instance):  # PX4 ended, what it started (Gazebo's server) did not
            for pid in left:
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.kill(pid, signal.SIGKILL)
            outcome[instance.index] = "not running (what it left running killed)"
        else:
            outcome[instance.index] = "not running"
    deadline = time.monotonic() + timeout_s
    while running and time.monotonic() < deadline:
        # Done once PX4 and what it started (Gazebo's server, in its group) have ended: one slow to obey is killed.
        still_running = [i for i in running if _alive(i) or _left_running(i)]
        for instance in running:
            if instance not in still_running:
                outcome[instance.index] = "terminated"
        running = still_running
        if running:
            time.sleep(0.05)
    for instance in running:
        _signal_group(instance, signal.SIGKILL)
        outcome[instance.index] = "killed"
    kill_deadline = time.monotonic() + 5.0
    while any(_alive(i) for i in running) and time.monotonic() < kill_deadline:
        time.sleep(0.05)
    for instance in state.instances:
        outcome.setdefault(instance.index, "terminated")
    (run_dir / STATE_FILE).unlink(missing_ok=True)
    return sorted(outcome.items())


def status(run_dir: Path) -> list[tuple[InstanceState, bool]]:
    state = load_state(run_dir)
    return [] if state is None else [(instance, _alive(instance)) for instance in state.instances]


# ----------------------------------------------------------------------------------------------------------------
# Command line


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="px4_sitl.py",
        description="Start/stop N headless PX4 SITL (SIH) quadrotors: instance K -> udp 127.0.0.1:14540+K, "
        "MAV_SYS_ID K+1.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    default_run_dir = Path(os.environ.get("SWARMCTL_SITL_RUN_DIR", "px4-sitl-run"))

    start_cmd = sub.add_parser("start", help="start N instances")
    start_cmd.add_argument(
        "--vehicles", "-n", type=int, required=True, help=f"number of instances, 1..{MAX_INSTANCES}"
    )
    start_cmd.add_argument(
        "--px4-dir",
        type=Path,
        default=os.environ.get("PX4_DIR"),
        help="your PX4-Autopilot checkout (or $PX4_DIR)",
    )
    start_cmd.add_argument(
        "--home", default=",".join(str(v) for v in DEFAULT_HOME), help="LAT,LON,ALT of instance 0"
    )
    start_cmd.add_argument(
        "--spacing", type=float, default=10.0, help="grid spacing of the spawn points, metres"
    )
    start_cmd.add_argument(
        "--layout",
        choices=MISSION_LAYOUTS,
        help="spawn like a mission's spawn.layout (centred on --home; with --spacing = spawn.spacing_m)",
    )
    start_cmd.add_argument(
        "--param", action="append", default=[], metavar="NAME=VALUE", help="extra PX4 parameter (repeatable)"
    )
    start_cmd.add_argument("--gazebo", action="store_true", help="Gazebo gz_x500 instead of headless SIH")
    start_cmd.add_argument(
        "--ready-timeout", type=float, default=READY_TIMEOUT_S,
        help=f"seconds each instance has to come up (default {READY_TIMEOUT_S:g})",
    )
    start_cmd.add_argument(
        "--run-dir", type=Path, default=default_run_dir, help="state file and instance directories"
    )

    for name, text in (("stop", "stop the recorded instances"), ("status", "list the recorded instances")):
        cmd = sub.add_parser(name, help=text)
        cmd.add_argument("--run-dir", type=Path, default=default_run_dir)
        if name == "stop":
            cmd.add_argument(
                "--timeout", type=float, default=10.0, help="seconds between SIGTERM and SIGKILL"
            )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    run_dir: Path = args.run_dir.resolve()
    try:
        if args.command == "start":
            if args.px4_dir is None:
                raise LauncherError("give --px4-dir (your PX4-Autopilot checkout) or set PX4_DIR")
            px4_dir = Path(args.px4_dir).expanduser().resolve()
            plans = plan_instances(
                args.vehicles,
                px4_dir,
                run_dir,
                home=parse_home(args.home),
                spacing_m=args.spacing,
                layout=args.layout,
                params=parse_params(args.param),
                gazebo=args.gazebo,
            )
            if not (math.isfinite(args.ready_timeout) and args.ready_timeout > 0):
                raise LauncherError(f"--ready-timeout {args.ready_timeout}: allowed: a number of seconds > 0")
            state = start(plans, run_dir, px4_dir, gazebo=args.gazebo, ready_timeout_s=args.ready_timeout)
            for plan, instance in zip(plans, state.instances):
                print(
                    f"instance {plan.index}: pid {instance.pid}  sysid {plan.sysid}  udpin://0.0.0.0:{plan.api_port}  "
                    f"home {plan.home[0]:.7f},{plan.home[1]:.7f},{plan.home[2]:.1f}  log {instance.log}"
                )
            print(
                f"fly them with: swarmctl fly MISSION --px4 {len(plans)}   (stop: {sys.argv[0]} stop --run-dir {run_dir})"
            )
        elif args.command == "stop":
            if not (math.isfinite(args.timeout) and args.timeout >= 0):
                raise LauncherError(f"--timeout {args.timeout}: allowed: a number of seconds >= 0")
            results = stop(run_dir, timeout_s=args.timeout)
            if not results:
                print(f"nothing recorded in {run_dir}")
            for index, how in results:
                print(f"instance {index}: {how}")
        else:
            rows = status(run_dir)
            if not rows:
                print(f"nothing recorded in {run_dir}")
            for instance, alive in rows:
                print(
                    f"instance {instance.index}: pid {instance.pid} {'running' if alive else 'not running'}  "
                    f"sysid {instance.sysid}  udpin://0.0.0.0:{instance.api_port}  log {instance.log}"
                )
            if any(not alive for _, alive in rows):
                return 1  # a recorded instance is gone: its vehicle will not answer
    except LauncherError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted (what was started is stopped)", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())

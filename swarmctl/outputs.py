"""What swarmctl tells the operator about a flight besides its log: the live progress on a terminal, the connect
progress line, the result line and the summary file (``fly``, ``fly --interactive`` and ``shell`` alike), the
pre-flight prediction (``fly``, ``validate``) and the figures (``--plot``); and the check, before anything
connects, that the outputs asked for can be written."""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from swarmctl.console import ConsoleWriter
from swarmctl.errors import ConfigError

if TYPE_CHECKING:
    from swarmctl.fleet import Fleet
    from swarmctl.mission import Mission
    from swarmctl.mission.replay import MissionRun

__all__ = [
    "Progress", "check_directory", "check_outputs", "collisions_text", "connect_reporter", "plot_flight",
    "prediction_report", "preflight_report", "print_result", "write_summary",
]


class Progress:
    """Live progress on a terminal (one status line, rewritten at most 4 times a second of wall time) and one
    line per event; without a terminal, only the event lines. Written from a thread of its own
    (:class:`~swarmctl.console.ConsoleWriter`): a console that stops reading never holds up the flight."""

    def __init__(self, stream: TextIO, live: bool | None = None) -> None:
        self.stream = stream
        self.live = stream.isatty() if live is None else live
        self._writer = ConsoleWriter(stream)
        self._last = 0.0
        self._shown = False
        self.run: MissionRun | None = None

    def event(self, text: str) -> None:
        self._writer.write(self._clear() + text)

    def tick(self, fleet: Fleet) -> None:
        if not self.live or self.run is None or self._writer.broken:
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
        self._writer.write("\r\x1b[2K" + line[:160], end="", droppable=True)
        self._shown = True

    def _clear(self) -> str:
        """What wipes the status line, if one is shown."""
        shown, self._shown = self._shown, False
        return "\r\x1b[2K" if shown else ""

    def close(self) -> None:
        """Wipe the status line and write what waits (the result line and the summary come after it)."""
        self._writer.write(self._clear(), end="")
        self._writer.close()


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
        check_directory(Path(log), "--log")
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
            check_directory(path.parent, f"--summary {summary}: its directory")
        if log is not None and path.resolve() in {(Path(log) / n).resolve() for n in ("ticks.csv", "events.csv")}:
            raise ConfigError(f"--summary {summary}: is a file of the --log directory; allowed: another file")


def _reason(exc: OSError) -> str:
    return exc.strerror or type(exc).__name__


def check_directory(path: Path, what: str) -> None:
    """``path`` exists (created if missing) as a directory in which files can be created; else ConfigError."""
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


def collisions_text(summary: dict[str, Any]) -> str:
    """``collisions 1 (unexpected: exit 3)``, ``collisions 1 (expected)``, ``collisions 0``; then near misses."""
    from swarmctl.mission.replay import EXIT_CODES

    collisions = summary["collisions"]
    why = ""
    if collisions and summary.get("unexpected_collisions"):
        code = summary.get("exit_code")
        why = f" (unexpected: exit {code})" if code == EXIT_CODES["collided"] else " (unexpected)"
    elif collisions:
        why = " (expected)"
    return f"collisions {collisions}{why}; near misses {summary.get('near_misses', 0)}"


def landed_text(summary: dict[str, Any]) -> str:
    """``yes``, ``NO``, ``yes (uav4 never heard)``, or ``n/a (no vehicle heard)`` when nothing connected."""
    from swarmctl.fleet.plural import names_text

    if summary["all_landed"] is None:
        return "n/a (no vehicle heard)"
    text = "yes" if summary["all_landed"] else "NO"
    never = summary.get("never_heard") or []
    return f"{text} ({names_text(never, never)} never heard)" if never else text  # in fleet order


def print_result(summary: dict[str, Any], stream: TextIO) -> None:
    if not summary:
        return
    sep = summary.get("min_separation_m")
    steps = [s for s in summary["steps"] if s["kind"] == "formation"]
    settled = sum(1 for s in steps if s["t_settled_s"] is not None)
    print(
        f"{summary['mission']}: {summary['outcome']} in {summary['duration_s']:.1f} s; "
        f"formations settled {settled}/{len(steps)}; min separation "
        f"{'n/a' if sep is None else f'{sep:.2f} m'}; {collisions_text(summary)}; "
        f"all landed {landed_text(summary)}; loop {summary['loop']['ticks']} ticks, "
        f"{summary['loop']['overruns']} overruns",
        file=stream,
    )
    if summary.get("error"):
        print(f"error: {summary['error']}", file=stream)


def write_summary(path: str | None, summary: dict[str, object]) -> None:
    """``--summary FILE``: the flight summary as JSON (nothing when no file was asked for, or nothing flew)."""
    if path and summary:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(json.dumps(summary, indent=2) + "\n")


def preflight_report(mission: Mission, quiet: bool) -> bool:
    """``fly``'s pre-flight check, before anything connects: predict the plan, say the result in one line; on a
    conflict the mission does not expect, print the one refusal line and return False (nothing flies)."""
    from swarmctl.mission.preflight import predict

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


def prediction_report(mission: Mission, plot_dir: Path | None = None) -> int:
    """The prediction of a valid mission: a line per step, the verdict (and with ``plot_dir`` its log and
    figures there); 2 and the refusal line on a conflict the mission does not expect."""
    from swarmctl.mission.preflight import predict

    prediction = predict(mission, log_dir=plot_dir)
    print("\n".join(prediction.step_lines()))
    warning = prediction.incomplete()
    if warning is not None and not prediction.refused:  # a refusal is one line (the step lines show the rest)
        print(warning, file=sys.stderr)
    print(f"  {prediction.verdict()}")
    if plot_dir is not None:
        from swarmctl.report.preview import plot_prediction

        try:
            for figure in plot_prediction(prediction, mission, plot_dir):
                print(f"  {figure}")
        except ConfigError as exc:  # e.g. the prediction ended before the formation loop ran
            print(f"swarmctl: no figures: {exc}", file=sys.stderr)
    if prediction.refused:
        print(prediction.refusal(), file=sys.stderr)
        return 2
    return 0


def plot_flight(log_dir: str, mission: Mission, quiet: bool) -> None:
    """``fly --plot``: record what the figures need to know about the mission, then draw them into the log."""
    from swarmctl.report.flight_data import write_mission_info
    from swarmctl.report.plot import describe, plot_log

    write_mission_info(log_dir, mission)
    try:
        report = plot_log(log_dir)
    except ConfigError as exc:  # e.g. aborted before the formation loop ran: the flight's exit code stands
        print(f"swarmctl: no figures: {exc}", file=sys.stderr)
        return
    if not quiet:
        print(describe(report), file=sys.stderr)

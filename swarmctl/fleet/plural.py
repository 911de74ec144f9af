"""Plural operations: one command to many vehicles, bounded, retried where that is safe, told in one short line.

- :func:`run_each` runs an operation on every vehicle with at most ``limit`` of them in flight at once (a
  backend behind one core, like MAVSDK's, answers a hundred commands sent together late or not at all; queued
  here, a command's own timeout starts only when it is sent), and returns one :class:`VehicleResult` per
  vehicle, never raising for a vehicle's failure.
- :func:`retryable`: a refused command, or one never acknowledged by a vehicle whose link is up, may be asked
  again; anything else is final.
- :func:`names_text`, :func:`reasons_text`, :func:`failure_text` and :func:`secure_text` say what happened in a
  line that stays short at any N: every vehicle appears at most once, runs are compressed (``uav3-uav97``),
  long lists are cut with a count, and at most a few distinct reasons are spelled out. The per-vehicle detail
  belongs in the flight log and the summary (:meth:`VehicleResult.as_record`), not in the line.
"""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable, Iterable, Sequence
from dataclasses import dataclass

from swarmctl.errors import BackendError, CommandRefused, NoAnswer, NotWaitedFor, describe_error
from swarmctl.tasks import cancel_and_wait
from swarmctl.vehicles.base import Vehicle

__all__ = [
    "DEFAULT_COMMAND_CONCURRENCY",
    "VehicleResult",
    "failure_text",
    "names_text",
    "reasons_text",
    "retryable",
    "run_each",
    "secure_text",
]

DEFAULT_COMMAND_CONCURRENCY = 32
"""Commands in flight at once when the backend does not say (the mock answers any number at once)."""
MAX_RUNS = 6
"""Name runs (``uav1``, ``uav3-uav7``) listed before the rest is cut to ``and K more``."""
COUNT_FROM = 9
"""A group of at least this many vehicles also says how many it is: ``uav3-uav97 (95 vehicles)``."""
MAX_REASONS = 3
"""Distinct reasons spelled out in one line; the others are counted."""
MAX_REASON_CHARS = 120
"""A reason longer than this is cut in a line that gives several; one reason alone may take MAX_ONE_REASON_CHARS
(a connect error with its fix, say)."""
MAX_ONE_REASON_CHARS = 400


@dataclass(frozen=True)
class VehicleResult:
    """The outcome of a plural operation for one vehicle (``error`` None = ok) after ``attempts`` tries."""

    name: str
    error: BaseException | None
    attempts: int = 1
    command: str = ""

    @property
    def ok(self) -> bool:
        return self.error is None

    def reason(self) -> str:
        """Why it failed, without the vehicle's name or the command's in front (never empty); "" when ok."""
        if self.error is None:
            return ""
        return _short_reason(self.error, self.name, self.command)

    def as_record(self, t_s: float) -> dict[str, object]:
        """The summary's per-vehicle record: ``{t_s, command, vehicle, ok, attempts, error}``."""
        return {
            "t_s": round(t_s, 3),
            "command": self.command,
            "vehicle": self.name,
            "ok": self.ok,
            "attempts": self.attempts,
            "error": None if self.error is None else describe_error(self.error),
        }


def _short_reason(error: BaseException, name: str, command: str) -> str:
    text = error.general if isinstance(error, BackendError) else describe_error(error)
    text = text.removeprefix(f"{name}: ")
    if command:
        text = text.removeprefix(f"{command}: ")
    return text or type(error).__name__


def _clip(text: str, limit: int) -> str:
    return text if len(text) <= limit else text[: limit - 3].rstrip() + "..."


async def run_each(
    operation: Callable[[Vehicle], Awaitable[object]],
    vehicles: Sequence[Vehicle],
    limit: int | None,
    command: str = "",
) -> list[VehicleResult]:
    """``operation`` on every vehicle, at most ``limit`` at once (None: all together), one result each in order.

    Vehicles whose link is up take the first slots: one whose link is down can only hold a slot until its
    timeout, and must not delay a command to a vehicle that can answer. A vehicle's failure (any Exception) is
    its result; cancellation and KeyboardInterrupt are not a vehicle's failure and are raised."""
    if not vehicles:
        return []
    slots = asyncio.Semaphore(limit) if limit is not None and limit < len(vehicles) else None

    async def one(vehicle: Vehicle) -> object:
        if slots is None:
            return await operation(vehicle)
        async with slots:
            return await operation(vehicle)

    # Tasks take a free semaphore in the order they first run: the order they are created in.
    first = sorted(range(len(vehicles)), key=lambda k: not vehicles[k].telemetry.connected)
    tasks = {k: asyncio.ensure_future(one(vehicles[k])) for k in first}
    try:
        await asyncio.wait(tasks.values())
    except BaseException:  # the caller is cancelled: so is every operation still running, and it is waited for
        await cancel_and_wait(tasks.values())
        raise
    outcomes = [_outcome(tasks[k]) for k in range(len(vehicles))]
    results = []
    for vehicle, out in zip(vehicles, outcomes):
        if isinstance(out, BaseException) and not isinstance(out, Exception):
            raise out
        error = out if isinstance(out, BaseException) else None
        results.append(VehicleResult(vehicle.name, error, 1, command))
    return results


def _outcome(task: asyncio.Future[object]) -> object:
    if task.cancelled():
        return asyncio.CancelledError()
    error = task.exception()
    return error if error is not None else task.result()


def retryable(result: VehicleResult, vehicle: Vehicle) -> bool:
    """May this failure be asked again? A refusal (PX4 not ready yet) may; so may a command that was never
    acknowledged while the vehicle's link is up (a busy core or autopilot). A dead link, a climb that did not
    end, bad input: no, asking again cannot help or is not safe."""
    error = result.error
    if error is None:
        return False
    if isinstance(error, CommandRefused):
        return True
    return isinstance(error, NoAnswer) and vehicle.telemetry.connected


# -- short text ----------------------------------------------------------------------------------------------


def names_text(names: Iterable[str], order: Sequence[str] | None = None) -> str:
    """The names of a group of vehicles in a few words at any N, each at most once.

    A run of three or more vehicles next to each other in ``order`` (the fleet's list) is ``uav1-uav4``; beyond
    ``MAX_RUNS`` runs the rest is ``and K more``; a group of ``COUNT_FROM`` or more says its size:
    ``uav3-uav97 (95 vehicles)``. Names not in ``order`` (all of them without one) follow in the order given."""
    unique = list(dict.fromkeys(names))
    if not unique:
        return "no vehicle"
    position = {name: k for k, name in enumerate(order or ())}
    known = sorted((n for n in unique if n in position), key=position.__getitem__)
    runs: list[list[str]] = []
    for name in known:
        if runs and position[name] == position[runs[-1][-1]] + 1:
            runs[-1].append(name)
        else:
            runs.append([name])
    parts: list[str] = []
    for run in runs:
        parts += [f"{run[0]}-{run[-1]}"] if len(run) >= 3 else run
    parts += [n for n in unique if n not in position]
    text = ", ".join(parts[:MAX_RUNS])
    if len(parts) > MAX_RUNS:
        shown = sum(_size(part, position) for part in parts[:MAX_RUNS])
        text += f" and {len(unique) - shown} more"
    if len(unique) >= COUNT_FROM:
        text += f" ({len(unique)} vehicles)"
    return text


def _size(part: str, position: dict[str, int]) -> int:
    first, sep, last = part.partition("-")
    if sep and first in position and last in position:
        return position[last] - position[first] + 1
    return 1


def _groups(results: Iterable[VehicleResult]) -> list[tuple[str, list[str]]]:
    """Failed results grouped by reason, the largest group first (then in order of first appearance); vehicles
    only not waited for (:class:`~swarmctl.errors.NotWaitedFor`) come after the failures that were the cause."""
    by_reason: dict[str, list[str]] = {}
    consequences = set()
    for r in results:
        if not r.ok:
            by_reason.setdefault(r.reason(), []).append(r.name)
            if isinstance(r.error, NotWaitedFor):
                consequences.add(r.reason())
    return sorted(by_reason.items(), key=lambda item: (item[0] in consequences, -len(item[1])))


def _everyone(group: Sequence[str], order: Sequence[str]) -> str | None:
    if len(order) >= COUNT_FROM and set(group) >= set(order):
        return f"all {len(order)} vehicles"
    return None


def reasons_text(results: Sequence[VehicleResult]) -> str:
    """Why these failed, without names: ``no answer (TIMEOUT)``, or ``refused (2); no answer (TIMEOUT) (1)``."""
    groups = _groups(results)
    if len(groups) == 1:
        return _clip(groups[0][0], MAX_ONE_REASON_CHARS)
    parts = [f"{_clip(reason, MAX_REASON_CHARS)} ({len(names)})" for reason, names in groups[:MAX_REASONS]]
    rest = sum(len(names) for _, names in groups[MAX_REASONS:])
    if rest:
        parts.append(f"{rest} more for {len(groups) - MAX_REASONS} other reasons")
    return "; ".join(parts)


def _failed_groups_text(results: Sequence[VehicleResult], order: Sequence[str]) -> str:
    """``uav3-uav97 (95 vehicles): no answer (TIMEOUT); uav98: refused``: each failed vehicle once."""
    groups = _groups(results)
    limit = MAX_ONE_REASON_CHARS if len(groups) == 1 else MAX_REASON_CHARS
    parts = []
    for reason, group in groups[:MAX_REASONS]:
        parts.append(f"{_everyone(group, order) or names_text(group, order)}: {_clip(reason, limit)}")
    rest = [name for _, group in groups[MAX_REASONS:] for name in group]
    if rest:
        parts.append(f"{names_text(rest, order)}: {len(groups) - MAX_REASONS} other reasons (see the flight log)")
    return "; ".join(parts)


def failure_text(
    what: str, results: Sequence[VehicleResult], order: Sequence[str] | None = None, ok_word: str = "ok"
) -> str:
    """The one line of a plural command that failed: ``land failed after 4 attempts for all 100 vehicles: no
    answer (TIMEOUT)``, or ``arm failed for uav3: arm refused: NOT_READY; ok: uav1, uav2, uav4``."""
    names = list(order) if order is not None else [r.name for r in results]
    failed = [r for r in results if not r.ok]
    if not failed:
        return f"{what} {ok_word} for every vehicle"
    tries = max(r.attempts for r in failed)
    text = f"{what} failed{f' after {tries} attempts' if tries > 1 else ''} for {_failed_groups_text(failed, names)}"
    ok = [r.name for r in results if r.ok]
    if ok:
        text += f"; {ok_word}: {names_text(ok, names)}"
    return text


def secure_text(action: str, results: Sequence[VehicleResult], order: Sequence[str] | None = None) -> str:
    """What securing really did: ``hold every vehicle``, or ``hold failed for uav1-uav4: no answer (TIMEOUT)``,
    or ``land sent to uav1, uav2; land failed for uav3: ...`` (never a claim that did not hold), short at any N."""
    if not results:
        return "no vehicle was flying"
    names = list(order) if order is not None else [r.name for r in results]
    failed = [r for r in results if not r.ok]
    # a vehicle that was landed instead (it would not hold, or was landing already) is said as such
    instead = [r for r in results if r.ok and r.command and r.command != action]
    if not failed and not instead:
        return f"{action} every vehicle"
    parts = []
    ok = [r.name for r in results if r.ok and r not in instead]
    if ok:
        parts.append(f"{action} sent to {names_text(ok, names)}")
    for command in dict.fromkeys(r.command for r in instead):
        parts.append(f"{command} for {names_text([r.name for r in instead if r.command == command], names)}")
    if failed:
        failed = [VehicleResult(r.name, r.error, r.attempts, r.command or action) for r in failed]
        tries = max(r.attempts for r in failed)
        asked = f" (asked {tries} times)" if tries > 1 else ""
        parts.append(f"{action} failed{asked} for {_failed_groups_text(failed, names)}")
    return "; ".join(parts)

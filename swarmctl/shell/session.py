"""A shell session: lines in, commands carried out, and whatever ends it, every vehicle secured.

Lines come from a :mod:`source <swarmctl.shell.sources>`: a terminal or a pipe or file (scripts). The control loop
lives in its own tasks; reading input never blocks the event loop. On a terminal each command runs as a task, so
a long ``move`` leaves the prompt free; from a pipe each command finishes before the next line is read, so a
script is deterministic.

Whatever ends the session (``quit``, end of input, Ctrl-C, SIGTERM, an error), every vehicle is landed before
it returns (``quit --leave-flying`` leaves a holding swarm in HOLD instead), and the log is flushed.
"""

from __future__ import annotations

import asyncio
import dataclasses
from collections.abc import Callable, Coroutine
from typing import Any

from swarmctl.clock import now
from swarmctl.errors import SwarmError, describe_error
from swarmctl.fleet import BackgroundTasks, secure_text
from swarmctl.mission import FormationStep, Mission, Step, parse_mission
from swarmctl.mission.replay import (
    EXIT_CODES,
    MissionRun,
    cancel_on_signals,
    exit_code,
    safe_action,
    secure_through,
)
from swarmctl.shell.commands import Command, CommandError, Quit, parse_command
from swarmctl.shell.executor import Action, Executor
from swarmctl.shell.flight import Flight
from swarmctl.shell.missions import MissionControl
from swarmctl.shell.sources import InputInterrupted, LineSource
from swarmctl.tasks import cancel_and_wait

__all__ = ["Shell", "run_session", "shell_mission"]


def shell_mission(vehicles: int) -> Mission:
    """The defaults a shell session flies with (the same as a mission file's): N vehicles, no steps yet."""
    text = f"name: shell\nvehicles: {vehicles}\nsteps: [takeoff, {{hold: {{duration_s: 1}}}}]\n"
    return dataclasses.replace(parse_mission(text, source="<shell>"), steps=())


class Shell:
    """Carries out commands on a :class:`~swarmctl.mission.replay.MissionRun`'s fleet, and owns the tasks that do it.

    ``background`` True (a terminal): long commands run as tasks and the next command can be typed at once;
    False (a script): :meth:`handle_line` returns when the command has finished. ``write`` prints one message.
    A failure while flying lands (or holds) every vehicle; one no command expects also ends the session.
    """

    def __init__(self, run: MissionRun, write: Callable[[str], None], *, background: bool) -> None:
        self.run = run
        self.fleet = run.fleet
        self.write = write
        self.background = background
        self.flight = Flight(run, write, background=background)
        self.missions = MissionControl(self.flight, self._launch)
        self.executor = Executor(self.flight, self.missions, self._cancel_others)
        self.fatal: BaseException | None = None
        """An error no command expects (a fault of swarmctl itself): the swarm is landed and the session ends."""
        self.stop_input: Callable[[], None] | None = None
        """Set by the session: stops reading lines (a fatal error in a command running in the background)."""
        self._tasks = BackgroundTasks(self._task_failed)
        self._securing = False

    # -- the flight, as the session and the web view read it ------------------------------------------------

    @property
    def state(self) -> str:
        """ground, taking off, flying, landing, or held (the safety policy stopped the loop; vehicles hold)."""
        return self.flight.state

    @property
    def formation(self) -> FormationStep | None:
        return self.flight.formation

    @property
    def quit_request(self) -> Quit | None:
        return self.executor.quit_request

    @property
    def mission_task(self) -> asyncio.Task[None] | None:
        return self.missions.task

    @property
    def mission_running(self) -> bool:
        return self.missions.running

    def _mission_text(self) -> str | None:
        return self.missions.text()

    def prepare(self, command: Command, line: int = 0) -> Action | None:
        """:meth:`Executor.prepare`: check ``command`` now and start it; a long one returns what is left to do."""
        return self.executor.prepare(command, line)

    def start_mission(self, mission: Mission, *, record: bool, after: asyncio.Task[None] | None = None) -> None:
        """:meth:`MissionControl.start`: fly ``mission``'s steps in a task of its own."""
        self.missions.start(mission, record=record, after=after)

    async def _step(self, step: Step, previous: asyncio.Task[None] | None = None, text: str | None = None) -> None:
        await self.executor.step(step, previous, text)

    # -- lines ----------------------------------------------------------------------------------------

    async def handle_line(self, line: str, label: str, number: int = 0) -> None:
        """Parse and carry out line ``number``; errors are written as ``<label>: <message>`` and never raised."""
        try:
            command = parse_command(line)
            if command is None:
                return
            action = self.prepare(command, number)
        except CommandError as exc:
            self.write(f"{label}: {exc}")
            return
        if action is None:
            return
        if self.background:
            self.spawn(self._guarded(action, label, inline=False))
            return
        # A script's command runs in a task of its own, awaited here: securing the swarm for a fault stops it, as
        # it stops a terminal's. Awaited inline it could not be stopped, and a takeoff then flew on.
        task = self.spawn(self._guarded(action, label))
        try:
            await asyncio.wait([task])
            await self.flight.secured.wait()  # a securing under way (it may have stopped the command) ends first
        except asyncio.CancelledError:  # the session itself is stopped (Ctrl-C, a fatal error): the command too
            await cancel_and_wait([task])
            raise

    def run_line(self, line: str, label: str) -> str | None:
        """Carry out a line from elsewhere (the web view) as a typed one: the same parsing, checks and steps; a
        long command runs in the background. Returns the error (also written, nothing sent), or None."""
        try:
            command = parse_command(line)
            action = None if command is None else self.prepare(command)
        except CommandError as exc:
            self.write(f"{label}: {exc}")
            return str(exc)
        if action is not None:
            self.spawn(self._guarded(action, label, inline=False))
        return None

    # -- tasks and failures ---------------------------------------------------------------------------------

    def spawn(self, coro: Coroutine[Any, Any, None]) -> asyncio.Task[None]:
        """A command in the background; the shell owns it (``close`` awaits it) and reads how it ended."""
        return self._tasks.spawn(coro)

    def _launch(self, coro: Coroutine[Any, Any, None], label: str, name: str) -> asyncio.Task[None]:
        """The mission's task: guarded as a command is, watched as a command is, stopped by ``close``."""
        task = asyncio.create_task(self._guarded(coro, label, inline=False), name=name)
        task.add_done_callback(self._tasks.done)  # watched, not owned: close() stops it with the mission
        return task

    def _task_failed(self, task: asyncio.Task[None], exc: BaseException) -> None:
        # even securing failed: end the session (it lands every vehicle on its way out)
        self.write(f"error: {describe_error(exc)}")
        self._end(exc, inline=False)

    def _end(self, exc: BaseException, inline: bool) -> None:
        """End the session at ``exc``: at once, unless it came from the line a script is carrying out (that line
        returns, and the script reads no more); a task of its own (a terminal's command, any mission) stops the
        input, whatever line a script is at."""
        if self.fatal is None:
            self.fatal = exc
            self.flight.failed = self.flight.failed or describe_error(exc)
        if (self.background or not inline) and self.stop_input is not None:
            self.stop_input()

    async def _guarded(self, action: Coroutine[Any, Any, None], label: str, *, inline: bool = True) -> None:
        try:
            await action
        except CommandError as exc:
            self.write(f"{label}: {exc}")
        except SwarmError as exc:
            await self._flight_error(exc, label)
        except Exception as exc:  # noqa: BLE001 - not a flight error swarmctl knows: land, then end the session
            try:
                await self._flight_error(exc, label)
            finally:
                self._end(exc, inline)

    async def _flight_error(self, exc: BaseException, label: str) -> None:
        """A backend, loop or safety failure while flying: report it and secure every vehicle as ``fly`` does
        (land, or hold when the safety policy says so)."""
        if self._securing:
            return
        self._securing = True
        self.flight.secured.clear()
        flight = self.flight
        try:
            action = safe_action(exc, self.fleet.safety.policy)
            flight.failed = describe_error(exc)
            self.write(f"{label}: error: {flight.failed}; {action} every vehicle")
            self.run.event("abort", f"aborted: {flight.failed}; {action} every vehicle")
            await self._cancel_others()
            # Flying commands are refused until the swarm is secured: one typed meanwhile would replace the
            # station the vehicles still in offboard are held at.
            flight.state = "landing" if action == "land" else "holding"
            results = await self.fleet.secure(action, self.run.mission.land_timeout_s)
            if any(not r.ok for r in results):
                self.write(f"{label}: {secure_text(action, results, self.fleet.names)}")
            flight.formation = None
            flight.state = "ground" if action == "land" else "held"
            if action == "hold":
                self.write("every vehicle holds (the formation loop is stopped): land, abort or quit")
        finally:
            self._securing = False
            self.flight.secured.set()

    async def watch(self) -> None:
        """Act on a failure the fleet detects while no command is waiting on it (the operator is typing)."""
        while True:
            await asyncio.sleep(1.0 / self.fleet.settings.rate_hz)
            if self.flight.state in ("flying", "taking off") and not self._securing:
                try:
                    self.fleet.check()
                except SwarmError as exc:
                    await self._flight_error(exc, "safety")

    async def _cancel_others(self) -> None:
        current = asyncio.current_task()
        running = (*self._tasks, self.missions.task)
        others = [t for t in running if t is not None and t is not current and not t.done()]
        for exc in await cancel_and_wait(others):  # each is guarded: an error here is a fault of the shell
            self.write(f"error: a stopped command failed: {describe_error(exc)}")
        self.missions.cleared()

    async def close(self) -> None:
        """Stop every command still running (their effects stay; the caller secures the swarm)."""
        await self._cancel_others()


# --------------------------------------------------------------------------------------------------- session


async def _serve(shell: Shell, source: LineSource, start: Callable[[], Coroutine[Any, Any, None]]) -> str:
    """Connect (in this task, so that Ctrl-C, which cancels it, stops a connect at once), then read and carry
    out lines until quit, the end of input or an error that ends the session."""
    try:
        await start()  # not a line is read (nor typed ahead into the fleet) before every vehicle is up
    except Exception as exc:
        raise _StartFailed(exc) from exc
    watchdog = asyncio.create_task(shell.watch(), name="shell-watch")
    try:
        number = 0
        while shell.fatal is None:
            line = await source.readline()
            if line is None:
                return "end of input"
            number += 1
            echoed = source.echo(number, line)
            if echoed is not None:
                shell.write(echoed)
            await shell.handle_line(line, source.label(number), number)
            if shell.quit_request is not None:
                return "quit"
        return "error"
    finally:
        for failure in await cancel_and_wait([watchdog]):
            shell.write(f"error: the safety watch failed: {describe_error(failure)}")
            shell.fatal = shell.fatal or failure


async def run_session(
    run: MissionRun,
    source: LineSource,
    write: Callable[[str], None],
    *,
    mission: Mission | None = None,
    handle_signals: bool = True,
    on_shell: Callable[[Shell], None] | None = None,
) -> int:
    """Connect, read and carry out commands until ``quit`` or the end of input, then land; return the exit code.

    Exit codes: 0 (quit or end of input, the swarm landed), 1 (a flight error landed the swarm, an unexpected
    error ended the session after landing it, or nothing could connect), 3 (instead of 0 or 1: vehicles
    collided, and no mission flown expected it), 130 (Ctrl-C / SIGINT, also while connecting), 143 (SIGTERM).
    ``mission``: fly it at once (``fly --interactive``).
    """
    shell = Shell(run, write, background=source.interactive)
    if on_shell is not None:
        on_shell(shell)

    async def start() -> None:
        await run.start()
        write(f"connected to {len(run.fleet.vehicles)} vehicles ({run.backend}); type help for the commands")
        if mission is not None:
            shell.start_mission(mission, record=False)

    serving = asyncio.create_task(_serve(shell, source, start), name="shell-input")

    def stop_input() -> None:
        serving.cancel()

    shell.stop_input = stop_input

    def repeated(name: str) -> None:
        run.event("interrupt", f"{name}: the session is ending and the swarm is being secured, which is seen "
                               "through to the end")

    with cancel_on_signals(serving, handle_signals, repeated) as interrupted:
        code = 0
        try:
            reason = await _input_ended(serving, shell, interrupted)
            missions = shell.missions
            if missions.running:  # a mission a script ran with --no-wait, or one a terminal left flying
                run.event("command", f"mission {missions.name} stopped at step {missions.step} ({reason})")
            await shell.close()
            code, action = _outcome(run, shell, mission, reason, interrupted, write)
            run.event("end", f"session ended ({reason}): {action} every vehicle")
            results = await secure_through(run, action)
            if any(not r.ok for r in results):
                write(secure_text(action, results, run.fleet.names))
        except _StartFailed as failed:
            run.outcome = "aborted"
            run.error = describe_error(failed.__cause__ or failed)
            write(f"error: {run.error}")
            code = 1
        except asyncio.CancelledError:
            await shell.close()
            await secure_through(run, "land")
            raise
        finally:
            await _wind_up(run, shell, serving, write)
    return exit_code(run, code)


async def _input_ended(serving: asyncio.Task[str], shell: Shell, interrupted: list[str]) -> str:
    """Why the session's input ended: what :func:`_serve` returned, or ``interrupt`` or ``error``."""
    try:
        return await serving
    except InputInterrupted:
        interrupted.append("SIGINT")
        return "interrupt"
    except asyncio.CancelledError:
        if not interrupted and shell.fatal is None:
            raise
        return "interrupt" if interrupted else "error"
    except _StartFailed:
        raise
    except Exception as exc:  # noqa: BLE001 - a fault of the shell itself: land, then exit 1 naming it
        shell.fatal = shell.fatal or exc
        return "error"


def _outcome(
    run: MissionRun, shell: Shell, mission: Mission | None, reason: str, interrupted: list[str],
    write: Callable[[str], None],
) -> tuple[int, str]:
    """Record how the session ended in ``run``; return its exit code and what every vehicle does now."""
    if interrupted:
        run.outcome = "interrupted"
        run.error = f"interrupted by {interrupted[0]}"
        connected = any(v.telemetry.connected for v in run.fleet.vehicles)
        write(f"{run.error}: landing every vehicle" if connected else f"{run.error} while connecting")
        return EXIT_CODES.get(interrupted[0], 130), "land"
    if shell.fatal is not None:
        run.outcome = "aborted"
        run.error = describe_error(shell.fatal)
        write(f"error: {run.error}; landing every vehicle and ending the session")
        return 1, "land"
    run.outcome = "aborted" if shell.flight.failed else "completed"
    if mission is not None and not shell.flight.failed and mission.name not in shell.missions.completed:
        # fly --interactive: the session ended well, but the mission itself did not fly to its end.
        run.outcome = "taken over" if shell.missions.taken_over else "stopped"
    run.error = shell.flight.failed
    action = "land"
    if shell.executor.leave_flying:
        action = "hold"
    elif shell.flight.state != "ground":
        write(f"{reason}: landing every vehicle")
    return (1 if shell.flight.failed else 0), action


async def _wind_up(run: MissionRun, shell: Shell, serving: asyncio.Task[str], write: Callable[[str], None]) -> None:
    """However the session ended: its input task is done, the loop stopped, every vehicle disconnected."""
    for late in await cancel_and_wait([serving]):  # what it raised above was handled there
        if late is not shell.fatal and not isinstance(late, (_StartFailed, InputInterrupted)):
            write(f"error: {describe_error(late)}")
    run.t_end = now()
    await run.fleet.stop_loop()
    run.final_telemetry = [v.telemetry for v in run.fleet.vehicles]
    await run.fleet.each(lambda v: v.disconnect(), bounded=False)
    run.fleet.log.flush()


class _StartFailed(Exception):
    pass

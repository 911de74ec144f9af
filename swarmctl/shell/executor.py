"""Carrying out parsed commands on the fleet, each kind of command by its own handler.

Flying commands become the same :mod:`swarmctl.mission` steps a mission file gives, carried out by
:meth:`MissionRun.execute <swarmctl.mission.replay.MissionRun.execute>`, so the shell and the missions share one code
path, one set of step metrics and one summary. Checks that need the swarm's state ("not flying: takeoff first")
are made synchronously by :meth:`Executor.prepare`, before anything is sent.
"""

from __future__ import annotations

import asyncio
import dataclasses
from collections.abc import Awaitable, Callable, Coroutine
from typing import Any

from swarmctl.clock import now
from swarmctl.errors import ConfigError
from swarmctl.mission import DEFAULT_SPACING_M, Step, load_mission
from swarmctl.mission.model import AltitudeStep, FormationStep, HoldStep, LandStep, MoveStep, TakeoffStep
from swarmctl.shell.commands import (
    DEFAULT_MOVE_SPEED_MPS,
    DEFAULT_WAIT_TIMEOUT_S,
    Abort,
    Altitude,
    Avoidance,
    Command,
    CommandError,
    Formation,
    Heading,
    Help,
    Hold,
    Land,
    Log,
    Move,
    Pause,
    Quit,
    Repulsion,
    Resume,
    RunMission,
    Sleep,
    Spacing,
    Status,
    Takeoff,
    WaitMission,
    WaitSettled,
    help_text,
)
from swarmctl.shell.flight import Flight
from swarmctl.shell.missions import MissionControl
from swarmctl.shell.status import format_status
from swarmctl.tasks import wait_done

__all__ = ["Action", "Executor"]

Action = Coroutine[Any, Any, None]
"""What a long command still has to do once it has been checked and started."""


class Executor:
    """Checks each command against the flight now and starts it; ``stop_others`` stops every other command and
    the mission (abort)."""

    def __init__(self, flight: Flight, missions: MissionControl, stop_others: Callable[[], Awaitable[None]]) -> None:
        self.flight = flight
        self.fleet = flight.fleet
        self.missions = missions
        self.stop_others = stop_others
        self.quit_request: Quit | None = None
        self._move_task: asyncio.Task[None] | None = None
        self._handlers: dict[type[Command], Callable[[Any, int], Action | None]] = {
            Status: self._status, Help: self._help, Log: self._log, Repulsion: self._repulsion,
            Avoidance: self._avoidance, Pause: self._pause, Resume: self._resume, Quit: self._quit,
            Abort: self._abort, Sleep: self._sleep, WaitMission: self._wait_mission, WaitSettled: self._wait_settled,
            Takeoff: self._takeoff, Land: self._land, Hold: self._hold, RunMission: self._run,
            Formation: self._formation, Spacing: self._formation, Heading: self._formation, Move: self._move,
            Altitude: self._altitude,
        }

    def prepare(self, command: Command, line: int = 0) -> Action | None:
        """Check ``command`` against the swarm's state now and start it.

        Quick commands are done here and return None; long ones return the coroutine that carries them out.
        Raises :class:`CommandError` (nothing sent) when the command cannot be carried out now. ``line`` (the
        command's line number) goes into the steps it makes, as a mission file's line does.
        """
        handler = self._handlers.get(type(command))
        if handler is None:  # pragma: no cover - parse_command makes only these
            raise CommandError(f"unsupported command {command!r}")
        return handler(command, line)

    @property
    def leave_flying(self) -> bool:
        return self.quit_request is not None and self.quit_request.leave_flying and self.flight.state == "flying"

    # -- quick commands -----------------------------------------------------------------------------------

    def _status(self, command: Status, line: int) -> None:
        flight = self.flight
        self.flight.write(format_status(self.fleet, flight.formation, flight.shown_state, self.missions.text()))

    def _help(self, command: Help, line: int) -> None:
        self.flight.write(help_text(command.topic))

    def _log(self, command: Log, line: int) -> None:
        self.fleet.log.enabled = command.enabled
        self.flight.log_command(f"log {'on' if command.enabled else 'off'}")
        self.flight.write(f"tick log {'on' if command.enabled else 'off'}")

    def _repulsion(self, command: Repulsion, line: int) -> None:
        law = self.fleet.law
        old = law.repulsion
        try:
            if command.enabled is not None:
                new = dataclasses.replace(old, enabled=command.enabled)
                text = f"repulsion {'on' if command.enabled else 'off'}"
            elif command.gain is not None:
                new = dataclasses.replace(old, gain=command.gain)
                text = f"repulsion gain {command.gain:g}"
            else:
                assert command.safe_distance_m is not None
                collision = self.flight.run.mission.collision_distance_m
                if command.safe_distance_m <= collision:
                    raise CommandError(
                        f"safe {command.safe_distance_m:g} m is not above the collision distance "
                        f"({collision:g} m): vehicles would touch before they repel; allowed: > {collision:g} m"
                    )
                new = dataclasses.replace(old, safe_distance_m=command.safe_distance_m)
                text = f"repulsion safe {command.safe_distance_m:g}"
        except ConfigError as exc:
            raise CommandError(f"repulsion: {exc}") from None
        law.repulsion = new
        self.flight.log_command(text)
        self.flight.write(f"{text} (gain {new.gain:g} 1/s, safe distance {new.safe_distance_m:g} m)")

    def _avoidance(self, command: Avoidance, line: int) -> None:
        if command.mode == "planned":
            self.flight.check_planned(
                "avoidance", self.flight.formation, "switch to avoidance planned", "widen the formation first"
            )
            if self.missions.running and self.missions.mission is not None:  # its steps to come would fly planned
                self.flight.check_planned_steps(
                    "avoidance", self.missions.mission.steps,
                    lambda line: f"switch to avoidance planned while {self.missions.name} runs (its formation at line {line})",
                    "stop the mission or widen that formation",
                )
        self.fleet.set_avoidance(command.mode)
        self.flight.log_command(f"avoidance {command.mode}")
        self.flight.write(f"avoidance {command.mode}" + (
            ": the next formation change is planned, the safety layer is on" if command.mode == "planned"
            else ": the paper's eq. 17-19 only, unplanned steps, fixed assignment by default"
        ))

    def _pause(self, command: Pause, line: int) -> None:
        self.missions.pause()

    def _resume(self, command: Resume, line: int) -> None:
        self.missions.resume()

    def _quit(self, command: Quit, line: int) -> None:
        flight = self.flight
        if command.leave_flying and flight.state != "ground":
            target = self.fleet.target
            if flight.state != "flying" or self.missions.running or (target is not None and target.moving):
                raise CommandError(
                    "quit: --leave-flying needs a holding swarm (no mission, leader not moving, not taking off "
                    "or landing); hold first, or quit to land"
                )
            flight.write(
                f"warning: leaving {len(self.fleet.vehicles)} vehicles flying in HOLD; nothing keeps the formation "
                "and nothing watches them once swarmctl has exited"
            )
        self.quit_request = command
        flight.log_command("quit --leave-flying" if command.leave_flying else "quit")

    # -- waiting and stopping ----------------------------------------------------------------------------

    def _abort(self, command: Abort, line: int) -> Action:
        self.flight.require_not_holding("abort")
        return self._land_now()

    async def _land_now(self) -> None:
        flight = self.flight
        flight.log_command("abort")
        flight.fleet.log.event(now(), "abort", "abort: every vehicle lands now")
        flight.write("abort: every vehicle lands now")  # once: an event the run showed too would say it twice
        flight.state = "landing"  # no flying command is taken from here on, nor while the others are stopped
        flight.secured.clear()
        try:
            await self.stop_others()
            await self.fleet.secure("land", flight.run.mission.land_timeout_s)
        finally:
            flight.secured.set()
        flight.state = "ground"
        flight.formation = None
        flight.write("landed" if all(v.telemetry.landed for v in self.fleet.vehicles) else "landing (not all down)")

    def _sleep(self, command: Sleep, line: int) -> Action:
        return self.fleet.sleep(command.seconds)

    def _wait_mission(self, command: WaitMission, line: int) -> Action:
        if not self.missions.running:
            raise CommandError("wait: no mission is running")
        return self.missions.wait(command.timeout_s or DEFAULT_WAIT_TIMEOUT_S)

    def _wait_settled(self, command: WaitSettled, line: int) -> Action:
        self.flight.require_formation("wait")
        if self.missions.running and not self.missions.paused:
            raise CommandError("wait: a mission is flying its own steps; use wait mission (or pause first)")
        return self.step(HoldStep(line, None, True, command.timeout_s or DEFAULT_WAIT_TIMEOUT_S))

    # -- flying commands: typed during a mission, they take over from it ----------------------------------

    def _takeoff(self, command: Takeoff, line: int) -> Action:
        flight = self.flight
        if flight.state != "ground":
            raise CommandError(f"takeoff: already {flight.state}")
        if not flight.all_landed():
            raise CommandError(f"takeoff: {flight.airborne_text()}; wait until every vehicle has landed")
        previous = self.missions.take_over()
        altitude = command.altitude_m if command.altitude_m is not None else flight.run.mission.altitude_m
        flight.state = "taking off"
        return self.step(TakeoffStep(line, altitude), previous, text=f"takeoff {altitude:g}")

    def _land(self, command: Land, line: int) -> Action | None:
        flight = self.flight
        if flight.state == "ground" and flight.all_landed():
            flight.write("land: already on the ground; nothing to do")
            return None
        flight.require_flying("land")
        previous = self.missions.take_over()
        flight.state = "landing"
        return self.step(LandStep(line), previous, text="land")

    def _hold(self, command: Hold, line: int) -> None:
        self.flight.require_flying("hold")
        self.missions.take_over()
        self.fleet.stop_leader()
        target = self.fleet.target
        if target is not None:
            stop = target.rest_point()
            self.flight.log_command(f"hold at ({stop[0]:.2f}, {stop[1]:.2f})")
            self.flight.write(f"holding: the leader stops at ({stop[0]:.1f}, {stop[1]:.1f})")

    def _run(self, command: RunMission, line: int) -> Action | None:
        flight = self.flight
        if flight.state in ("taking off", "landing", "holding"):
            flight.require_flying("run")
        try:
            mission = load_mission(command.path)
        except ConfigError as exc:
            raise CommandError(f"run: {exc}") from None
        n = len(self.fleet.vehicles)
        if mission.vehicles != n:
            raise CommandError(f"run: {command.path} flies {mission.vehicles} vehicles; this swarm has {n}")
        if self.fleet.avoidance == "planned":
            flight.check_planned_steps(
                "run", mission.steps, lambda line: f"fly {command.path}:{line} with this session's avoidance planned",
                "a wider formation",
            )
        previous = self.missions.take_over()
        flight.log_command(f"run {command.path}")
        self.missions.start(mission, record=True, after=previous)
        task = self.missions.task
        assert task is not None
        if not command.wait:
            return None  # a script goes on at once: pause, resume and wait mission act on it
        return self.missions.wait_end(task)

    def _formation(self, command: Formation | Spacing | Heading, line: int) -> Action:
        step = self._formation_step(command, line)
        previous = self.missions.take_over()
        self.flight.formation = step  # commanded now: the next command may build on it before this one has run
        return self.step(step, previous, text=_formation_command_text(step))

    def _formation_step(self, command: Formation | Spacing | Heading, line: int) -> FormationStep:
        flight = self.flight
        current = flight.formation
        if isinstance(command, Formation):
            flight.require_flying("formation")
            keep = current if current is not None and current.shape != "custom" else None
            spacing = command.spacing_m if command.spacing_m is not None else (
                keep.spacing_m if keep is not None else DEFAULT_SPACING_M
            )
            heading = command.heading_deg if command.heading_deg is not None else (
                current.heading_deg if current is not None else 0.0
            )
            assignment = command.assignment or ("optimal" if self.fleet.avoidance == "planned" else "fixed")
            flight.check_spacing("formation", command.shape, spacing)
            return FormationStep(line, command.shape, spacing, heading, assignment, None)
        name = "spacing" if isinstance(command, Spacing) else "heading"
        current = flight.require_formation(name)
        if isinstance(command, Spacing):
            if current.shape == "custom":
                raise CommandError("spacing: the current formation has custom slots; spacing applies to named shapes")
            flight.check_spacing("spacing", current.shape, command.spacing_m)
            return dataclasses.replace(current, line=line, spacing_m=command.spacing_m)
        return dataclasses.replace(current, line=line, heading_deg=command.heading_deg)

    def _move(self, command: Move, line: int) -> Action:
        self.flight.require_formation("move")
        previous = self.missions.take_over()
        speed = command.speed_mps if command.speed_mps is not None else DEFAULT_MOVE_SPEED_MPS
        u_max = self.flight.run.mission.controller_params.u_max_xy
        if speed > u_max:
            raise CommandError(
                f"move: speed {speed:g} m/s is faster than the command limit u_max_xy ({u_max:g} m/s): the "
                f"formation could not follow the leader; allowed: <= {u_max:g} m/s"
            )
        move = MoveStep(line, ((command.north_m, command.east_m),), speed)
        text = f"move {command.north_m:g} {command.east_m:g} speed {speed:g}"
        if self.flight.background and self._move_task is not None and not self._move_task.done():
            self._move_task.cancel()  # the new destination replaces the old one
        return self.step(move, previous, text=text)

    def _altitude(self, command: Altitude, line: int) -> Action:
        self.flight.require_formation("altitude")
        previous = self.missions.take_over()
        return self.step(AltitudeStep(line, command.altitude_m), previous, text=f"altitude {command.altitude_m:g}")

    async def step(self, step: Step, previous: asyncio.Task[None] | None = None, text: str | None = None) -> None:
        """A command's step: wait for the mission it took over to stop, log the command, carry the step out."""
        if previous is not None:
            await wait_done([previous])  # the mission it takes over from stops first (our own cancel still stops us)
        if text is not None:
            self.flight.log_command(text)
        if isinstance(step, MoveStep):
            self._move_task = asyncio.current_task()
        await self.flight.carry_out(step, None)
        if isinstance(step, MoveStep) and self.fleet.target is not None:
            leader = self.fleet.target.leader
            self.flight.write(f"leader at ({leader[0]:.1f}, {leader[1]:.1f})")


def _formation_command_text(step: FormationStep) -> str:
    return (
        f"formation {step.shape} spacing {step.spacing_m:g} heading {step.heading_deg:g} assign {step.assignment}"
    )

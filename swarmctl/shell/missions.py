"""The mission a shell session flies (``run MISSION``, ``fly --interactive``): its steps in a task of its own, so
that ``pause``/``resume`` act on it, ``wait mission`` waits for it and a flying command takes over from it."""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Coroutine
from typing import Any

from swarmctl.mission import LandStep, Mission, TakeoffStep
from swarmctl.shell.commands import CommandError
from swarmctl.shell.flight import Flight
from swarmctl.tasks import wait_done

__all__ = ["Launch", "MissionControl"]

Launch = Callable[[Coroutine[Any, Any, None], str, str], "asyncio.Task[None]"]
"""Starts a guarded task: (coroutine, the label its errors are written with, the task's name) -> the task."""


class MissionControl:
    """The one mission at a time a session flies; ``launch`` starts its task (the session watches how it ends)."""

    def __init__(self, flight: Flight, launch: Launch) -> None:
        self.flight = flight
        self.launch = launch
        self.task: asyncio.Task[None] | None = None
        self.name: str | None = None
        self.mission: Mission | None = None
        """The mission flying (or last flown)."""
        self.step: str | None = None
        self.completed: list[str] = []
        """Missions flown to their last step."""
        self.taken_over: list[str] = []
        """Missions a flying command took over, as ``<name> at step <k/n>``."""
        self._resume = asyncio.Event()
        self._resume.set()

    @property
    def running(self) -> bool:
        return self.task is not None and not self.task.done()

    @property
    def paused(self) -> bool:
        return not self._resume.is_set()

    def cleared(self) -> None:
        """The mission's task was stopped (or never was): none runs, none waits paused."""
        self.task = None
        self._resume.set()

    def text(self) -> str | None:
        """``<name> step <k/n>[, paused]`` while a mission runs."""
        if not self.running:
            return None
        paused = ", paused" if self.paused else ""
        return f"{self.name} step {self.step}{paused}"

    def take_over(self) -> asyncio.Task[None] | None:
        """A flying command typed during a mission ends the mission; the leader brakes to rest."""
        if not self.running:
            return None
        task = self.task
        assert task is not None
        task.cancel()
        self.flight.write(f"taking over: mission {self.name} stopped at step {self.step}")
        self.taken_over.append(f"{self.name} at step {self.step}")
        self.flight.run.event("command", f"mission {self.name} taken over at step {self.step}")
        self.cleared()
        self.flight.fleet.stop_leader()
        return task

    def pause(self) -> None:
        if not self.running:
            raise CommandError("pause: no mission is running (run MISSION starts one)")
        if self.paused:
            raise CommandError("pause: the mission is already paused (resume goes on)")
        self._resume.clear()
        self.flight.log_command("pause")
        self.flight.write(f"pausing mission {self.name} after step {self.step}; the formation holds")

    def resume(self) -> None:
        if not self.running:
            raise CommandError("resume: no mission is running")
        if not self.paused:
            raise CommandError("resume: the mission is not paused")
        self._resume.set()
        self.flight.log_command("resume")
        self.flight.write(f"resuming mission {self.name}")

    def start(self, mission: Mission, *, record: bool, after: asyncio.Task[None] | None = None) -> None:
        """Fly ``mission``'s steps in a task of its own (``pause``/``resume`` act on it, flying commands end it).

        ``record`` True appends its steps to the session's steps; False: they are already the run's mission steps.
        """
        self.name = mission.name
        self.mission = mission
        self.step = "0"
        self._resume.set()
        self.task = self.launch(self._fly(mission, record, after), f"mission {mission.name}", f"mission-{mission.name}")

    async def wait_end(self, task: asyncio.Task[None]) -> None:
        """``run``: from a script, the command lasts as long as the mission (a terminal's prompt is free at once)."""
        if self.flight.background:
            return  # the prompt is free at once; the mission reports its own end
        try:
            await asyncio.shield(task)
        except asyncio.CancelledError:
            if not task.done():
                # This command was stopped (a securing, the session's end): whoever stopped it stops the mission,
                # which may be securing the swarm itself just now, for its own fault: not to be cut short here.
                raise
            # The mission was stopped (taken over by a flying command, or by a securing): the wait is over.

    async def wait(self, timeout_s: float) -> None:
        task = self.task
        assert task is not None
        done, _ = await asyncio.wait({task}, timeout=timeout_s)
        if not done:
            self.flight.write(f"mission {self.name} still flying after {timeout_s:g} s (step {self.step})")

    async def _fly(self, mission: Mission, record: bool, after: asyncio.Task[None] | None) -> None:
        if after is not None:
            await wait_done([after])  # the mission it takes over from stops first (our own cancel still stops us)
        fleet = self.flight.fleet
        collisions = len(fleet.separation.events)
        try:
            await self._fly_steps(mission, record)
        finally:
            if mission.expect_collisions:  # a mission meant to collide (fig11): its collisions fail nothing
                self.flight.run.expected_collisions += len(fleet.separation.events) - collisions

    async def _fly_steps(self, mission: Mission, record: bool) -> None:
        flight = self.flight
        total = len(mission.steps)
        for index, step in enumerate(mission.steps):
            if self.paused:
                flight.write(f"mission {mission.name}: paused before step {index + 1}/{total}")
                await self._resume.wait()
            self.step = f"{index + 1}/{total}"
            if isinstance(step, TakeoffStep) and flight.state != "ground":
                flight.write(f"mission {mission.name}: already flying, step {index + 1} (takeoff) skipped")
                continue
            if isinstance(step, TakeoffStep):
                flight.state = "taking off"
            elif isinstance(step, LandStep):
                flight.state = "landing"
            await flight.carry_out(step, None if record else index)
        self.completed.append(mission.name)
        flight.write(f"mission {mission.name}: completed ({total} steps)")
        flight.run.event("mission", f"mission {mission.name} completed")

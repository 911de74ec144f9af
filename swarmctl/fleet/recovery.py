"""When a vehicle is lost, comes back, or leaves the geofence: :class:`Recovery`.

A lost vehicle is released from offboard (MAVSDK would resend its last setpoint forever) and, by the safety
policy, the others fly on (its slot given up, see :meth:`Recovery.reassign`), hold or land. One that comes back
is re-admitted to the formation. One outside the geofence is commanded back inside, or landed. Each such action
to one vehicle runs in the background, owned here (:attr:`Recovery.tasks`).
"""

from __future__ import annotations

import asyncio
import dataclasses
import itertools
import logging
from collections.abc import Coroutine
from typing import Any

import numpy as np

from swarmctl.clock import now
from swarmctl.control.assignment import assign_slots
from swarmctl.control.clearance import clearance, clearing_shift
from swarmctl.control.formation import SHAPES, desired_positions, formation_offsets, rotation_about_down
from swarmctl.errors import BackendError, SafetyAbort, describe_error
from swarmctl.fleet.plural import names_text
from swarmctl.fleet.state import FleetState
from swarmctl.fleet.supervisor import BackgroundTasks
from swarmctl.fleet.target import FormationTarget
from swarmctl.safety import Geofence
from swarmctl.tasks import cancel_and_wait
from swarmctl.vehicles.base import TelemetryArrays

__all__ = ["Recovery"]

logger = logging.getLogger(__name__)

LOST_ACTIONS = {"continue": "vehicle holds; the others fly on", "hold": "every vehicle holds",
                "land": "every vehicle lands"}


class Recovery:
    """The safety policy's actions on lost, rejoined and fenced-out vehicles, and the slots that follow."""

    def __init__(self, state: FleetState) -> None:
        self.state = state
        self.tasks = BackgroundTasks(self._task_failed)
        """The safety actions in the background (release, re-admit, land one); the fleet's stop_loop ends them."""
        n = len(state.vehicles)
        self._outside = np.zeros(n, dtype=bool)
        self._grounded = np.zeros(n, dtype=bool)
        """Vehicles sent down by the geofence: never re-admitted in this flight."""
        self._releases: dict[int, asyncio.Task[None]] = {}
        self.geofence_clamps = 0

    def reset(self) -> None:
        """A new flight: nobody outside, grounded or being released."""
        self._outside[:] = False
        self._grounded[:] = False
        self._releases.clear()

    def spawn(self, coro: Coroutine[Any, Any, None]) -> asyncio.Task[None]:
        """A safety action in the background. An error it did not expect stops the flight (the fleet's check
        raises it) and is logged."""
        return self.tasks.spawn(coro)

    def _task_failed(self, task: asyncio.Task[None], exc: BaseException) -> None:
        logger.error("%s failed: %r", task.get_name(), exc)
        self.state.log.event(now(), "error", f"safety action failed: {describe_error(exc)}")
        self.state.fail(exc, "safety action")

    # -- links ------------------------------------------------------------------------------------------

    def assess_links(self, t: float, tel: TelemetryArrays) -> tuple[list[int], list[int], list[tuple[int, str]]]:
        return self.state.safety.assess(t, tel.position_ned, tel.timestamp_s, tel.connected, tel.velocity_ned)

    def watch_links(self, t: float, tel: TelemetryArrays) -> None:
        """While PX4 flies a landing or hold, a vehicle that goes quiet or whose link drops is still reported
        (and dead-reckoned as an obstacle), but nothing is commanded: every vehicle has already left offboard."""
        _, _, reasons = self.assess_links(t, tel)
        for i, reason in reasons:
            self.state.incident(t, reason, [i], "reported only: every vehicle has left offboard")

    def assess(self, t: float, tel: TelemetryArrays) -> None:
        """This tick's losses and rejoins, and what the safety policy does about them."""
        state = self.state
        lost, rejoin, reasons = self.assess_links(t, tel)
        if not reasons and not rejoin:
            return
        policy = state.safety.policy
        for i, reason in reasons:
            if i not in lost:
                state.incident(t, reason, [i], "already out of the formation")
                continue
            state.incident(t, reason, [i], LOST_ACTIONS[policy.on_vehicle_lost])
            self._releases[i] = self.spawn(self._release(i))
        if lost:
            if policy.on_vehicle_lost == "continue" and state.safety.active.any():
                self.reassign(rebuild=False)
            elif state.abort is None:
                lost_names = names_text([state.names[i] for i in lost], state.names)
                action = "land" if policy.on_vehicle_lost == "land" else "hold"
                state.abort = SafetyAbort(f"{lost_names} lost: {action} every vehicle", action)
        rejoin = [i for i in rejoin if not self._grounded[i]]
        if rejoin and state.abort is None and state.in_offboard:
            for i in rejoin:
                state.incident(t, "rejoin", [i], "vehicle re-admitted to the formation")
                self.spawn(self._readmit(i))

    def release_out_of_formation(self) -> None:
        """Release every vehicle out of the formation whose release is not under way: one taken out while the
        swarm was being put into offboard was put there with the others (its release found it not yet in)."""
        for i in np.nonzero(~self.state.safety.active)[0]:
            release = self._releases.get(int(i))
            if (release is None or release.done()) and not self._grounded[i]:
                self._releases[int(i)] = self.spawn(self._release(int(i)))

    async def _stop_where_it_is(self, i: int) -> None:
        """Zero velocity to vehicle ``i``, just taken out of the formation: the senders skip it from now on, and
        until it leaves offboard PX4 would fly (and MAVSDK resend) the formation's last command to it."""
        state = self.state
        vehicle = state.vehicles[i]
        try:
            async with asyncio.timeout(state.one_command_s):
                await vehicle.set_velocity_ned((0.0, 0.0, 0.0), state.setpoint_yaw_deg)
        except (TimeoutError, BackendError) as exc:
            state.log.event(now(), "error", f"zero velocity not sent: {describe_error(exc)}", [vehicle.name])

    async def _release(self, i: int) -> None:
        """Take a lost vehicle out of offboard (MAVSDK would resend its last setpoint forever), until it obeys."""
        state = self.state
        vehicle = state.vehicles[i]
        await self._stop_where_it_is(i)
        while not state.safety.active[i] and state.in_offboard:
            try:
                async with asyncio.timeout(state.one_command_s):
                    await vehicle.stop_offboard()
                return
            except (TimeoutError, BackendError) as exc:
                logger.debug("%s: hold not accepted yet: %r", vehicle.name, exc)
                await asyncio.sleep(1.0)

    async def _readmit(self, i: int) -> None:
        state = self.state
        vehicle = state.vehicles[i]
        if not state.in_offboard:
            return
        release = self._releases.pop(i, None)
        if release is not None and not release.done():
            # a late stop_offboard from the release would undo this start: let it go first
            await cancel_and_wait([release])
        try:
            async with asyncio.timeout(state.one_command_s):
                await vehicle.set_velocity_ned((0.0, 0.0, 0.0), state.setpoint_yaw_deg)
                await vehicle.start_offboard()
        except (TimeoutError, BackendError) as exc:
            state.log.event(now(), "rejoin_failed", describe_error(exc), [vehicle.name])
            return
        if state.in_offboard:
            state.safety.active[i] = True
            self.reassign(rebuild=False)

    # -- slots ------------------------------------------------------------------------------------------

    def reassign(self, rebuild: bool = True) -> None:
        """Give the formation's slots to the active vehicles (N-1 after a loss), nearest first; the lost keep
        their last known position as a station.

        ``rebuild=False`` (a loss or a rejoin in the middle of a step) keeps every slot as it is: the lost
        vehicle holds near its own slot, and nobody crosses the formation to fill a gap while it flies (that
        reshuffle is what brought vehicles together in soak runs). The next formation step rebuilds."""
        state = self.state
        target = state.target
        if target is None:
            return
        n = len(state.vehicles)
        active = state.safety.active
        positions = state.safety.obstacle_positions(now(), state.snapshot()[0])
        stations = np.where(active[:, None], np.nan, positions)
        if len(target.assignment) != n or target.offsets.shape[0] != n:
            rebuild = True  # built for fewer vehicles: a rejoined one needs a slot
        if rebuild and target.fixed_positions is None and active.any():
            target = self._rebuilt(target, active, positions)
        state.target = dataclasses.replace(target, stations=stations if (~active).any() else None)
        state.settle.reset()

    def _rebuilt(self, target: FormationTarget, active: np.ndarray, positions: np.ndarray) -> FormationTarget:
        """The formation rebuilt for the active vehicles, clear of the lost ones, slots nearest first."""
        idx = np.nonzero(active)[0]
        if target.shape in SHAPES and target.spacing_m is not None and len(idx) >= 2:
            offsets = formation_offsets(target.shape, len(idx), target.spacing_m)
        else:
            offsets = target.offsets[np.sort(target.assignment[idx])]
        slots = desired_positions(target.leader, offsets, target.heading_deg, target.altitude_m)
        offsets, slots = self._clear_of_lost(target, offsets, slots, positions[~active])
        here = np.where(np.isfinite(positions[idx]), positions[idx], slots)
        assignment = np.zeros(len(self.state.vehicles), dtype=int)
        assignment[idx] = assign_slots(here, slots, "optimal")
        return dataclasses.replace(target, offsets=offsets, assignment=assignment)

    def _clear_of_lost(
        self, target: FormationTarget, offsets: np.ndarray, slots: np.ndarray, lost: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Shift a new formation (as a whole: the shape and its spacing stay) so that no slot lies within the
        repulsion's safe distance (plus the settle tolerance) of a lost vehicle's last known position."""
        state = self.state
        lost = lost[np.all(np.isfinite(lost), axis=1)]
        distance = state.law.repulsion.safe_distance_m + state.settings.settle_tolerance_m
        if not len(lost) or clearance(slots, lost) >= distance:
            return offsets, slots
        shift = clearing_shift(slots, lost, distance)
        # in the formation's own frame, so that the shift turns and moves with the leader like the slots
        offsets = offsets + shift @ rotation_about_down(target.heading_deg)
        slots = desired_positions(target.leader, offsets, target.heading_deg, target.altitude_m)
        gap = clearance(slots, lost)
        lost_names = names_text([state.names[i] for i in np.nonzero(~state.safety.active)[0]], state.names)
        text = (f"formation shifted {float(np.linalg.norm(shift)):.1f} m to keep {gap:.1f} m from the last known "
                f"position of {lost_names}")
        state.log.event(now(), "clearance", text if gap >= distance else f"{text} (less than {distance:g} m)")
        return offsets, slots

    # -- geofence ---------------------------------------------------------------------------------------

    def apply_geofence(
        self, t: float, fence: Geofence, positions: np.ndarray, command: np.ndarray, active: np.ndarray
    ) -> np.ndarray:
        state = self.state
        clamped, changed = fence.clamp(positions, command)
        outside = ~fence.inside(positions) & active
        if outside.any():
            if fence.action == "land":
                for i in np.nonzero(outside & ~self._grounded)[0]:
                    state.safety.active[i] = False
                    self._grounded[i] = True
                    state.incident(t, "geofence", [int(i)], "vehicle lands")
                    self.spawn(self._land_one(int(i)))
                clamped[outside] = 0.0
            else:
                clamped[outside] = fence.inward(positions[outside]) * fence.return_speed_mps
                for i in np.nonzero(outside & ~self._outside)[0]:
                    state.incident(t, "geofence", [int(i)], "commanded back inside")
        self._outside = outside
        if changed.any():
            self.geofence_clamps += int(changed.sum())
        return clamped

    async def _land_one(self, i: int) -> None:
        """Land vehicle ``i`` (outside the geofence), asking again each second while the others fly on: once the
        flight ends, the fleet's own landing or securing covers it."""
        state = self.state
        await self._stop_where_it_is(i)
        for attempt in itertools.count(1):
            try:
                async with asyncio.timeout(state.one_command_s):
                    await state.vehicles[i].land()
                state.landing[i] = True
                if attempt > 1:
                    state.log.event(now(), "command", f"land: ok after {attempt} attempts", [state.names[i]])
                return
            except TimeoutError:
                reason = "no answer (TIMEOUT)"
            except BackendError as exc:
                reason = describe_error(exc)
            if attempt == 1:
                state.log.event(now(), "error", f"land failed: {reason}; asking again each second",
                                [state.names[i]])
            if not state.in_offboard:
                return
            await asyncio.sleep(1.0)

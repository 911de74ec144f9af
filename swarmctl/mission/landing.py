"""Before PX4 lands the swarm: the formation is brought down to :data:`LANDING_ALTITUDE_M` under formation
control, and under planned avoidance spread so that no two slots are closer than the collision distance plus
:data:`LANDING_SPACING_MARGIN_M`, for the last metres that PX4 flies on its own."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
from scipy.spatial.distance import pdist

from swarmctl.fleet import Fleet, FormationTarget
from swarmctl.mission.model import Mission

__all__ = ["LANDING_ALTITUDE_M", "LANDING_SPACING_MARGIN_M", "descend_in_formation", "landing_spread"]

LANDING_ALTITUDE_M = 0.7
"""A landing first brings the formation down to this height (metres) under formation control. From 1.5 m,
PX4's Land flew about 2 s on its own; in wind (1 m/s, gusts 0.3 m/s) with PX4 SITL's estimator drift that
brought pairs 2.5 m apart to 0.91-0.98 m on the mock in 2 of 10 seeds; from 0.7 m the same 10 seeds kept 1.71 m
or more (tests/e2e/test_fly.py)."""
LANDING_SPACING_MARGIN_M = 1.0
"""Under planned avoidance a formation tighter than the collision distance plus this is widened before PX4 lands
it (the last metres are PX4's own, each vehicle on its own estimate, in gusts that push each its own way)."""


async def descend_in_formation(fleet: Fleet, mission: Mission, event: Callable[[str, str], None]) -> None:
    """Bring the formation down to LANDING_ALTITUDE_M under formation control before PX4 lands it; ``event``
    tells of the descent, any spreading, and a formation that did not settle there.

    PX4's Land mode holds each vehicle on its own drifting estimate: on real PX4 SITL vehicles wandered up to
    1.5 m sideways during a 5 m landing, and two of thirty flights had a pair closer than the collision
    distance after the formation had been held clean. Descending in formation keeps the slots and the
    repulsion in force until PX4 has only the last LANDING_ALTITUDE_M to fly. The height is in the swarm's
    common frame, like every formation altitude: measured from the frame's origin, not from each
    vehicle's own ground."""
    target = fleet.target
    if target is None or fleet.monitoring or not fleet.airborne or target.altitude_m <= LANDING_ALTITUDE_M:
        return
    u_max_z = float(np.asarray(mission.controller_params.u_max, dtype=float)[2])
    # PX4 descends no faster than MPC_Z_VEL_MAX_DN (1.5 m/s by default) whatever is asked of it.
    timeout = (target.altitude_m - LANDING_ALTITUDE_M) / min(u_max_z, 1.5) * 2.0 + 5.0
    event("descend", f"descending in formation to {LANDING_ALTITUDE_M:g} m before landing")
    # The leader stops as soon as it can (a move still under way would drag the descent along its path).
    target = target.stopped().at_altitude(LANDING_ALTITUDE_M)
    if target.fixed_positions is not None:  # holding where the takeoff left them: descend there
        fixed = target.fixed_positions.copy()
        fixed[:, 2] = -LANDING_ALTITUDE_M
        target = dataclasses.replace(target, fixed_positions=fixed)
    elif fleet.avoidance == "planned":
        spread = landing_spread(fleet, target, mission.collision_distance_m)
        if spread > 1.0:
            target = target.spread(spread)
            event("spread", f"spreading the formation {spread:.2f} x for PX4's landing, "
                            f"to {LANDING_SPACING_MARGIN_M + mission.collision_distance_m:g} m or more")
            timeout += 30.0
    fleet.set_target(target)
    plan = fleet.plan_transition()  # the descent (and any spreading) is a planned transition too
    if plan is not None:
        timeout = max(timeout, plan.duration_s * 1.5 + 10.0)
    if not await fleet.wait_settled(timeout):
        event("unsettled", f"not settled at {LANDING_ALTITUDE_M:g} m within {timeout:.0f} s; landing")


def landing_spread(fleet: Fleet, target: FormationTarget, collision_distance_m: float) -> float:
    """How much to widen the formation before PX4's Land mode takes over: from there each vehicle lands on
    its own drifting estimate, so no two slots may be closer than the collision distance plus
    LANDING_SPACING_MARGIN_M. 1.0 when they already are."""
    active = fleet.safety.active
    slots = target.offsets[target.assignment[active]][:, :2]
    if len(slots) < 2:
        return 1.0
    tightest = float(np.min(pdist(slots)))
    wanted = collision_distance_m + LANDING_SPACING_MARGIN_M
    return wanted / tightest if 0.0 < tightest < wanted else 1.0

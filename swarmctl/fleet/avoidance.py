"""How the fleet avoids collisions between formations: :class:`Avoidance`.

``paper``: the paper's unplanned steps, eq. 17-19 only. ``planned``: every formation change is a planned
transition (:func:`~swarmctl.control.planner.plan_transition`) and the law's safety layer runs, fitted to the
formation flown.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.spatial.distance import pdist

from swarmctl.clock import now
from swarmctl.control.formation import rotation_about_down
from swarmctl.control.planner import PlannerParams, TransitionPlan, plan_transition
from swarmctl.errors import ConfigError
from swarmctl.fleet.state import FleetState

__all__ = ["Avoidance"]


class Avoidance:
    """The fleet's avoidance mode, its planner, and the fit of the safety layer to the formation."""

    REPULSION_FRACTION = 0.9
    """Under planned avoidance the repulsion acts within at most this fraction of the closest slot spacing."""

    STOP_MARGIN_M = 0.25
    """The safety layer keeps pairs able to stop this far outside the collision distance (tight formations:
    less, see :meth:`fit_safety_layer`)."""

    def __init__(self, state: FleetState, planner: PlannerParams | None, mode: str | None) -> None:
        self.state = state
        self._planner_params = planner
        self._safety_layer = state.law.safety_layer
        self.planner: PlannerParams | None = None
        """How formation changes are planned (``avoidance: planned``); None: the paper's unplanned steps."""
        self.mode = "paper"
        self.set_mode(mode or ("planned" if planner is not None else "paper"))

    def set_mode(self, mode: str) -> None:
        """``planned``: plan every formation change and run the safety layer; ``paper``: eq. 17-19 only."""
        law = self.state.law
        if mode not in ("planned", "paper"):
            raise ConfigError(f"avoidance must be planned or paper, got {mode!r}")
        if mode == "planned" and (self._planner_params is None or self._safety_layer is None):
            raise ConfigError("avoidance planned needs a planner and a safety layer (build the fleet with both)")
        if mode == "paper":
            law.repulsion_cap_m = None  # the paper's eq. 17 as configured
        if mode == "planned" and law.safety_layer is None and self._safety_layer is not None:
            # Switched on in flight: the layer's model of PX4's loop starts from the velocities flown now.
            self._safety_layer.reset(self.state.snapshot()[1] if self.state.vehicles else None)
        self.mode = mode
        self.state.follow_leader = mode == "planned"
        self.planner = self._planner_params if mode == "planned" else None
        law.safety_layer = self._safety_layer if mode == "planned" else None

    def plan_transition(self) -> TransitionPlan | None:
        """Plan the way into the current target's slots from where the vehicles are (``avoidance: planned``).

        Planned in the formation's frame for the vehicles in the loop; the others are obstacles where they were
        last seen. The safety layer's stop distance is fitted to the new formation: never more than half way
        from the collision distance to its closest pair of slots, so that it does not push neighbours off them."""
        state = self.state
        target = state.target
        if self.planner is None or target is None or target.fixed_positions is not None:
            return None
        active = state.safety.active
        idx = np.nonzero(active)[0]
        if len(idx) == 0:
            return None
        positions = state.safety.obstacle_positions(now(), state.snapshot()[0])
        goal_ned = target.goal()
        positions = np.where(np.isfinite(positions), positions, goal_ned)
        turn = rotation_about_down(target.heading_deg)
        relative = positions - target.leader
        relative[:, 2] = positions[:, 2] + target.altitude_m
        frame = relative @ turn  # NED -> formation frame (the inverse rotation)
        goal = np.zeros_like(frame)
        goal[:, :2] = target.offsets[target.assignment][:, :2]
        goal[~active] = frame[~active]
        params = self.planner
        leader_speed = float(target.speed_mps) if target.moving else 0.0
        u_max_xy = float(state.law.u_max[0])
        speed = max(0.5, min(params.speed_mps, 0.9 * u_max_xy - leader_speed))
        if speed != params.speed_mps:
            params = dataclasses.replace(params, speed_mps=speed)
        plan = plan_transition(frame[idx], goal[idx], params, obstacles=frame[~active])
        start, end = frame.copy(), goal.copy()
        start[idx], end[idx] = plan.start, plan.goal
        layer = np.zeros(len(frame))
        layer[idx] = plan.layer
        planned = dataclasses.replace(plan, start=start, goal=end, layer=layer)
        state.target = dataclasses.replace(target, plan=planned, plan_elapsed_s=0.0)
        self.fit_safety_layer(goal[idx])
        return planned

    def fit_safety_layer(self, slots: np.ndarray) -> None:
        """Fit the safety layer's stop distance and the repulsion's reach to the formation's closest slots."""
        law = self.state.law
        layer = law.safety_layer
        if layer is None:
            return
        collision = self.state.settings.collision_distance_m
        tightest = float(np.min(pdist(slots[:, :2]), initial=math.inf)) if len(slots) > 1 else math.inf
        stop = min(collision + self.STOP_MARGIN_M, collision + 0.5 * max(tightest - collision, 0.0))
        layer.params = dataclasses.replace(layer.params, stop_distance_m=max(stop, 1e-3))
        # Eq. 17 pushes neighbours apart below the safe distance: in a formation tighter than that, it would hold
        # every vehicle off its slot for good. The safety layer keeps such pairs apart instead.
        cap = self.REPULSION_FRACTION * tightest
        law.repulsion_cap_m = cap if cap < law.repulsion.safe_distance_m else None

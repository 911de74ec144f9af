"""The paper's experiments in closed loop, without asyncio: FormationLaw + PointMassDynamics at a fixed dt.

``python -m swarmctl.study.experiments [--controller adrc|p|pid] [--rate HZ] [--seed N]`` runs every
scenario and prints one table row each. ``run_scenario`` returns the metrics and the time series for tests
and plots.

All scenarios fly 4 UAVs at 10 m altitude with the virtual leader fixed at (0, 0), formation spacing
:data:`SPACING_M` = 2.5 m, heading 0, fixed slot assignment:

=====================================  ======================================================================
scenario                               what
=====================================  ======================================================================
``fig7_step``                          each UAV starts 5 m south, 5 m west and 2 m below its row slot: the
                                       step response of every axis (Fig. 7)
``fig9_row``                           row keeping: start within 0.5 m of the row slots (seeded), no wind
``fig9_row_wind``                      the same in a constant 1 m/s wind towards the east (Fig. 9)
``fig10_triangle_to_wedge``            triangle -> wedge, no repulsion: no collision (Fig. 10)
``fig11_wedge_to_column``              wedge -> column, no repulsion: UAVs 0 and 1 collide (Fig. 11)
``fig12_wedge_to_column_repulsion``    the same with repulsion: no collision, all reach their slots (Fig. 12)
=====================================  ======================================================================

Metrics (over all UAVs): minimum pairwise 3-D separation and the collisions (pairs that came closer than
:data:`~swarmctl.control.repulsion.COLLISION_DISTANCE_M` = 1.0 m); settling time (after which every UAV stays
within :data:`SETTLE_TOLERANCE_M` of its slot); overshoot (largest overshoot of any axis whose step is at
least :data:`OVERSHOOT_MIN_STEP_M`, as a fraction of that step; NaN if no axis made such a step); RMS of the
position error over the run; final error; and whether every UAV ended within :data:`SETTLE_TOLERANCE_M` of
its slot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarmctl.argv import ArgumentParser, positive_number, run_main, seed
from swarmctl.control.dynamics import PointMassDynamics, WindParams
from swarmctl.control.formation import desired_positions, formation_offsets
from swarmctl.control.law import CONTROLLER_KINDS, FormationLaw, default_params, make_controller
from swarmctl.control.repulsion import COLLISION_DISTANCE_M, RepulsionParams
from swarmctl.errors import ConfigError

__all__ = [
    "ALTITUDE_M",
    "OVERSHOOT_MIN_STEP_M",
    "SCENARIOS",
    "SETTLE_TOLERANCE_M",
    "SPACING_M",
    "ScenarioResult",
    "main",
    "run_scenario",
]

SCENARIOS = (
    "fig7_step",
    "fig9_row",
    "fig9_row_wind",
    "fig10_triangle_to_wedge",
    "fig11_wedge_to_column",
    "fig12_wedge_to_column_repulsion",
)
N_VEHICLES = 4
SPACING_M = 2.5
ALTITUDE_M = 10.0
SETTLE_TOLERANCE_M = 0.1
OVERSHOOT_MIN_STEP_M = 0.5
LEADER = np.array([0.0, 0.0, -ALTITUDE_M])


@dataclass(frozen=True, eq=False)
class ScenarioResult:
    """Metrics and time series of one closed-loop run. Series are sampled when each command was computed."""

    name: str
    controller_kind: str
    rate_hz: float
    seed: int
    t: np.ndarray
    """(T,) seconds."""
    positions: np.ndarray
    """(T, N, 3) NED positions (true, not measured)."""
    desired: np.ndarray
    """(T, N, 3) desired slot positions."""
    commands: np.ndarray
    """(T, N, 3) velocity commands sent."""
    min_separation_m: float
    min_separation_pair: tuple[int, int]
    collisions: int
    """Number of distinct pairs that came closer than ``collision_distance_m``."""
    collided_pairs: tuple[tuple[int, int], ...]
    collision_distance_m: float
    settling_time_s: float
    """Time after which every UAV stays within SETTLE_TOLERANCE_M of its slot; inf if it never settles."""
    overshoot: float
    """Largest overshoot over UAVs and axes, fraction of the step; NaN if no axis stepped."""
    rms_error_m: float
    final_error_m: float
    reached: bool


@dataclass(frozen=True)
class _Setup:
    start: np.ndarray
    desired: np.ndarray
    duration_s: float
    repulsion: bool
    wind: WindParams


def _slots(shape: str) -> np.ndarray:
    return desired_positions(LEADER, formation_offsets(shape, N_VEHICLES, SPACING_M))


def _setup(name: str, rng: np.random.Generator) -> _Setup:
    still = WindParams()
    if name == "fig7_step":
        row = _slots("row")
        return _Setup(row - np.array([5.0, 5.0, -2.0]), row, 15.0, False, still)
    if name in ("fig9_row", "fig9_row_wind"):
        row = _slots("row")
        radius = 0.5 * np.sqrt(rng.uniform(size=N_VEHICLES))
        angle = rng.uniform(0.0, 2.0 * math.pi, size=N_VEHICLES)
        start = row + np.column_stack([radius * np.cos(angle), radius * np.sin(angle), np.zeros(N_VEHICLES)])
        wind = WindParams(mean=(0.0, 1.0, 0.0)) if name == "fig9_row_wind" else still
        return _Setup(start, row, 20.0, False, wind)
    if name == "fig10_triangle_to_wedge":
        return _Setup(_slots("triangle"), _slots("wedge"), 20.0, False, still)
    if name == "fig11_wedge_to_column":
        return _Setup(_slots("wedge"), _slots("column"), 20.0, False, still)
    if name == "fig12_wedge_to_column_repulsion":
        return _Setup(_slots("wedge"), _slots("column"), 20.0, True, still)
    raise ConfigError(f"scenario must be one of {', '.join(SCENARIOS)}, got {name!r}")


def _pair_distances(positions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = positions.shape[1]
    i, j = np.triu_indices(n, k=1)
    return np.linalg.norm(positions[:, j] - positions[:, i], axis=2), i, j


def _settling_time(t: np.ndarray, error: np.ndarray) -> float:
    outside = (error > SETTLE_TOLERANCE_M).any(axis=1)
    if not outside.any():
        return 0.0
    last = int(np.flatnonzero(outside)[-1])
    return math.inf if last == len(t) - 1 else float(t[last + 1])


def _overshoot(start: np.ndarray, target: np.ndarray, positions: np.ndarray) -> float:
    step = target - start
    stepped = np.abs(step) >= OVERSHOOT_MIN_STEP_M
    if not stepped.any():
        return math.nan
    beyond = (positions - target) * np.sign(step)
    fraction = np.maximum(beyond.max(axis=0), 0.0) / np.where(stepped, np.abs(step), 1.0)
    return float(fraction[stepped].max())


def run_scenario(
    name: str, controller_kind: str = "adrc", rate_hz: float = 20.0, seed: int = 0
) -> ScenarioResult:
    """Run one scenario in closed loop (see the module docstring) and measure it."""
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ConfigError(f"rate_hz must be a finite rate > 0, got {rate_hz!r}")
    rng = np.random.default_rng(seed)
    setup = _setup(name, rng)
    dt = 1.0 / rate_hz
    params = default_params(controller_kind)
    controller = make_controller(controller_kind, params, dt, N_VEHICLES)
    repulsion = RepulsionParams() if setup.repulsion else RepulsionParams(enabled=False)
    law = FormationLaw(controller, repulsion, params.u_max)
    dynamics = PointMassDynamics(setup.start, wind=setup.wind, rng=rng)
    steps = round(setup.duration_s * rate_hz)

    positions = np.empty((steps, N_VEHICLES, 3))
    commands = np.empty((steps, N_VEHICLES, 3))
    measured, _ = dynamics.measure()
    controller.reset(measured, setup.desired)
    for k in range(steps):
        measured, _ = dynamics.measure()
        positions[k] = dynamics.position
        commands[k] = law.step(setup.desired, measured).command
        dynamics.step(commands[k], dt)

    t = np.arange(steps) * dt
    desired = np.broadcast_to(setup.desired, positions.shape).copy()
    distances, pair_i, pair_j = _pair_distances(positions)
    closest = np.unravel_index(int(np.argmin(distances)), distances.shape)
    collided = (distances < COLLISION_DISTANCE_M).any(axis=0)
    error = np.linalg.norm(positions - desired, axis=2)
    collided_pairs = tuple((int(a), int(b)) for a, b in zip(pair_i[collided], pair_j[collided]))
    return ScenarioResult(
        name=name,
        controller_kind=controller_kind,
        rate_hz=float(rate_hz),
        seed=seed,
        t=t,
        positions=positions,
        desired=desired,
        commands=commands,
        min_separation_m=float(distances[closest]),
        min_separation_pair=(int(pair_i[closest[1]]), int(pair_j[closest[1]])),
        collisions=len(collided_pairs),
        collided_pairs=collided_pairs,
        collision_distance_m=COLLISION_DISTANCE_M,
        settling_time_s=_settling_time(t, error),
        overshoot=_overshoot(setup.start, setup.desired, positions),
        rms_error_m=float(np.sqrt(np.mean(error**2))),
        final_error_m=float(error[-1].max()),
        reached=bool((error[-1] <= SETTLE_TOLERANCE_M).all()),
    )


def format_table(results: list[ScenarioResult]) -> str:
    """The results as a fixed-width text table."""
    header = (
        f"{'scenario':34s} {'min sep m':>9s} {'collisions':>10s} {'settle s':>8s} {'overshoot':>9s} "
        f"{'RMS err m':>9s} {'final m':>8s} {'reached':>7s}"
    )
    lines = [header, "-" * len(header)]
    for r in results:
        overshoot = "-" if math.isnan(r.overshoot) else f"{100 * r.overshoot:.1f} %"
        pairs = " ".join(f"{a}-{b}" for a, b in r.collided_pairs)
        collisions = f"{r.collisions}" + (f" ({pairs})" if pairs else "")
        lines.append(
            f"{r.name:34s} {r.min_separation_m:9.2f} {collisions:>10s} {r.settling_time_s:8.2f} "
            f"{overshoot:>9s} "
            f"{r.rms_error_m:9.3f} {r.final_error_m:8.3f} {'yes' if r.reached else 'no':>7s}"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(
        prog="python -m swarmctl.study.experiments",
        description="Run the paper's formation experiments in closed loop and print their metrics.",
    )
    parser.add_argument("--controller", choices=CONTROLLER_KINDS, default="adrc", help="(default adrc)")
    parser.add_argument("--rate", type=positive_number, default=20.0, help="control rate in Hz (default 20)")
    parser.add_argument("--seed", type=seed, default=0, help="seed of the wind, gusts and noise (default 0)")
    parser.add_argument(
        "--scenario", choices=SCENARIOS, action="append", help="run only this one (repeatable)"
    )
    args = parser.parse_args(argv)
    names = args.scenario or list(SCENARIOS)
    try:
        results = [run_scenario(name, args.controller, args.rate, args.seed) for name in names]
    except ConfigError as exc:
        parser.error(str(exc))
    print(
        f"controller {args.controller}, {args.rate:g} Hz, seed {args.seed}, {N_VEHICLES} UAVs, spacing "
        f"{SPACING_M:g} m, collision distance {COLLISION_DISTANCE_M:g} m"
    )
    print(format_table(results))
    return 0


if __name__ == "__main__":
    run_main(main, "python -m swarmctl.study.experiments")

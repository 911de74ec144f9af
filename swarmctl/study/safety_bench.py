"""Benchmark of one control tick: ``python -m swarmctl.study.safety_bench [--repeats K]``.

Prints p50 and p99 (microseconds) of one :class:`~swarmctl.control.law.FormationLaw` step (ADRC + repulsion +
limit), of the repulsion alone and of the reactive safety layer alone (random commands up to the limit, so that
many pairs need braking), for N = 4, 10, 100, 1000 and 10000 vehicles flying a grid formation
(spacing 2.5 m, positions jittered by 0.4 m so that some pairs are inside the safe distance). The repulsion
is timed with both pair searches (all-pairs distances up to N = 1000, and the KD-tree) to justify
:data:`~swarmctl.control.repulsion.KDTREE_MIN_VEHICLES`. Targets: the law at N = 1000 under 1 ms, N = 10000 under
10 ms; the safety layer at N = 100 under 1 ms, N = 1000 under 10 ms.

This module reads the wall clock (``time.perf_counter_ns``) and prints; the control code it measures does not.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from swarmctl.argv import ArgumentParser, integer, run_main
from swarmctl.control.adrc import AdrcController, AdrcParams
from swarmctl.control.barrier import BarrierParams, SafetyLayer
from swarmctl.control.formation import desired_positions, formation_offsets
from swarmctl.control.law import FormationLaw
from swarmctl.control.repulsion import KDTREE_MIN_VEHICLES, RepulsionParams, repulsion_velocity

__all__ = ["SIZES", "bench_size", "main", "percentiles_us"]

SIZES = (4, 10, 100, 1000, 10000)
ALL_PAIRS_MAX_N = 1000  # beyond this the all-pairs pair list alone takes hundreds of MB


def percentiles_us(func: Callable[[], object], repeats: int) -> tuple[float, float]:
    """(p50, p99) of ``func``'s run time in microseconds over ``repeats`` calls, after a few warm-up calls."""
    for _ in range(min(5, repeats)):
        func()
    samples = np.empty(repeats)
    for k in range(repeats):
        start = time.perf_counter_ns()
        func()
        samples[k] = time.perf_counter_ns() - start
    p50, p99 = np.percentile(samples, [50, 99]) / 1e3
    return float(p50), float(p99)


def _scene(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    desired = desired_positions(np.array([0.0, 0.0, -10.0]), formation_offsets("grid", n, 2.5))
    measured = desired + rng.normal(scale=0.4, size=desired.shape) * np.array([1.0, 1.0, 0.25])
    return desired, measured


def bench_size(n: int, repeats: int, rng: np.random.Generator) -> dict[str, tuple[float, float] | None]:
    """Timings (p50, p99 in us) for one N: law step, repulsion (auto), all-pairs, KD-tree."""
    dt = 0.05
    desired, measured = _scene(n, rng)
    params = AdrcParams()
    repulsion = RepulsionParams()
    controller = AdrcController(params, dt, n)
    controller.reset(measured)
    law = FormationLaw(controller, repulsion, params.u_max)
    reps = max(20, repeats // max(1, n // 1000))
    layer = SafetyLayer(BarrierParams(), params, dt, n)
    layer.reset()
    commands = rng.uniform(-1.0, 1.0, measured.shape) * params.u_max
    out: dict[str, tuple[float, float] | None] = {
        "law": percentiles_us(lambda: law.step(desired, measured), reps),
        "safety_layer": percentiles_us(lambda: layer.filter(measured, commands, params.u_max), reps),
        "repulsion": percentiles_us(lambda: repulsion_velocity(measured, repulsion), reps),
        "all_pairs": None,
        "kdtree": percentiles_us(lambda: repulsion_velocity(measured, repulsion, method="kdtree"), reps),
    }
    if n <= ALL_PAIRS_MAX_N:
        out["all_pairs"] = percentiles_us(
            lambda: repulsion_velocity(measured, repulsion, method="all_pairs"), reps
        )
    return out


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(
        prog="python -m swarmctl.study.safety_bench",
        description="Time one control tick: the formation law, the repulsion (both pair searches) and the safety layer."
    )
    parser.add_argument("--repeats", type=integer(1), default=500, help="timed calls per figure (fewer for large N)")
    parser.add_argument("--sizes", type=integer(2, 100_000), nargs="+", default=list(SIZES), metavar="N",
                        help=f"swarm sizes (default {' '.join(map(str, SIZES))})")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(0)
    print(f"one control tick, microseconds p50 / p99 (KD-tree from N >= {KDTREE_MIN_VEHICLES})")
    header = (
        f"{'N':>6s} {'law step':>17s} {'safety layer':>17s} {'repulsion':>17s} {'all-pairs':>17s} {'KD-tree':>17s}"
    )
    print(header)
    print("-" * len(header))

    def cell(value: tuple[float, float] | None) -> str:
        return f"{'-':>17s}" if value is None else f"{value[0]:8.1f} /{value[1]:8.1f}"

    for n in args.sizes:
        figures = bench_size(n, args.repeats, rng)
        print(
            f"{n:6d} {cell(figures['law'])} {cell(figures['safety_layer'])} {cell(figures['repulsion'])} "
            f"{cell(figures['all_pairs'])} "
            f"{cell(figures['kdtree'])}"
        )
    return 0


if __name__ == "__main__":
    run_main(main, "python -m swarmctl.study.safety_bench")

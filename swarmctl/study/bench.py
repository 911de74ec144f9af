"""``swarmctl bench``: what the swarm costs, printed as a table (and optionally JSON).

- the pure control step (ADRC + repulsion) for several N (from :mod:`swarmctl.study.safety_bench`);
- a mock mission flown at ``--speed max`` for N = 4, 10, 50, 100: simulated seconds per wall second (the
  real-time factor) and the loop's compute time per tick (p50/p99) at 20 Hz;
- the mock swarm at scale, N = 10, 100, 1000 (takeoff, a grid formation held 20 s, land, at ``--speed max``;
  the median of three flights):
  the real-time factor against wall time and against the process's CPU time (which a busy machine does not
  inflate), and the control tick's compute time (wall p50/p99 and its own CPU time p50);
- the loop's period jitter in real time for N = 4 and 10 at 20 and 50 Hz on the mock swarm, and for N = 4
  simulated PX4-like vehicles over MAVSDK (`swarmctl sim` in its own process);
- memory per vehicle (growth of the process's resident memory divided by N) for the mock and MAVSDK backends.

Figures are measurements of this machine at this moment, not assertions: nothing here fails on a slow machine.
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import platform
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from swarmctl import clock
from swarmctl.backends import open_backend
from swarmctl.errors import ConfigError
from swarmctl.mission.model import MAX_RATE_HZ, MIN_RATE_HZ
from swarmctl.study.machine import machine_text
from swarmctl.study.results_doc import check_results_folder, printed, write_section
from swarmctl.study.sim_process import SimProcess

if TYPE_CHECKING:
    from swarmctl.mission import Mission

__all__ = ["SCALE_SIZES", "fly_benchmark", "grid_mission", "main", "mission_for"]

SCALE_SIZES = (10, 100, 1000)
"""The swarm sizes of the scale rows."""
SCALE_FLIGHTS = 3
"""Each scale row is the median of this many flights: on a shared virtual machine one flight's wall time can
be a third longer than the next one's."""


def mission_for(n: int, rate_hz: float = 20.0, hold_s: float = 20.0) -> Mission:
    from swarmctl.mission import parse_mission

    spacing = 3.0
    text = f"""
name: bench-{n}
vehicles: {n}
rate_hz: {rate_hz:g}
altitude_m: 5
spawn: {{layout: grid, spacing_m: {spacing}}}
steps:
  - takeoff
  - formation: {{shape: grid, spacing_m: {spacing}}}
  - hold: {{duration_s: {hold_s:g}}}
  - move: {{to: [10, 0], speed_mps: 1.0}}
  - formation: {{shape: circle, spacing_m: {spacing}}}
  - hold: {{duration_s: {hold_s:g}}}
  - land
"""
    return parse_mission(text, source=f"<bench {n}>")


def grid_mission(n: int, rate_hz: float = 20.0, hold_s: float = 20.0) -> Mission:
    """Take off, fly into a grid formation, hold it ``hold_s``, land: a flight whose length does not grow with N
    (the grid is where the vehicles spawn, so nobody crosses the swarm)."""
    from swarmctl.mission import parse_mission

    text = f"""
name: scale-{n}
vehicles: {n}
rate_hz: {rate_hz:g}
altitude_m: 5
spawn: {{layout: grid, spacing_m: 3}}
steps:
  - takeoff
  - formation: {{shape: grid, spacing_m: 3}}
  - hold: {{duration_s: {hold_s:g}}}
  - land
"""
    return parse_mission(text, source=f"<scale {n}>")


async def _fly(mission: Any) -> dict[str, Any]:
    from swarmctl.mission.replay import MissionRun, build_fleet, fly_mission
    from swarmctl.vehicles.mock import mock_swarm_for

    async with mock_swarm_for(mission) as swarm:
        fleet = build_fleet(mission, swarm.vehicles)
        run = MissionRun(mission, fleet, "mock")
        await fly_mission(run, handle_signals=False)
        return run.summary()


def fly_benchmark(
    n: int, speed: float = math.inf, rate_hz: float = 20.0, hold_s: float = 20.0, mission: Mission | None = None
) -> dict[str, Any]:
    """Fly ``mission`` (default: :func:`mission_for`) on the mock swarm; its real-time factor and loop figures."""
    mission = mission_for(n, rate_hz, hold_s) if mission is None else mission
    started, started_cpu = time.perf_counter(), time.process_time()
    summary = clock.run(_fly(mission), speed)
    wall, cpu = time.perf_counter() - started, time.process_time() - started_cpu
    loop = summary["loop"]
    return {
        "vehicles": n,
        "rate_hz": rate_hz,
        "speed": "max" if math.isinf(speed) else speed,
        "outcome": summary["outcome"],
        "sim_s": summary["duration_s"],
        "wall_s": round(wall, 3),
        "cpu_s": round(cpu, 3),
        "realtime_factor": round(summary["duration_s"] / wall, 1),
        "realtime_factor_cpu": round(summary["duration_s"] / cpu, 1),
        **{k: loop[k] for k in ("ticks", "overruns", "period_p50_ms", "period_p99_ms", "compute_p50_us", "compute_p99_us",
                                "compute_cpu_p50_us")},
    }


def parse_scale_sizes(text: str) -> list[tuple[int, float]]:
    """``10@50,100@20`` -> [(10, 50.0), (100, 20.0)]; a clear error otherwise."""
    sizes = []
    for item in text.split(","):
        n, _, rate = item.partition("@")
        try:
            size = (int(n), float(rate))
        except ValueError:
            size = (0, 0.0)
        if not (1 <= size[0] <= 250 and MIN_RATE_HZ <= size[1] <= MAX_RATE_HZ):
            raise ConfigError(
                f"--mavsdk-scale: {item!r}: allowed: N@HZ with 1 <= N <= 250 and {MIN_RATE_HZ:g} <= HZ <= "
                f"{MAX_RATE_HZ:g}, comma-separated (e.g. 10@50,100@20)"
            )
        sizes.append(size)
    return sizes


BENCH_BEGIN = "<!-- bench: begin (swarmctl bench --results docs/ writes this section) -->"
BENCH_END = "<!-- bench: end -->"
SCALE_BEGIN = "<!-- bench-mavsdk-scale: begin (swarmctl bench --mavsdk-scale N@HZ,... --results docs/ writes this section) -->"
SCALE_END = "<!-- bench-mavsdk-scale: end -->"


def main(
    json_path: str | None = None, quick: bool = False, mavsdk_scale: str | None = None, results: str | None = None
) -> int:
    """``swarmctl bench``: print the figures; ``json_path`` also writes them as JSON, ``results`` (a folder) puts
    what was printed into its ``results.md``, with the machine and the date."""
    if results:
        check_results_folder(results)
    with printed() as output:
        figures = _scale_only(mavsdk_scale) if mavsdk_scale else _all_figures(quick)
    if json_path:
        Path(json_path).write_text(json.dumps(figures, indent=2) + "\n")
    if results:
        print(f"wrote {write_section(Path(results), *_section(mavsdk_scale, quick, output.getvalue()))}")
    return 0


def _section(mavsdk_scale: str | None, quick: bool, text: str) -> tuple[str, str, str]:
    when = time.strftime("%Y-%m-%d", time.gmtime())
    block = "```\n" + text.strip("\n") + "\n```"
    if mavsdk_scale:
        body = (f"### Many vehicles over MAVSDK\n\n`swarmctl bench --mavsdk-scale {mavsdk_scale} --results docs/` on "
                f"{machine_text()}, {when}: take off, grid, hold 20 s, land, over MAVSDK against `swarmctl sim`; the "
                "ground station in its own process, the simulator in its own (one per 50 vehicles, `--processes "
                "auto`), with the share of a core each used over the flight (the simulator's summed over its "
                f"processes).\n\n{block}")
        return SCALE_BEGIN, SCALE_END, f"{SCALE_BEGIN}\n{body}\n{SCALE_END}"
    command = "swarmctl bench --quick --results docs/" if quick else "swarmctl bench --results docs/"
    body = f"## Benchmark\n\n`{command}` on {machine_text()}, {when}:\n\n{block}"
    return BENCH_BEGIN, BENCH_END, f"{BENCH_BEGIN}\n{body}\n{BENCH_END}"


def _scale_only(mavsdk_scale: str) -> dict[str, Any]:
    return {"mavsdk_scale": mavsdk_scale_rows(parse_scale_sizes(mavsdk_scale))}


def _all_figures(quick: bool) -> dict[str, Any]:
    results: dict[str, Any] = {
        "machine": {"python": platform.python_version(), "platform": platform.platform(), "cpu": platform.processor(),
                    "cpus": os.cpu_count()},
    }
    results["control"] = _control_step(quick)
    print()
    results["mock_speed_max"] = _speed_max_rows(quick)
    results.update(_scale_rows(quick))
    results.update(_realtime_rows(quick))
    results["mavsdk_realtime_jitter"] = _mavsdk_rows(quick)
    results["memory"] = _memory_rows()
    return results


def _speed_max_rows(quick: bool) -> list[dict[str, Any]]:
    """:func:`mission_for` on the mock at --speed max for a few N, printed as a table."""
    print("mock mission at --speed max (20 Hz loop)")
    print(f"{'N':>5} {'sim s':>7} {'wall s':>7} {'x real time':>11} {'compute p50 us':>15} {'p99 us':>8}")
    fly_rows = []
    for n in (4, 10, 50) if quick else (4, 10, 50, 100):
        row = fly_benchmark(n, hold_s=5.0 if quick else 20.0)
        fly_rows.append(row)
        print(
            f"{n:>5} {row['sim_s']:>7.1f} {row['wall_s']:>7.2f} {row['realtime_factor']:>11.1f} "
            f"{row['compute_p50_us']:>15.1f} {row['compute_p99_us']:>8.1f}"
        )
    return fly_rows


def _scale_rows(quick: bool) -> dict[str, Any]:
    """:func:`grid_mission` on the mock at --speed max for :data:`SCALE_SIZES`, and the load average meanwhile."""
    hold = 5.0 if quick else 20.0
    flights = 1 if quick else SCALE_FLIGHTS
    print(f"\nmock swarm at scale: takeoff, grid formation held {hold:g} s, land, at --speed max (20 Hz loop)"
          + (f", the median of {flights} flights" if flights > 1 else ""))
    print(f"{'N':>5} {'sim s':>7} {'wall s':>7} {'x real time':>11} {'x per CPU s':>11} {'tick p50 us':>12} "
          f"{'p99 us':>8} {'tick CPU p50 us':>15}")
    scale_rows = []
    for n in SCALE_SIZES:
        runs = sorted((fly_benchmark(n, mission=grid_mission(n, hold_s=hold)) for _ in range(flights)),
                      key=lambda r: r["realtime_factor"])
        row = runs[len(runs) // 2]
        scale_rows.append(row)
        print(
            f"{n:>5} {row['sim_s']:>7.1f} {row['wall_s']:>7.2f} {row['realtime_factor']:>11.1f} "
            f"{row['realtime_factor_cpu']:>11.1f} {row['compute_p50_us']:>12.1f} {row['compute_p99_us']:>8.1f} "
            f"{row['compute_cpu_p50_us']:>15.1f}"
        )
    results = {"mock_scale": scale_rows, "mock_scale_load": _load_text()}
    print(f"(the machine's load average when the rows were taken: {_load_text()})")
    return results


def _realtime_rows(quick: bool) -> dict[str, Any]:
    """The machine's own sleep lateness, then the mock swarm's loop period in real time."""
    baseline = _machine_jitter(seconds=5.0 if quick else 10.0)
    print(
        f"\nthe machine itself: a bare asyncio.sleep loop at 20 Hz wakes late by p50 {baseline['p50']:.2f} ms, "
        f"p99 {baseline['p99']:.2f} ms, max {baseline['max']:.2f} ms (the floor under every real-time figure)"
    )
    print("\nloop period in real time (mock swarm)")
    print(f"{'N':>5} {'Hz':>4} {'period p50 ms':>14} {'p99 ms':>8} {'setpoints p99 ms':>17} {'overruns':>9} "
          f"{'compute p99 us':>15}")
    jitter_rows = []
    for n, rate in ((4, 20.0), (4, 50.0), (10, 20.0), (10, 50.0)):
        row = _jitter(n, rate, seconds=3.0 if quick else 10.0)
        jitter_rows.append(row)
        print(
            f"{n:>5} {rate:>4.0f} {row['period_p50_ms']:>14.3f} {row['period_p99_ms']:>8.3f} "
            f"{row['handover_period_p99_ms']:>17.3f} {row['overruns']:>9} {row['compute_p99_us']:>15.1f}"
        )
    return {"machine_sleep_lateness_ms": baseline, "mock_realtime_jitter": jitter_rows}


def _mavsdk_rows(quick: bool) -> list[dict[str, Any]]:
    """The loop period in real time over MAVSDK against `swarmctl sim`, at 20 and 50 Hz."""
    print("\nloop period in real time over MAVSDK (4 simulated PX4-like vehicles, `swarmctl sim` in its own process)")
    print(f"{'N':>5} {'Hz':>4} {'period p50 ms':>14} {'p99 ms':>8} {'setpoints p99 ms':>17} {'overruns':>9} "
          f"{'compute p99 us':>15} {'telemetry->setpoint p50 ms':>27} {'p99 ms':>7}")
    mavsdk_rows = []
    for rate in (20.0, 50.0):
        row = _mavsdk_jitter(4, rate, seconds=3.0 if quick else 10.0)
        mavsdk_rows.append(row)
        if "error" in row:
            print(f"{4:>5} {rate:>4.0f} {row['error']}")
            continue
        print(
            f"{4:>5} {rate:>4.0f} {row['period_p50_ms']:>14.3f} {row['period_p99_ms']:>8.3f} "
            f"{row['handover_period_p99_ms']:>17.3f} {row['overruns']:>9} {row['compute_p99_us']:>15.1f} "
            f"{row['latency_p50_ms']:>27.1f} "
            f"{row['latency_p99_ms']:>7.1f}"
        )
    return mavsdk_rows


def _memory_rows() -> dict[str, float]:
    """Resident memory per vehicle, mock and MAVSDK, in fresh processes."""
    memory = {"mock_kib_per_vehicle": _mock_memory(), "mavsdk_kib_per_vehicle": _mavsdk_memory()}
    print(
        f"\nmemory per vehicle (resident memory, fresh processes): mock {memory['mock_kib_per_vehicle']:.0f} KiB "
        f"(10 against 200 vehicles), MAVSDK {memory['mavsdk_kib_per_vehicle']:.0f} KiB (1 against 4, connected, "
        "telemetry streaming)"
    )
    return memory


def _load_text() -> str:
    try:
        one, five, fifteen = os.getloadavg()
    except OSError:
        return "unknown"
    return f"{one:.1f} / {five:.1f} / {fifteen:.1f} over 1 / 5 / 15 min, {os.cpu_count()} CPUs"


def _control_step(quick: bool) -> list[dict[str, Any]]:
    """The pure control tick (law step, repulsion by each pair search) for N = 4 ... 10000, printed as a table."""
    import numpy as np

    from swarmctl.control.repulsion import KDTREE_MIN_VEHICLES
    from swarmctl.study import safety_bench as control_bench

    rng = np.random.default_rng(0)
    repeats = 100 if quick else 500
    print(f"control tick, microseconds p50 / p99 (KD-tree from N >= {KDTREE_MIN_VEHICLES})")
    print(f"{'N':>6} {'law step':>17} {'repulsion':>17} {'all-pairs':>17} {'KD-tree':>17}")

    def cell(value: tuple[float, float] | None) -> str:
        return f"{'-':>17}" if value is None else f"{value[0]:8.1f} /{value[1]:8.1f}"

    rows = []
    for n in control_bench.SIZES:
        figures = control_bench.bench_size(n, repeats, rng)
        rows.append({"vehicles": n, **{k: None if v is None else list(v) for k, v in figures.items()}})
        print(f"{n:>6} {cell(figures['law'])} {cell(figures['repulsion'])} {cell(figures['all_pairs'])} "
              f"{cell(figures['kdtree'])}")
    return rows


_JITTER_KEYS = ("ticks", "overruns", "period_p50_ms", "period_p99_ms", "period_max_ms", "handover_period_p99_ms",
                "compute_p50_us", "compute_p99_us", "latency_p50_ms", "latency_p99_ms")
"""The loop figures of a real-time row: the period between tick starts, and between setpoint hand-overs (tick
ends, so the compute time's own jitter is in it)."""


def _hold_mission(name: str, n: int, rate_hz: float, seconds: float, shape: str) -> Mission:
    """Take off, fly into formation ``shape`` (3 m), hold it ``seconds``, land: the flight a real-time row times."""
    from swarmctl.mission import parse_mission

    return parse_mission(
        f"name: {name}\nvehicles: {n}\nrate_hz: {rate_hz:g}\naltitude_m: 3\n"
        f"steps:\n  - takeoff\n  - formation: {{shape: {shape}, spacing_m: 3}}\n"
        f"  - hold: {{duration_s: {seconds:g}}}\n  - land\n",
        source=f"<{name}>",
    )


def _jitter(n: int, rate_hz: float, seconds: float) -> dict[str, Any]:
    """Fly a short hold in real time and report the loop's period distribution."""
    summary = clock.run(_fly(_hold_mission("jitter", n, rate_hz, seconds, "grid")), 1.0)
    loop = summary["loop"]
    return {k: loop[k] for k in _JITTER_KEYS}


def _machine_jitter(seconds: float) -> dict[str, float]:
    """How late a bare asyncio loop wakes for 20 Hz deadlines: the scheduling noise of this machine."""

    async def measure() -> list[float]:
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        late = []
        for k in range(1, int(seconds * 20) + 1):
            deadline = t0 + k * 0.05
            await asyncio.sleep(max(0.0, deadline - loop.time()))
            late.append((loop.time() - deadline) * 1e3)
        return late

    import numpy as np

    late = np.asarray(clock.run(measure(), 1.0))
    return {"p50": round(float(np.percentile(late, 50)), 3), "p99": round(float(np.percentile(late, 99)), 3),
            "max": round(float(late.max()), 3)}


def _rss_kib() -> float:
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 1024.0


def memory_probe(backend: str, n: int, base_port: int = 0) -> float:
    """Resident memory (KiB) of this process with ``n`` connected vehicles of ``backend`` streaming telemetry."""
    if backend == "mock":

        async def mock() -> float:
            async with open_backend("mock", vehicles=n) as swarm:
                await asyncio.gather(*(v.connect(10.0) for v in swarm.vehicles))
                await asyncio.sleep(5.0)
                return _rss_kib()

        return clock.run(mock(), math.inf)
    from swarmctl.vehicles.mavsdk import px4_sitl_urls

    async def mavsdk() -> float:
        async with open_backend("mavsdk", px4_sitl_urls(n, base_port)) as swarm:
            await asyncio.gather(*(v.connect(20.0) for v in swarm.vehicles))
            await asyncio.sleep(3.0)
            return _rss_kib()

    return asyncio.run(mavsdk())


def _probe_in_subprocess(backend: str, n: int, base_port: int = 0) -> float:
    code = f"from swarmctl.study.bench import memory_probe; print(memory_probe({backend!r}, {n}, {base_port}))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def _mock_memory(small: int = 10, large: int = 200) -> float:
    """Marginal memory per mock vehicle: fresh processes with ``small`` and ``large`` vehicles."""
    return (_probe_in_subprocess("mock", large) - _probe_in_subprocess("mock", small)) / (large - small)


def _mavsdk_memory(n: int = 4) -> float:
    """Marginal memory per MAVSDK vehicle (1 against ``n`` connected, fresh processes; the simulator apart)."""
    with _start_sim(n) as sim:
        one = _probe_in_subprocess("mavsdk", 1, sim.base_port)
        many = _probe_in_subprocess("mavsdk", n, sim.base_port)
    return (many - one) / (n - 1)


def _start_sim(n: int, layout: str = "row") -> SimProcess:
    """The simulator with ``n`` vehicles 3 m apart in ``layout`` (``rows``: the grid formation's own)."""
    return SimProcess(n, ["--layout", layout, "--spacing", "3"])


def _mavsdk_jitter(n: int, rate_hz: float, seconds: float) -> dict[str, Any]:
    """The same short hold as :func:`_jitter`, flown through MAVSDK against `swarmctl sim`."""
    row = mavsdk_flight(n, rate_hz, seconds, "row")
    if "error" in row:
        return {"error": row["error"]}
    return {k: row[k] for k in _JITTER_KEYS}


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds so far of process ``pid`` and the processes it started (a simulator spread over
    processes), from Linux /proc; a process that has just ended counts 0."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    except OSError:
        return 0.0
    own = (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    return own + sum(_cpu_s(int(child)) for child in children)


def mavsdk_flight(n: int, rate_hz: float, seconds: float, shape: str = "grid") -> dict[str, Any]:
    """Take off, ``shape``, hold ``seconds``, land: ``n`` vehicles over MAVSDK against a fresh `swarmctl sim`, in
    real time. The loop's figures, the telemetry-to-setpoint latency, and how much of a core the ground station
    (this process, MAVSDK's core included) and the simulator used; ``error`` when the flight did not complete."""
    from swarmctl.errors import SwarmError
    from swarmctl.mission.replay import MissionRun, build_fleet, fly_mission
    from swarmctl.vehicles.mavsdk import MavsdkSwarm, px4_sitl_urls

    mission = _hold_mission(f"mavsdk-{n}", n, rate_hz, seconds, shape)
    try:  # spawned where the formation will be, so that the hold is a hold, not the way there
        sim = _start_sim(n, {"grid": "rows"}.get(shape, "row"))
    except SwarmError as exc:
        return {"vehicles": n, "rate_hz": rate_hz, "error": str(exc)}

    async def fly() -> dict[str, Any]:
        async with MavsdkSwarm(px4_sitl_urls(n, sim.base_port)) as swarm:
            run = MissionRun(mission, build_fleet(mission, swarm.vehicles), "mavsdk")
            await fly_mission(run, handle_signals=False)
            return run.summary()

    try:
        started, started_cpu, sim_cpu = time.perf_counter(), time.process_time(), _cpu_s(sim.proc.pid)
        summary = clock.run(fly(), 1.0)
        wall = time.perf_counter() - started
        used = {"ground_station_core_pct": round(100 * (time.process_time() - started_cpu) / wall, 1),
                "sim_core_pct": round(100 * (_cpu_s(sim.proc.pid) - sim_cpu) / wall, 1)}  # fmt: skip
    except (SwarmError, OSError) as exc:  # one row failed: the others still fly
        return {"vehicles": n, "rate_hz": rate_hz, "error": "; ".join(filter(None, [str(exc), sim.exit_note()]))}
    finally:
        sim.stop()
    loop = summary["loop"]
    formations = [step for step in summary["steps"] if step["kind"] == "formation"]
    row: dict[str, Any] = {"vehicles": n, "rate_hz": rate_hz, "outcome": summary["outcome"], **used,
                           "collisions": summary["collisions"], "min_separation_m": summary["min_separation_m"],
                           "formations_settled": sum(step["t_settled_s"] is not None for step in formations),
                           "formations": len(formations), **{k: loop[k] for k in _JITTER_KEYS}}  # fmt: skip
    if summary["outcome"] != "completed":
        row["error"] = f"flight {summary['outcome']}: {summary['error']}"
    return row


def mavsdk_scale_rows(sizes: Sequence[tuple[int, float]], seconds: float = 20.0) -> list[dict[str, Any]]:
    """``swarmctl bench --mavsdk-scale N@HZ,...``: :func:`mavsdk_flight` for each size, printed as a table."""
    print(f"grid held {seconds:g} s over MAVSDK against `swarmctl sim`, in real time")
    print(f"{'N':>5} {'Hz':>4} {'period p50 ms':>14} {'p99 ms':>8} {'max ms':>7} {'setpoints p99 ms':>17} {'overruns':>9} "
          f"{'latency p50 ms':>15} {'p99 ms':>7} {'station % core':>15} {'sim % core':>11} {'settled':>8} "
          f"{'collisions':>11}")  # fmt: skip
    rows = []
    for n, rate in sizes:
        row = mavsdk_flight(n, rate, seconds)
        rows.append(row)
        if "ground_station_core_pct" not in row:
            print(f"{n:>5} {rate:>4.0f} {row['error']}")
            continue
        ms = {k: "-" if row[k] is None else f"{row[k]:.1f}" for k in _JITTER_KEYS if k.endswith("_ms")}
        print(f"{n:>5} {rate:>4.0f} {ms['period_p50_ms']:>14} {ms['period_p99_ms']:>8} {ms['period_max_ms']:>7} "
              f"{ms['handover_period_p99_ms']:>17} {row['overruns']:>9} "
              f"{ms['latency_p50_ms']:>15} {ms['latency_p99_ms']:>7} {row['ground_station_core_pct']:>15.1f} "
              f"{row['sim_core_pct']:>11.1f} {row['formations_settled']:>4}/{row['formations']:<3} "
              f"{row['collisions']:>11}")  # fmt: skip
        if "error" in row:
            print(f"      {row['error']}")
    return rows

"""``docs/results.md`` and ``docs/figures/``: the comparison, the tuning, the benchmark and the paper's figures,
regenerated in one run (:func:`write_results`)."""

from __future__ import annotations

import contextlib
import io
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from swarmctl.control.adrc import AdrcParams
from swarmctl.control.baselines import PidParams, PParams
from swarmctl.control.law import CONTROLLER_KINDS
from swarmctl.study.compare.flights import (
    CONDITIONS,
    DEFAULT_MISSIONS,
    STEADY_S,
    TUNED_GAINS,
    FlightMetrics,
    compare,
    fly_variant,
    load_mission,
    shipped,
)
from swarmctl.study.compare.plots import plot_comparison
from swarmctl.study.compare.tables import (
    ClaimCheck,
    _number,
    check_claim,
    format_conditions,
    format_gains,
    format_table,
)
from swarmctl.study.compare.tune import (
    TUNE_MISSIONS,
    TUNE_OVERSHOOT_MAX_M,
    TUNE_TOLERANCE,
    format_tuning,
    tune,
)
from swarmctl.study.machine import machine_text

__all__ = ["write_results"]


def write_results(docs: Path | str, quick_bench: bool = False, jobs: int = 2) -> Path:
    """Regenerate ``docs/results.md`` and ``docs/figures/``: comparison, benchmark, the paper's figures."""
    import shutil
    import tempfile

    from swarmctl.report.plot import plot_log

    docs = Path(docs)
    figures = docs / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="swarmctl-results-") as tmp:
        logs = Path(tmp)
        results = compare(DEFAULT_MISSIONS, log_root=logs / "compare", jobs=jobs)
        compare_s = time.perf_counter() - started
        plot_comparison(results, figures)
        # The wind case of Fig. 9 with ADRC: the ESO's estimate against the injected wind.
        wind_log = logs / "compare" / "fig09-row-keeping" / "wind1" / "adrc"
        _copy_figures(
            plot_log(wind_log, logs / "fig09-wind1", kinds=("disturbance", "vehicle")).files,
            figures,
            "fig09-wind1-adrc-",
        )
        # The paper's wedge -> column pair, and a Fig. 7-like per-axis plot of the colliding vehicle.
        reports = {}
        for stem in ("fig11-wedge-to-column", "fig12-wedge-to-column-repulsion"):
            mission = load_mission(shipped(f"{stem}.yaml"))
            fly_variant(mission, "adrc", TUNED_GAINS["adrc"], CONDITIONS["still"], logs / stem)
            reports[stem] = plot_log(logs / stem, logs / f"{stem}-figures")
            _copy_figures(reports[stem].files, figures, f"{stem.split('-')[0]}-")
        tuning_text = _tuning_section(jobs)
        extra = _extra_measurements()
    bench_text, bench_s = _bench(quick_bench, docs / "bench.json")
    checks = check_claim(results)
    text = _results_markdown(
        results, checks, reports, bench_text, tuning_text, compare_s, bench_s, quick_bench, extra
    )
    path = docs / "results.md"
    from swarmctl.study.fidelity import RESULTS_BEGIN, RESULTS_END

    # The section of real PX4 flights comes from `python -m swarmctl.study.fidelity`: keep it.
    old = path.read_text() if path.exists() else ""
    if RESULTS_BEGIN in old and RESULTS_END in old:
        kept = RESULTS_BEGIN + old.split(RESULTS_BEGIN, 1)[1].split(RESULTS_END, 1)[0] + RESULTS_END
        text = text.rstrip("\n") + "\n\n" + kept + "\n"
    path.write_text(text)
    shutil.rmtree(logs, ignore_errors=True)
    return path


def _extra_measurements() -> dict[str, Any]:
    """Flights the discussion quotes: wind3 at the default limit; PID without back-calculation."""
    fig09 = load_mission(shipped(DEFAULT_MISSIONS[0]))
    fig12 = load_mission(shipped(DEFAULT_MISSIONS[2]))
    wind3_default = replace(CONDITIONS["wind3"], name="wind3-limit3", u_max_xy=None)
    limited = [fly_variant(fig09, kind, TUNED_GAINS[kind], wind3_default) for kind in CONTROLLER_KINDS]
    pid = TUNED_GAINS["pid"]
    assert isinstance(pid, PidParams)
    slow_tracking = replace(pid, tracking_time_s=100.0)
    pid_no_backcalc = fly_variant(fig12, "pid", slow_tracking, CONDITIONS["still"])
    return {"wind3_limit3": limited, "pid_no_backcalc": pid_no_backcalc}


def _copy_figures(files: Sequence[Path], target: Path, prefix: str) -> None:
    import shutil

    for f in files:
        shutil.copyfile(f, target / f"{prefix}{f.name}")


def _tuning_section(jobs: int) -> str:
    chosen, rows, adrc_settle = tune(TUNE_MISSIONS, jobs=jobs)
    agree = all(chosen[k] == TUNED_GAINS[k] for k in chosen)
    verdict = (
        "The search chose the gains the comparison flies "
        "(`TUNED_GAINS` in `swarmctl/study/compare/flights.py`)."
        if agree
        else "NOTE: the search now chooses other gains than `TUNED_GAINS` in `swarmctl/study/compare/flights.py`, "
        "which the comparison above flew; update them:\n\n" + format_gains(chosen)
    )
    missions = ", ".join(Path(m).stem for m in TUNE_MISSIONS)
    return (
        f"Still-air flights of {missions} (no repulsion encounter), settling time and overshoot the largest over "
        f"both. Admissible: settling within +-{100 * TUNE_TOLERANCE:.0f} % of ADRC's and overshoot at most "
        f"{TUNE_OVERSHOOT_MAX_M:g} m (the settle tolerance); chosen: the strongest disturbance rejection among "
        f"them (largest kp for P; largest ki, then kp, for PID). {verdict}\n\n{format_tuning(rows, adrc_settle)}"
    )


def _bench(quick: bool, json_path: Path) -> tuple[str, float]:
    from swarmctl.study import bench

    buffer = io.StringIO()
    started = time.perf_counter()
    with contextlib.redirect_stdout(buffer):
        bench.main(json_path=str(json_path), quick=quick)
    return buffer.getvalue().rstrip(), time.perf_counter() - started


def _results_markdown(
    results: Sequence[FlightMetrics],
    checks: Sequence[ClaimCheck],
    reports: dict[str, Any],
    bench_text: str,
    tuning_text: str,
    compare_s: float,
    bench_s: float,
    quick_bench: bool,
    extra: dict[str, Any],
) -> str:
    return (
        _comparison_markdown(results, checks, tuning_text, compare_s, bench_s, extra)
        + _paper_figures_markdown(reports)
        + _bench_markdown(bench_text, quick_bench)
    )


def _comparison_markdown(
    results: Sequence[FlightMetrics],
    checks: Sequence[ClaimCheck],
    tuning_text: str,
    compare_s: float,
    bench_s: float,
    extra: dict[str, Any],
) -> str:
    """The page's head and its comparison of ADRC, P and PID, tuning included."""
    claim = "\n".join(f"- {c.text()}" for c in checks)
    reading = _reading(results, extra)
    return f"""# Results

Regenerate everything on this page (tables and figures) with one command from the repository root:

```
python -m swarmctl.study.compare --results docs/
```

(`--quick-bench` runs `swarmctl bench --quick` instead of the full benchmark). Machine: {machine_text()}.
The comparison flew {len(results)} flights in {compare_s:.0f} s of wall time; the benchmark took {bench_s:.0f} s.

## ADRC against P and PID

The same missions, flown on the mock backend (PX4-like point-mass vehicles, fleet loop at 20 Hz, repulsion as in
the mission) at `--speed max`, with each mission's own seed. Conditions:

{format_conditions()}

Gains:

{format_gains()}

{format_table(results)}

Metrics are computed from the vehicles' true positions in each formation window (from the `formation` step to
the next step that changes the target): *RMS error after settling* over the last {STEADY_S:g} s of each window;
*settling time* from the formation step until the largest slot error stays within the mission's settle
tolerance (0.3 m); *overshoot* the farthest a vehicle went past its slot along its approach direction; *min
separation* and *collisions* as the flight summary reports them. See `swarmctl/study/compare/`.

![comparison, fig09](figures/compare-fig09-row-keeping.png)

![comparison, fig12](figures/compare-fig12-wedge-to-column-repulsion.png)

### The claim under a constant 1 m/s wind

The issue asks: ADRC's steady formation error at least 3x smaller than P's, and ADRC settling no slower than
PID.

{claim}

{_claim_discussion(results, checks)}

### Reading the table

{reading}

The ESO's disturbance estimate of every vehicle against the injected wind (fig09, 1 m/s east, ADRC), and the
response of one vehicle:

![disturbance estimate](figures/fig09-wind1-adrc-disturbance.png)

![fig09 in wind, one vehicle](figures/fig09-wind1-adrc-vehicle-uav1.png)

### Tuning P and PID

{tuning_text}

"""


def _paper_figures_markdown(reports: dict[str, Any]) -> str:
    """The paper's wedge -> column pair, with and without repulsion."""
    fig11, fig12 = reports["fig11-wedge-to-column"], reports["fig12-wedge-to-column-repulsion"]
    return f"""## The paper's wedge -> column pair (Figs. 11 and 12)

Without repulsion two vehicles meet ({len(fig11.collisions)} collision marked:
{_markers_text(fig11.collisions)});
with repulsion none do ({len(fig12.collisions)} marked).

![fig11 trajectories](figures/fig11-trajectories.png)

![fig12 trajectories](figures/fig12-trajectories.png)

Formation error and minimum separation of both flights, with the mission steps shaded:

![fig11 formation](figures/fig11-formation.png)

![fig12 formation](figures/fig12-formation.png)

A Fig. 7-like view: position, desired position and velocity command of uav1 during the fig11 flight:

![fig11 uav1](figures/fig11-vehicle-uav1.png)

"""


def _bench_markdown(bench_text: str, quick_bench: bool) -> str:
    """The benchmark's output and how to read its real-time figures."""
    return f"""## Benchmark

`swarmctl bench{" --quick" if quick_bench else ""}` on the machine above (figures also in `docs/bench.json`):

```
{bench_text}
```

The real-time loop figures (period p99, overruns) depend on what else runs on the machine: on a shared 2-core
machine the event loop is sometimes scheduled late by tens of milliseconds, while the control tick's own compute
time stays in the low milliseconds (the `compute p99` column). Over MAVSDK the simulator runs in its own process
on the same two cores, and MAVSDK's own threads hand every message to the event loop, so the loop there shares
the CPU with both.
"""


def _markers_text(markers: Sequence[Any]) -> str:
    return (
        ", ".join(f"{'-'.join(m.vehicles)} at {m.distance_m:.2f} m, t = {m.t_s:.1f} s" for m in markers)
        or "none"
    )


def _claim_discussion(results: Sequence[FlightMetrics], checks: Sequence[ClaimCheck]) -> str:
    if not checks:
        return ""
    if all(c.holds for c in checks):
        return "The measurement agrees with the claim on every mission compared."
    failed = ", ".join(c.mission for c in checks if not c.holds)
    return f"The claim does NOT hold on: {failed}. The table is the measurement; see *Reading the table*."


def _pick(results: Sequence[FlightMetrics], mission: str, condition: str, controller: str) -> FlightMetrics:
    return next(
        r for r in results if r.mission == mission and r.condition == condition and r.controller == controller
    )


def _reading(results: Sequence[FlightMetrics], extra: dict[str, Any]) -> str:
    """What the numbers mean; every figure quoted is read from this run."""
    m09, m12 = "fig09-row-keeping", "fig12-wedge-to-column-repulsion"
    p, pid, adrc = TUNED_GAINS["p"], TUNED_GAINS["pid"], TUNED_GAINS["adrc"]
    assert isinstance(p, PParams) and isinstance(pid, PidParams) and isinstance(adrc, AdrcParams)
    kp = p.kp
    assert not isinstance(kp, tuple)  # the text is written for one gain shared by the axes

    def rms(m: str, c: str, k: str) -> str:
        return _number(_pick(results, m, c, k).rms_error_m, 3)

    def settle(m: str, c: str, k: str) -> str:
        return _number(_pick(results, m, c, k).settle_s, 2)

    limited = ", ".join(f"{r.controller} {_number(r.rms_error_m, 2)} m" for r in extra["wind3_limit3"])
    no_backcalc = extra["pid_no_backcalc"]
    gust_sep = min(r.min_separation_m for r in results if r.condition == "gusts")
    return f"""\
- **Constant wind.** A P controller cannot remove a constant drift d: it settles where kp times the error cancels
  it, at d/kp = {1 / kp:.3f} m for 1 m/s (measured: {rms(m09, "wind1", "p")} m on fig09) and {3 / kp:.3f} m for
  3 m/s ({rms(m09, "wind3", "p")} m), so it never enters the 0.3 m tolerance. ADRC's observer estimates the wind
  (see the disturbance figure: the estimate settles on the injected 1 m/s) and cancels it
  ({rms(m09, "wind1", "adrc")} m). PID's integral removes it too, but at ki = {pid.ki:g} it takes
  longer: fig09 in 1 m/s settles in {settle(m09, "wind1", "pid")} s against ADRC's
  {settle(m09, "wind1", "adrc")} s.
- **3 m/s needs command authority.** With the default limit of 3 m/s the command that holds a vehicle against a
  3 m/s drift is the whole limit, and nothing is left to correct an error: measured on fig09 at the default
  limit, the steady RMS error is {limited}: none of the three holds the formation. The `wind3` rows therefore
  raise every controller's horizontal limit to 5 m/s.
- **Gusts.** 0.5 m/s gusts move the vehicles by more than the 0.3 m tolerance whatever the controller, so
  "never" settled is expected; ADRC keeps the smaller RMS error (fig09: {rms(m09, "gusts", "adrc")} m against P
  {rms(m09, "gusts", "p")} m and PID {rms(m09, "gusts", "pid")} m). The smallest separation in gusts was
  {gust_sep:.2f} m, close to the 1 m collision distance: gusts are what the repulsion is for.
- **Noise.** With 5 cm position noise ADRC's error is the larger one (fig09: {rms(m09, "noise", "adrc")} m
  against P {rms(m09, "noise", "p")} m): an observer of bandwidth w0 = {adrc.w0:g} rad/s passes
  more measurement noise into the command than a proportional gain of {kp:g} 1/s. That is the price of its fast
  disturbance rejection; a lower w0 trades one for the other.
- **PID and the repulsion (fig12).** The crossing vehicles hold each other off their slots for seconds; the PID
  integral accumulates that error, and its back-calculation anti-windup (which bleeds the integral towards the
  command actually applied, repulsion included) adds to it, so the integral unwinds slowly afterwards: still-air
  settling {settle(m12, "still", "pid")} s against ADRC's {settle(m12, "still", "adrc")} s. With the
  back-calculation practically off (tracking time 100 s) PID settles in {_number(no_backcalc.settle_s, 2)} s:
  both effects count. ADRC's observer is fed the applied command, so it does not read the repulsion as a
  disturbance and has no integral of the error to unwind.
- **What the wind is here.** The simulated vehicles take wind as a drift velocity that their own velocity loop
  does not reject (`swarmctl/control/dynamics.py`): exactly the total disturbance f(t) of the paper's eq. 3. A
  real PX4 velocity controller has integral action of its own and rejects part of a steady wind before our
  position controller sees it, so on hardware P's offset would be smaller than d/kp; the ranking should hold,
  the factor may not.
- **Overshoot in fig12** (about 1 m for every controller) is the repulsion pushing vehicles past their slots
  while they cross, not the controllers: in fig10 (no encounter) ADRC's overshoot is
  {_number(_pick(results, "fig10-triangle-to-wedge", "still", "adrc").overshoot_m, 3)} m.
"""

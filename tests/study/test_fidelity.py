"""The PX4 model against PX4's own recorded answer to velocity steps (real PX4 SITL, in ../shared)."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from swarmctl.control.dynamics import DynamicsParams
from swarmctl.errors import ConfigError
from swarmctl.study import fidelity
from swarmctl.study.fidelity import DEFAULT_RECORDING, load_recording, main, phase_errors

needs_recording = pytest.mark.skipif(
    not DEFAULT_RECORDING.exists(),
    reason=f"PX4's recorded step response is not beside the project ({DEFAULT_RECORDING})",
)


@needs_recording
def test_model_replays_px4s_velocity_within_a_tenth_of_a_metre_per_second() -> None:
    rows = {name: (v, p) for name, v, p in phase_errors(load_recording(DEFAULT_RECORDING), DynamicsParams())}
    assert rows["all"][0] < 0.1
    for step in ("n+1", "n+3", "n-3", "e+2", "up1", "down1", "chirp"):
        assert rows[step][0] < 0.12, step


@needs_recording
def test_the_old_first_order_lag_would_not_pass() -> None:
    # Without PX4's integral and with no drag the model is a quick lag that reaches every setpoint: the test
    # above must be able to fail.
    lag_like = DynamicsParams(vel_i_xy=0.0, vel_d_xy=0.0, drag_xy=0.0, attitude_tau_s=0.05, setpoint_delay_s=0.0)
    rows = {name: v for name, v, _ in phase_errors(load_recording(DEFAULT_RECORDING), lag_like)}
    assert rows["all"] > 0.1


def test_a_file_that_is_not_a_recording_is_one_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,msg\n1,LPN\n")
    with pytest.raises(ConfigError, match="not a velocity-step recording"):
        load_recording(bad)
    assert main([str(tmp_path / "missing.csv")]) == 2
    assert "cannot read the recording" in capsys.readouterr().err


def test_kept_flights_make_the_side_by_side_table_and_the_results_section(tmp_path: Path) -> None:
    import json

    from swarmctl.study.fidelity import RESULTS_BEGIN, load_saved, results_section, write_results_section

    def summary(settle: list[float | None], overshoot: float) -> dict[str, object]:
        steps = [{"kind": "formation", "settle_time_s": s, "overshoot_m": overshoot, "rms_error_m": 0.05} for s in settle]
        return {"outcome": "completed", "steps": [{"kind": "takeoff"}, *steps], "min_separation_m": 1.5, "collisions": 0}

    for backend, k, settle in (("px4", 0, [2.0, 4.0]), ("px4", 1, [3.0, None]), ("sim", 0, [1.5, 2.0])):
        folder = tmp_path / "kept" / f"{backend}-{k}"
        folder.mkdir(parents=True)
        (folder / f"tour-{backend}.json").write_text(json.dumps(summary(settle, 0.2)))
    results = load_saved([tmp_path / "kept"])
    assert [f.backend for f in results["tour"]] == ["sim", "px4", "px4"]  # mock, sim, then real PX4
    section = results_section(results, [("all", 0.066, 0.5)])
    row = next(line for line in section.splitlines() if line.startswith("| tour | sim"))
    # settle ratio of the medians: 1.5 / 2.5; the second step never settled in one PX4 flight: no ratio
    assert "| 0.60, - |" in row
    assert "never" in next(line for line in section.splitlines() if line.startswith("| tour | px4"))
    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "results.md").write_text("# Results\n\nkept text\n")
    write_results_section(docs, section)
    write_results_section(docs, section)  # replaced, not appended twice
    text = (docs / "results.md").read_text()
    assert text.count(RESULTS_BEGIN) == 1 and "kept text" in text


def test_real_px4s_agreement_with_itself_is_the_share_of_draws_of_two_sets_of_five_within_25_percent() -> None:
    from swarmctl.study.fidelity import FlightFigures, format_agreement, median_agreement

    steady = [(0.1, 2.0)] * 12  # every flight alike: every draw agrees
    assert median_agreement(steady) == [1.0, 1.0]
    # half the flights at 0.1, half at 0.3: two sets of five agree only when both medians land on one side
    split = [(0.1,)] * 6 + [(0.3,)] * 6
    share = median_agreement(split)[0]
    assert share is not None and 0.2 < share < 0.8
    assert median_agreement(split) == median_agreement(split)  # seeded: the same figure every time
    assert median_agreement([(0.1,)] * 9) == [None]  # fewer than two sets of five
    # a step that never settled counts as the longest: two sets that both never settled agree, and a set
    # whose median settled does not agree with one whose median never did
    assert median_agreement([(None,)] * 12) == [1.0]
    half = median_agreement([(None,)] * 6 + [(2.0,)] * 6)[0]
    assert half is not None and 0.2 < half < 0.8
    assert median_agreement([(0.0,)] * 12) == [None]
    flights = [FlightFigures("px4", "completed", (2.0,), (0.1,), (0.05,), 1.5, 0)] * 10
    flights += [FlightFigures("px4", "aborted", (), (), (), None, 0)]
    flights += [FlightFigures("sim", "completed", (2.0,), (0.1,), (0.05,), 1.5, 0)] * 4
    table = format_agreement({"fig09": flights, "fig10": flights[:9]}, markdown=True)
    assert "| fig09 | px4 against px4 | 10 | 100 % | 100 % |" in table  # the aborted flight is not counted
    assert "sim against" not in table  # four simulator flights: not a set of five
    assert "fig10" not in table  # nine flights: not enough
    assert format_agreement({"fig10": flights[:9]}) == "(no mission has ten completed real-PX4 flights among these)"


def test_a_step_settled_within_a_tick_has_no_settle_ratio() -> None:
    # A formation already in place "settles" 0.00-0.05 s after its step begins at 20 Hz: where between two ticks
    # the step began, not how the vehicles fly. Its ratio would be noise, so it is not shown.
    from swarmctl.study.fidelity import FlightFigures, format_agreement, format_comparison

    summary = {"outcome": "completed", "loop": {"rate_hz": 20.0}, "min_separation_m": 2.0, "collisions": 0,
               "steps": [{"kind": "formation", "settle_time_s": 2.0, "overshoot_m": 0.1, "rms_error_m": 0.05},
                         {"kind": "formation", "settle_time_s": 0.04, "overshoot_m": 0.0, "rms_error_m": 0.05}]}
    real = FlightFigures.from_summary("px4", summary)
    assert real.period_s == 0.05
    model = FlightFigures("sim", "completed", (2.2, 0.01), (0.1, 0.0), (0.05, 0.05), 2.0, 0, 0.05)
    results = {"tour": [model] * 5 + [real] * 10}
    row = next(line for line in format_comparison(results, markdown=True).splitlines() if line.startswith("| tour | sim"))
    assert row.endswith("| 1.10, - | 1.00, - |")
    table = format_agreement(results, markdown=True)
    assert "| tour | px4 against px4 | 10 | 100 %, - | 100 %, - |" in table
    assert "| tour | sim against px4 | 5 / 10 | 100 %, - | 100 %, - |" in table


def test_a_models_agreement_with_real_px4_is_the_share_of_draws_of_five_of_each_within_25_percent() -> None:
    from swarmctl.study.fidelity import FlightFigures, format_agreement, median_agreement

    real = [(0.1,)] * 5 + [(0.12,)] * 5
    assert median_agreement([(0.11,)] * 5, real) == [1.0]  # five flights of a model are enough against PX4
    assert median_agreement([(0.2,)] * 5, real) == [0.0]  # twice PX4's overshoot: no draw agrees
    assert median_agreement([(0.11,)] * 4, real) == [None]
    assert median_agreement([(0.1,)] * 5, [(0.0,)] * 10) == [None]  # no ratio to a zero median
    assert median_agreement([(None,)] * 5, [(2.0,)] * 10) == [0.0]  # a model that never settles where PX4 does
    assert median_agreement([(2.0,)] * 5, [(None,)] * 10) == [0.0]  # and the other way round
    # the floor is the ratio column's: judged on the median of all the reference's flights, not draw by draw
    straddling = [(0.04,)] * 6 + [(0.06,)] * 4  # median 0.04: within one 0.05 s tick
    assert median_agreement([(0.05,)] * 5, straddling, floor=0.05) == [None]
    # a model that scatters like PX4 but about another median agrees less often than PX4 with itself
    rng = np.random.default_rng(1)
    px4 = [(float(v),) for v in rng.normal(1.0, 0.15, 10)]
    shifted = [(float(v),) for v in rng.normal(1.3, 0.15, 10)]
    own, cross = median_agreement(px4)[0], median_agreement(shifted, px4)[0]
    assert own is not None and cross is not None and cross < own
    flights = [FlightFigures("px4", "completed", (2.0,), (0.1,), (0.05,), 1.5, 0)] * 10
    flights += [FlightFigures("sim", "completed", (2.0,), (0.2,), (0.05,), 1.5, 0)] * 5
    flights += [FlightFigures("mock", "aborted", (), (), (), None, 0)] * 5
    table = format_agreement({"fig09": flights}, markdown=True)
    assert "| fig09 | sim against px4 | 5 / 10 | 0 % | 100 % |" in table
    assert "mock" not in table  # no completed mock flight
    assert "sim against sim" not in table  # five simulator flights: not two sets of five
    scattered = [FlightFigures("sim", "completed", (2.0,), (v,), (0.05,), 1.5, 0) for v in [0.1] * 6 + [0.3] * 6]
    row = next(line for line in format_agreement({"fig09": flights[:10] + scattered}, markdown=True).splitlines()
               if "sim against sim" in line)
    share = float(row.split(" | ")[3].rstrip(" %"))
    assert row.startswith("| fig09 | sim against sim | 12 |") and 0 < share < 100 and row.endswith("| 100 % |")


def test_each_flight_of_a_series_is_a_fresh_draw_of_the_mocks_and_simulators_randomness(tmp_path: Path) -> None:
    # Real PX4's estimator drift differs from flight to flight; the mock's and the simulator's are seeded, so a
    # series that kept the seed would fly the same flight five times and its median would be one sample.
    import yaml

    from swarmctl.mission import parse_mission
    from swarmctl.study.fidelity import ORIGIN, _mission_copy

    seeds = []
    for k in range(3):
        folder = tmp_path / str(k)
        folder.mkdir()
        path, doc = _mission_copy("tour", folder, 0.2, k)
        copy = yaml.safe_load(path.read_text())
        seeds.append(copy["seed"])
        assert copy["noise"]["estimator_drift_mps"] == 0.2
        assert copy["origin"] == {"lat": ORIGIN[0], "lon": ORIGIN[1], "alt": ORIGIN[2]}
        parse_mission(path.read_text(), source=str(path))  # still a valid mission
    assert seeds == [doc["seed"], doc["seed"] + 1, doc["seed"] + 2]


def test_a_second_series_numbers_its_flights_on_so_it_draws_fresh_randomness(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    flown: list[tuple[str, int]] = []

    def fake_flight(backend: str, name: str, directory: Path, drift: float, px4_dir: object,
                    flight: int, model: object) -> fidelity.FlightFigures:
        flown.append((directory.name, flight))
        return fidelity.FlightFigures(backend, "completed", (1.0,), (0.1,), (0.05,), 2.0, 0)

    monkeypatch.setattr(fidelity, "fly_backend", fake_flight)
    assert main(["--missions", "tour", "--backends", "mock", "--flights", "2", "--first", "5",
                 "--out", str(tmp_path)]) == 0
    assert flown == [("mock-5", 5), ("mock-6", 6)]  # kept beside a first series' mock-0 ... mock-4
    assert "tour on mock (2/2): completed" in capsys.readouterr().err
    assert main(["--missions", "tour", "--backends", "mock", "--first", "-1"]) == 2
    assert capsys.readouterr().err == "swarmctl fidelity: --first must be 0 to 1000, got -1\n"


def test_the_simulator_flies_the_model_fields_it_is_given(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # What --fit fits, --model flies: the fields reach `swarmctl sim` as its own --model arguments.
    from swarmctl.study import sim_process

    started: list[list[str]] = []

    class Started(Exception):
        pass

    def fake_sim(n: int, args: list[str], env: object) -> None:
        started.append(args)
        raise Started

    monkeypatch.setattr(sim_process, "SimProcess", fake_sim)
    with pytest.raises(Started):
        fidelity.fly_backend("sim", "fig09-row-keeping", tmp_path, 0.2, None, 0, {"drag_xy": 1.25, "setpoint_delay_s": 0.08})
    args = started[0]
    assert [args[i + 1] for i, a in enumerate(args) if a == "--model"] == ["drag_xy=1.25", "setpoint_delay_s=0.08"]
    with pytest.raises(ConfigError, match="leave mock out of --backends"):  # the mock flies the shipped model
        fidelity.fly_backend("mock", "fig09-row-keeping", tmp_path, 0.2, None, 0, {"drag_xy": 1.25})


@needs_recording
def test_the_replay_flies_the_model_fields_it_is_given(capsys: pytest.CaptureFixture[str]) -> None:
    def overall() -> float:
        line = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("all "))
        return float(line.split()[1])

    assert main([]) == 0
    fitted = overall()
    assert main(["--model", "attitude_tau_s=0.5", "--model", "setpoint_delay_s=0.2"]) == 0
    assert overall() > fitted + 0.02  # a slower, later airframe answers PX4's recording worse


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--model", "drag_xy"], "--model 'drag_xy': expected NAME=VALUE with a finite number"),
        (["--model", "vel_p_xy=2"], ("--model: unknown model field 'vel_p_xy' (allowed: drag_xy, drag_z, "
                                    "attitude_tau_s, thrust_tau_s, setpoint_delay_s)")),
        (["--model", "drag_z=-1"], "--model: drag_z must be a finite number >= 0, got -1.0"),
        (["--missions", "tour", "--model", "drag_xy=1"],
         "--model: only the replay and swarmctl sim fly it; leave mock out of --backends"),
    ],
)
def test_a_bad_model_field_is_one_line_before_any_flight(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    assert capsys.readouterr().err == f"swarmctl fidelity: {message}\n"


def test_a_results_folder_that_is_not_there_is_one_line_before_any_flight(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["--missions", "tour", "--backends", "mock", "--results", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert err == f"swarmctl fidelity: --results {tmp_path / 'missing'}: not a directory (give the folder of results.md, e.g. docs/)\n"


def test_the_fidelity_study_flies_every_shipped_mission_by_default() -> None:
    # `--missions` without names regenerates the whole table: every mission file the project ships.
    from swarmctl.study.fidelity import PROJECT, SHIPPED

    assert sorted(SHIPPED) == sorted(p.stem for p in (PROJECT / "missions").glob("*.yaml"))


def test_what_a_flight_logged_is_kept_beside_its_log(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # A flight that fails says why on stderr (a warning, MAVSDK's lines): the study keeps it, not only the summary.
    out = tmp_path / "tour-sim.json"

    def run(cmd: list[str], **_: object) -> subprocess.CompletedProcess[str]:
        out.write_text(json.dumps({"outcome": "aborted"}))
        return subprocess.CompletedProcess(cmd, 3, "", "uav3: link watcher failed\n")

    monkeypatch.setattr(fidelity.subprocess, "run", run)
    assert fidelity._fly(tmp_path / "tour.yaml", out, []) == {"outcome": "aborted"}
    assert (tmp_path / "tour-sim" / "stderr.txt").read_text() == "uav3: link watcher failed\n"


@needs_recording
def test_the_chirp_shows_where_the_model_answers_px4_otherwise() -> None:
    from swarmctl.study.fidelity import chirp_response

    recording = load_recording(DEFAULT_RECORDING)
    rows = chirp_response(recording, DynamicsParams())
    assert rows[0][0] < 0.3 and rows[-1][0] > 1.2  # the sweep, 0.1 -> 1.5 Hz, less its first and last 2 s
    for _f, px4_gain, model_gain, px4_lag, model_lag in rows:
        assert abs(model_gain - px4_gain) < 0.08 and abs(model_lag - px4_lag) < 25.0
    # A model with twice the attitude lag falls short of PX4's gain in the upper half of the sweep.
    slow = chirp_response(recording, DynamicsParams(attitude_tau_s=0.34))
    assert max(px4_gain - gain for f, px4_gain, gain, _l, _m in slow if f > 0.5) > 0.1


def _write_ticks(log: Path, t, y, z=None, vz=None, command=None, velocity=None) -> None:
    """A flight log's ticks.csv (every column the logger writes) of one vehicle, uav1, at times ``t``: east
    position ``y``, down ``z`` (-5 m), down velocity ``vz``, north and east command ``command`` (0) and north and
    east velocity ``velocity`` (0)."""
    import numpy as np

    from swarmctl.report.log import TICK_COLUMNS

    zero = np.zeros(len(t))
    z = zero - 5.0 if z is None else z
    vz = zero if vz is None else vz
    command = zero if command is None else command
    v = zero if velocity is None else velocity
    rows = [f"{t[i]:.2f},uav1,1,0,{y[i]:.4f},{z[i]:.3f},{v[i]:.4f},{v[i]:.4f},{vz[i]:.2f},0,0,-5,"
            f"{command[i]:.4f},{command[i]:.4f},0,0,0,0,0,0,0" for i in range(len(t))]
    (log / "ticks.csv").write_text(",".join(TICK_COLUMNS) + "\n" + "\n".join(rows) + "\n")


def test_kept_flights_with_their_ticks_give_each_backends_estimator_drift(tmp_path: Path) -> None:
    import numpy as np

    from swarmctl.study.fidelity import format_drift, kept_logs, results_section, saved_drift

    rng = np.random.default_rng(3)
    for k in range(3):
        folder = tmp_path / "kept" / f"px4-{k}"
        log = folder / "tour-px4"
        log.mkdir(parents=True)
        (folder / "tour-px4.json").write_text(json.dumps({"outcome": "completed", "steps": [], "collisions": 0}))
        t = np.arange(0, 40, 0.05)
        east_drift = np.cumsum(rng.standard_normal(len(t))) * 0.3 * np.sqrt(0.05)  # a wandering east velocity
        east_drift *= 0.3 / max(east_drift.std(), 1e-9)
        z = -np.clip(t, 0, 5)  # climbs to 5 m in 5 s
        y = np.cumsum(east_drift) * 0.05
        _write_ticks(log, t, y, z, vz=np.where(t < 5, -1.0, 0.0))
    drifts = saved_drift(kept_logs([tmp_path / "kept"]))
    assert list(drifts) == ["px4"] and drifts["px4"].samples == 3
    north, east, down = drifts["px4"].std_mps
    assert east > 0.15 and north < 0.01 and down < 0.01
    assert "px4" in format_drift(drifts)
    section = results_section(fidelity.load_saved([tmp_path / "kept"]), [("all", 0.066, 0.5)], None, drifts)
    assert "| px4 | 3 |" in section and "estimator drift" in section


def _kept_flight(
    kept: Path, backend: str, name: str, steps: list[dict[str, object]], flight: int = 0, rate_hz: float | None = None
) -> Path:
    """The summary of one kept flight (``steps`` as the summary has them; flown at ``rate_hz`` if given) and the
    empty folder for its log."""
    folder = kept / f"{backend}-{flight}"
    log = folder / f"{name}-{backend}"
    log.mkdir(parents=True)
    summary: dict[str, object] = {"outcome": "completed", "steps": steps}
    if rate_hz is not None:
        summary["loop"] = {"rate_hz": rate_hz}
    (folder / f"{name}-{backend}.json").write_text(json.dumps(summary))
    return log


def test_the_command_power_where_real_px4_rings_is_measured_over_settled_holds_only(tmp_path: Path) -> None:
    import numpy as np

    from swarmctl.study.fidelity import format_drift, kept_logs, saved_ringing

    steps: list[dict[str, object]] = [
        {"name": "2:row formation", "kind": "formation", "t_start_s": 0.0, "settle_time_s": 3.0},
        {"name": "3:hold until settled (timeout 30 s)", "kind": "hold", "t_start_s": 0.0, "settle_time_s": 0.0},
        {"name": "4:hold 20 s", "kind": "hold", "t_start_s": 5.0, "settle_time_s": 0.01},
        {"name": "5:land", "kind": "land", "t_start_s": 25.0, "settle_time_s": None},
    ]
    for backend, hz in (("px4", 0.85), ("sim", 0.2)):
        log = _kept_flight(tmp_path / "kept", backend, "tour", steps)
        t = np.arange(0, 30, 0.05)
        # Before the hold the command is a large slow swing, which the measure must leave out.
        command = np.where(t < 5.0, 3.0 * np.sin(2 * np.pi * 0.1 * t), np.sin(2 * np.pi * hz * t))
        _write_ticks(log, t, np.zeros(len(t)), command=command)
    ringing = saved_ringing(kept_logs([tmp_path / "kept"]))
    assert ringing["px4"][0] > 0.9 and ringing["sim"][0] < 0.1
    assert ringing["px4"][1] == 1  # one hold, one vehicle: the hold until settled began unsettled
    assert "%" not in format_drift({}, ringing)  # no drift measured: nothing to show


def test_the_loops_plant_is_measured_against_its_own_commands_in_settled_holds_only(tmp_path: Path) -> None:
    import numpy as np
    from scipy.signal import lfilter

    from swarmctl.study.fidelity import format_loop_response, kept_logs, results_section, saved_loop_response

    rng = np.random.default_rng(5)
    steps: list[dict[str, object]] = [
        {"name": "2:row formation", "kind": "formation", "t_start_s": 0.0, "settle_time_s": 3.0},
        {"name": "3:hold 40 s", "kind": "hold", "t_start_s": 10.0, "settle_time_s": 0.0},
        {"name": "4:land", "kind": "land", "t_start_s": 50.0, "settle_time_s": None},
    ]
    for backend, gain in (("px4", 0.5), ("sim", 0.25)):
        log = _kept_flight(tmp_path / "kept", backend, "fig09", steps)
        t = np.arange(0, 55, 0.05)
        command = lfilter([1.0], [1.0, -0.7], 0.1 * rng.standard_normal(len(t)))
        # one sample late while holding; outside the hold the velocity answers something else altogether
        velocity = np.where((t >= 10) & (t < 50), gain * np.roll(command, 1), rng.standard_normal(len(t)))
        _write_ticks(log, t, np.zeros(len(t)), command=command, velocity=velocity)
    loop = saved_loop_response(kept_logs([tmp_path / "kept"]))
    assert list(loop) == ["px4", "sim"]  # real PX4 first: the others are set against it
    band = (loop["px4"].frequency_hz >= 0.3) & (loop["px4"].frequency_hz <= 1.6)
    for backend, gain in (("px4", 0.5), ("sim", 0.25)):
        assert loop[backend].gain[band] == pytest.approx(gain, rel=0.03)
        assert loop[backend].lag_deg[band] == pytest.approx(360 * 0.05 * loop[backend].frequency_hz[band], abs=2.0)
    table = format_loop_response(loop)
    assert "(0.50)" in table and "px4's coherence" in table  # the simulator's gain is half of PX4's
    section = results_section(fidelity.load_saved([tmp_path / "kept"]), [("all", 0.066, 0.5)], None, {}, None, loop)
    assert "as the controller sees it" in section and "| 0.31 | 0.50 / " in section and "(0.50) |" in section


def test_the_hold_measures_read_each_flights_own_loop_rate(tmp_path: Path) -> None:
    import numpy as np
    from scipy.signal import lfilter

    from swarmctl.study.fidelity import kept_logs, saved_loop_response, saved_ringing

    rng = np.random.default_rng(7)
    steps: list[dict[str, object]] = [
        {"name": "2:row formation", "kind": "formation", "t_start_s": 0.0, "settle_time_s": 3.0},
        {"name": "3:hold 40 s", "kind": "hold", "t_start_s": 5.0, "settle_time_s": 0.0},
        {"name": "4:land", "kind": "land", "t_start_s": 45.0, "settle_time_s": None},
    ]
    # Real PX4 flown once at 20 Hz and once at 50 Hz: the same plant (half the gain, 0.1 s late) both times.
    for flight, hz in enumerate((20.0, 50.0)):
        log = _kept_flight(tmp_path / "kept", "px4", "fig09", steps, flight, rate_hz=hz)
        t = np.arange(0, 48, 1 / hz)
        command = lfilter([1.0], [1.0, -(0.7 ** (20 / hz))], 0.1 * rng.standard_normal(len(t)))
        _write_ticks(log, t, np.zeros(len(t)), command=command, velocity=0.5 * np.roll(command, round(0.1 * hz)))
    # The simulator at 50 Hz, its command ringing at 0.85 Hz: inside the band only at its own rate.
    log = _kept_flight(tmp_path / "kept", "sim", "fig09", steps, rate_hz=50.0)
    t = np.arange(0, 48, 0.02)
    _write_ticks(log, t, np.zeros(len(t)), command=np.sin(2 * np.pi * 0.85 * t))
    kept = kept_logs([tmp_path / "kept"])
    assert sorted(k.rate_hz for k in kept) == [20.0, 50.0, 50.0]
    ringing = saved_ringing(kept)
    assert ringing["sim"][0] > 0.9  # read as 20 Hz samples it would lie at 0.34 Hz, outside the band
    px4 = saved_loop_response(kept)["px4"]
    band = (px4.frequency_hz >= 0.3) & (px4.frequency_hz <= 1.6)
    assert px4.gain[band] == pytest.approx(0.5, rel=0.05)
    assert px4.lag_deg[band] == pytest.approx(360 * 0.1 * px4.frequency_hz[band], abs=3.0)


def test_the_mocks_flights_in_wind_are_left_out_of_its_drift(tmp_path: Path) -> None:
    import numpy as np

    from swarmctl.study.fidelity import kept_logs, saved_drift

    for k, wind in enumerate(([0.0, 1.0, 0.0], [0.0, 0.0, 0.0])):
        folder = tmp_path / "kept" / f"mock-{k}"
        log = folder / "tour-mock"
        log.mkdir(parents=True)
        (folder / "tour-mock.json").write_text(json.dumps({"outcome": "completed", "steps": [],
                                                           "wind": {"mean": wind, "gust_std": 0.0}}))
        t = np.arange(0, 40, 0.05)
        y = t * wind[1]  # blown east at the wind's speed, telemetry's velocity showing none of it
        _write_ticks(log, t, y)
    drift = saved_drift(kept_logs([tmp_path / "kept"]))["mock"]
    assert drift.samples == 1 and max(drift.std_mps) < 0.01


@needs_recording
def test_a_series_flown_without_out_still_writes_its_drift_into_the_results(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import numpy as np

    def fake_flight(backend: str, name: str, directory: Path, *_args: object) -> fidelity.FlightFigures:
        summary = {"outcome": "completed", "steps": [], "collisions": 0}
        (directory / f"{name}-{backend}.json").write_text(json.dumps(summary))
        log = directory / f"{name}-{backend}"
        log.mkdir()
        t = np.arange(0, 30, 0.05)
        _write_ticks(log, t, 0.1 * np.sin(t))
        return fidelity.FlightFigures.from_summary(backend, summary)

    monkeypatch.setattr(fidelity, "fly_backend", fake_flight)
    docs = tmp_path / "docs"
    docs.mkdir()
    assert main(["--missions", "tour", "--backends", "mock", "--flights", "3", "--results", str(docs)]) == 0
    text = (docs / "results.md").read_text()
    assert "| backend | vehicle-flights |" in text and "\n| mock | 3 | " in text  # the three flights' drift
    assert "PX4 gain" in text  # and the chirp
    # A second series into a kept folder: its own figures are this run's, as its table is; --from pools both.
    kept = tmp_path / "kept"
    assert main(["--missions", "tour", "--backends", "mock", "--flights", "2", "--out", str(kept)]) == 0
    assert main(["--missions", "tour", "--backends", "mock", "--flights", "1", "--first", "2", "--out", str(kept),
                 "--results", str(docs)]) == 0
    assert "\n| mock | 1 | " in (docs / "results.md").read_text()
    assert main(["--from", str(kept), "--results", str(docs)]) == 0
    assert "\n| mock | 3 | " in (docs / "results.md").read_text()


def test_on_the_mock_the_loops_own_commands_give_the_models_open_loop_response(tmp_path: Path) -> None:
    import numpy as np
    from scipy.signal import lfilter

    from swarmctl.cli import main
    from swarmctl.control.dynamics import DynamicsParams, PointMassDynamics
    from swarmctl.study.fidelity import kept_logs, saved_loop_response
    from swarmctl.study.signals import loop_response

    folder = tmp_path / "kept" / "mock-0"
    folder.mkdir(parents=True)
    mission = tmp_path / "hold.yaml"
    mission.write_text(
        "name: hold\nvehicles: 4\nspawn: {layout: row, spacing_m: 3}\nnoise: {estimator_drift_mps: 0.2}\nseed: 2\n"
        "steps: [takeoff, {formation: {shape: row, spacing_m: 3}}, {hold: {until: settled, timeout_s: 30}},"
        " {hold: {duration_s: 60}}, land]\n"
    )
    code = main(["fly", str(mission), "--speed", "max", "--quiet", "--no-preflight", "--log", str(folder / "hold-mock"),
                 "--summary", str(folder / "hold-mock.json")])
    assert code == 0
    closed = saved_loop_response(kept_logs([tmp_path / "kept"]))["mock"]
    # The model driven open loop by a wandering command of a hold's size, sampled at the loop's rate.
    dynamics = PointMassDynamics(np.array([[0.0, 0.0, -5.0]]), params=DynamicsParams())
    dynamics.ground_z = np.array([1e9])
    command = lfilter([1.0], [1.0, -0.8], 0.1 * np.random.default_rng(0).standard_normal(20 * 300))
    velocity = np.empty_like(command)
    for k, c in enumerate(command):
        for _ in range(5):
            dynamics.step(np.array([[c, 0.0, 0.0]]), 0.01)
        velocity[k] = dynamics.velocity[0, 0]
    open_loop = loop_response([(command, velocity)], 20.0)
    band = (closed.frequency_hz >= 0.3) & (closed.frequency_hz <= 1.6)
    assert closed.gain[band] == pytest.approx(open_loop.gain[band], abs=0.03)
    assert (closed.coherence[band] > 0.8).all()

"""ADRC against P and PID: the comparison table, its metrics, and the closed forms they must agree with."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from swarmctl.control import law
from swarmctl.errors import ConfigError
from swarmctl.mission import load_mission
from swarmctl.study.compare import (
    CONDITIONS,
    CONTROLLER_KINDS,
    TABLE_COLUMNS,
    TUNED_GAINS,
    FlightMetrics,
    _window_metrics,
    check_claim,
    compare,
    format_gains,
    format_table,
    plot_comparison,
    variant,
)

ROOT = Path(__file__).resolve().parents[2]
FIG09 = ROOT / "missions" / "fig09-row-keeping.yaml"


@pytest.fixture(scope="module")
def tiny() -> list[FlightMetrics]:
    """One mission, two conditions, ADRC and P."""
    return compare([FIG09], ["still", "wind1"], ["adrc", "p"])


def test_the_table_has_the_columns_and_finite_numbers(tiny):
    table = format_table(tiny).splitlines()
    assert table[0] == "| " + " | ".join(TABLE_COLUMNS) + " |"
    rows = [line.strip("|").split("|") for line in table[2:]]
    assert len(rows) == 4
    assert [(r[1].strip(), r[2].strip()) for r in rows] == [
        ("still", "adrc"),
        ("still", "p"),
        ("wind1", "adrc"),
        ("wind1", "p"),
    ]
    for r in tiny:
        assert r.outcome == "completed"
        assert (
            math.isfinite(r.rms_error_m)
            and math.isfinite(r.overshoot_m)
            and math.isfinite(r.min_separation_m)
        )
        assert r.collisions == 0 and r.min_separation_m > 1.0
    # Every controller's gains are shown, with their values.
    gains = format_gains(controllers=["adrc", "p"])
    assert f"kp={TUNED_GAINS['p'].kp:g}" in gains and f"w0={TUNED_GAINS['adrc'].w0:g}" in gains


def test_p_in_a_constant_wind_sits_at_the_closed_form_offset(tiny):
    # x' = kp*(slot - x) + d  settles at  slot - x = d/kp: the steady error of a P controller in a drift d.
    p = next(r for r in tiny if r.controller == "p" and r.condition == "wind1")
    assert p.rms_error_m == pytest.approx(1.0 / TUNED_GAINS["p"].kp, rel=0.02)
    assert math.isinf(p.settle_s)  # 1/kp is beyond the 0.3 m tolerance: it never settles
    adrc = next(r for r in tiny if r.controller == "adrc" and r.condition == "wind1")
    assert adrc.rms_error_m < 0.05 and math.isfinite(adrc.settle_s)
    [claim] = check_claim(tiny + [_fake("fig09-row-keeping", "wind1", "pid", 0.02, 4.0)])
    assert claim.ratio > 3.0 and claim.holds


def test_comparison_figure_per_mission(tiny, tmp_path):
    written = plot_comparison(tiny, tmp_path)
    assert sorted(p.name for p in written) == [
        "compare-fig09-row-keeping.png",
        "compare-fig09-row-keeping.svg",
    ]
    # The series stop at the landing: the last sample of every flight is still at formation altitude error.
    for r in tiny:
        assert len(r.series_t) == len(r.series_error) > 100
        assert max(r.series_error[-20:]) < 1.5


def _fake(mission: str, condition: str, controller: str, rms: float, settle: float) -> FlightMetrics:
    return FlightMetrics(mission, condition, controller, "completed", rms, settle, 0.0, 2.0, 0, 10.0, 0.1)


def test_claim_check_says_no_when_the_numbers_say_no():
    results = [
        _fake("m", "wind1", "adrc", 0.2, 5.0),
        _fake("m", "wind1", "p", 0.5, math.inf),  # only 2.5x worse
        _fake("m", "wind1", "pid", 0.1, 4.0),  # and PID settles faster
    ]
    [claim] = check_claim(results)
    assert claim.ratio == pytest.approx(2.5) and not claim.holds
    assert "does NOT hold" in claim.text()
    assert check_claim(results[:2]) == []  # without PID there is nothing to check


def test_window_metrics_against_hand_computed_values():
    # One vehicle, one axis: slot at x = 1 from t = 0; it starts at 0, reaches 1.2 (overshoot 0.2) and returns.
    t = np.arange(0.0, 4.0, 0.5)  # 8 samples, window [0, 4)
    x = np.array([0.0, 0.5, 1.2, 1.1, 1.0, 1.0, 1.0, 1.0])
    true = np.zeros((8, 1, 3))
    true[:, 0, 0] = x
    desired = np.zeros((8, 1, 3))
    desired[:, 0, 0] = 1.0
    rms, settle, overshoot = _window_metrics(t, true, desired, [(0.0, 4.0)], tolerance_m=0.15)
    assert overshoot == pytest.approx(0.2)
    assert settle == pytest.approx(
        1.5
    )  # last outside the tolerance at t = 1.0 (error 0.2), inside from 1.5 on
    # the steady part is the second half of this 4 s window, t >= 2: errors 0, 0, 0, 0
    assert rms == pytest.approx(0.0)
    x_late = x.copy()
    x_late[-1] = 1.3  # outside at the end: never settled; steady RMS over t >= 2 is sqrt(0.3^2 / 4)
    true[:, 0, 0] = x_late
    rms, settle, _ = _window_metrics(t, true, desired, [(0.0, 4.0)], tolerance_m=0.15)
    assert math.isinf(settle)
    assert rms == pytest.approx(math.sqrt(0.09 / 4))


def test_variant_replaces_only_controller_wind_and_noise():
    mission = load_mission(FIG09)
    flown = variant(mission, "pid", TUNED_GAINS["pid"], CONDITIONS["noise"])
    assert (flown.controller_kind, flown.controller_params) == ("pid", TUNED_GAINS["pid"])
    assert flown.position_noise_std_m == 0.05 and flown.wind == CONDITIONS["noise"].wind
    assert (flown.steps, flown.seed, flown.repulsion) == (mission.steps, mission.seed, mission.repulsion)
    windy = variant(mission, "p", TUNED_GAINS["p"], CONDITIONS["wind3"])
    assert windy.wind.mean == (0.0, 3.0, 0.0) and windy.controller_params.u_max_xy == 5.0
    assert CONTROLLER_KINDS == law.CONTROLLER_KINDS
    with pytest.raises(ConfigError, match="controller"):
        variant(mission, "lqr", TUNED_GAINS["p"], CONDITIONS["still"])
    with pytest.raises(ConfigError, match="condition"):
        compare([FIG09], ["hurricane"])


def test_a_shipped_mission_is_taken_by_its_name_as_the_fidelity_study_takes_it(tmp_path, monkeypatch):
    from swarmctl.study.compare.flights import load_mission

    assert load_mission("fig09-row-keeping").name == "fig09-row-keeping"
    monkeypatch.chdir(tmp_path)  # a file of that name in the current directory is the file, not the shipped one
    (tmp_path / "fig09-row-keeping").write_text("name: mine\nvehicles: 2\nsteps: [takeoff, land]\n")
    assert load_mission("fig09-row-keeping").name == "mine"

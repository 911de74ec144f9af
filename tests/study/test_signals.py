"""Frequency response and estimator drift measured from samples, against signals whose answer is known."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import lfilter

from swarmctl.study.signals import estimator_drift, frequency_response, loop_response


def _chirp(t: np.ndarray, f0: float = 0.1, f1: float = 1.5, duration: float = 30.0) -> np.ndarray:
    return np.sin(2 * math.pi * (f0 * t + 0.5 * (f1 - f0) / duration * t * t))


def test_a_delayed_scaled_sweep_has_that_gain_and_a_lag_growing_with_frequency() -> None:
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.uniform(0.015, 0.022, 1600))  # irregular, like telemetry
    t = t[t < 30.0]
    delay, gain = 0.1, 0.5
    rows = frequency_response(t, _chirp(t), [gain * _chirp(t - delay), _chirp(t)])
    assert len(rows) >= 10
    for f, ((g, lag), (g_same, lag_same)) in rows:
        assert g == pytest.approx(gain, abs=0.02)
        assert lag == pytest.approx(360.0 * f * delay, abs=3.0)
        assert g_same == pytest.approx(1.0, abs=0.02) and min(lag_same, 360 - lag_same) < 1.0


def test_a_sweep_too_short_for_a_window_between_its_ends_is_refused() -> None:
    t = np.linspace(0, 5, 250)  # two and a half windows: none left once the first and the last are out
    with pytest.raises(ValueError, match="shorter than three windows"):
        frequency_response(t, _chirp(t), [_chirp(t)])
    assert len(frequency_response(np.linspace(0, 6.1, 305), _chirp(np.linspace(0, 6.1, 305)), [_chirp(np.linspace(0, 6.1, 305))])) == 1


def _flights(std: tuple[float, float, float], tau: float, count: int, seconds: float, seed: int = 0):
    rng = np.random.default_rng(seed)
    dt = 0.05
    flights = []
    for _ in range(count):
        n = int(seconds / dt)
        t = np.arange(n) * dt
        drift = np.zeros((n, 3))
        decay = math.exp(-dt / tau)
        drift[0] = rng.standard_normal(3) * std
        for k in range(1, n):
            drift[k] = drift[k - 1] * decay + rng.standard_normal(3) * np.array(std) * math.sqrt(1 - decay * decay)
        reported = np.column_stack([np.sin(0.7 * t), 0.5 * np.cos(0.3 * t), 0.1 * np.sin(t)])  # what PX4 says it flies
        flown = reported + drift
        position = np.vstack([np.zeros(3), np.cumsum(0.5 * (flown[1:] + flown[:-1]) * dt, axis=0)])
        flights.append((t, position, reported))
    return flights


def test_the_drift_a_vehicle_flies_unseen_is_recovered_per_axis() -> None:
    drift = estimator_drift(_flights((0.1, 0.25, 0.15), 3.0, count=24, seconds=40.0))
    assert drift.samples == 24
    assert drift.std_mps == pytest.approx((0.1, 0.25, 0.15), rel=0.15)
    for tau in drift.tau_s:
        assert 1.8 < tau < 4.5


def test_a_reported_velocity_that_is_the_whole_truth_shows_no_drift() -> None:
    flights = _flights((1e-6, 1e-6, 1e-6), 3.0, count=4, seconds=20.0)
    assert max(estimator_drift(flights).std_mps) < 0.005


def test_flights_too_short_for_the_lags_are_one_clear_error() -> None:
    with pytest.raises(ValueError, match="too short"):
        estimator_drift(_flights((0.1, 0.1, 0.1), 3.0, count=3, seconds=1.0))


def test_a_known_lag_and_delay_is_recovered_from_a_loops_own_commands_pooled_over_records() -> None:
    rate, a, delay = 20.0, 0.8, 2  # y[k] = a y[k-1] + (1 - a) u[k-2]: a first-order lag, two samples late
    rng = np.random.default_rng(4)
    records = []
    for length in (400, 300, 90, 500):  # the 90-sample record is shorter than a segment: left out
        u = lfilter([1.0], [1.0, -0.7], rng.standard_normal(length))  # a slow, wandering command
        y = lfilter(np.r_[np.zeros(delay), 1 - a], [1.0, -a], u) + 0.01 * rng.standard_normal(length)
        records.append((u, y))
    response = loop_response(records, rate)
    assert response.segments == 5 + 3 + 6  # half-overlapping 128-sample segments of each long record
    band = (response.frequency_hz >= 0.3) & (response.frequency_hz <= 1.6)
    z = np.exp(1j * 2 * np.pi * response.frequency_hz[band] / rate)
    exact = (1 - a) * z ** -delay / (1 - a / z)
    assert response.gain[band] == pytest.approx(np.abs(exact), rel=0.05)
    assert response.lag_deg[band] == pytest.approx(-np.degrees(np.angle(exact)) % 360, abs=3.0)
    assert (response.coherence[band] > 0.95).all()


def test_records_too_short_for_a_segment_are_one_clear_error() -> None:
    with pytest.raises(ValueError, match="no record is as long as a segment of 6.4 s"):
        loop_response([(np.zeros(100), np.zeros(100))], 20.0)

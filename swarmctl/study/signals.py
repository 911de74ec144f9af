"""What a recorded flight says about the plant beyond a replay's RMS: pure functions on sample arrays.

- :func:`frequency_response`: gain and phase lag of a response against a swept sine (a chirp) it answers,
  window by window, so a model's answer can be set beside real PX4's at each frequency.
- :func:`estimator_drift`: how fast a position estimate wanders away from the integral of its own velocity
  (PX4 flies its velocity estimate, so this is the drift the vehicle flies unseen), as a per-axis
  Ornstein-Uhlenbeck velocity: its std and its correlation time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import hilbert

__all__ = ["DRIFT_WINDOWS_S", "Drift", "band_power", "drift_residual", "estimator_drift", "frequency_response"]

_GRID_S = 0.02
"""Samples are put on a uniform grid of this step first: the quadrature of the sweep needs one."""


def frequency_response(
    t: np.ndarray, sweep: np.ndarray, responses: Sequence[np.ndarray], window_s: float = 2.0
) -> list[tuple[float, list[tuple[float, float]]]]:
    """Per window of ``window_s`` seconds: (mean frequency of ``sweep`` in Hz, [(gain, phase lag in degrees in
    [0, 360)) of each of ``responses`` against ``sweep``]). All arrays are sampled at times ``t`` (increasing).

    In a window the sweep is ``A cos(phi)`` with ``A sin(phi)`` its quadrature (its analytic signal), and a
    linear response is ``G A cos(phi - lag)``: a least-squares fit on the two plus a constant gives G and lag."""
    grid = np.arange(t[0], t[-1], _GRID_S)
    per_window = round(window_s / _GRID_S)
    if len(grid) < 3 * per_window:  # the first and last windows are left out (below)
        raise ValueError(f"a sweep of {t[-1] - t[0]:.1f} s is shorter than three windows of {window_s} s")
    swept = np.interp(grid, t, sweep)
    analytic = hilbert(swept - swept.mean())
    frequency = np.gradient(np.unwrap(np.angle(analytic)), grid) / (2.0 * math.pi)
    basis = np.column_stack([analytic.real, analytic.imag, np.ones_like(grid)])
    on_grid = [np.interp(grid, t, r) for r in responses]
    rows: list[tuple[float, list[tuple[float, float]]]] = []
    # The first and last windows are left out: there the quadrature of a finite sweep is not a sine's.
    for start in range(per_window, len(grid) - 2 * per_window + 1, per_window):
        window = slice(start, start + per_window)
        figures = []
        for response in on_grid:
            c = np.linalg.lstsq(basis[window], response[window], rcond=None)[0]
            figures.append((math.hypot(c[0], c[1]), math.degrees(math.atan2(c[1], c[0])) % 360.0))
        rows.append((float(np.mean(frequency[window])), figures))
    return rows


def band_power(signal: np.ndarray, rate_hz: float, low_hz: float, high_hz: float) -> tuple[float, float]:
    """(power between ``low_hz`` and ``high_hz``, all power) of ``signal`` (evenly sampled at ``rate_hz``, its
    mean taken away, Hann-windowed): summed over windows, their ratio is the share of the band."""
    centred = signal - signal.mean()
    spectrum = np.abs(np.fft.rfft(centred * np.hanning(len(centred)))) ** 2
    frequency = np.fft.rfftfreq(len(centred), 1.0 / rate_hz)
    band = (frequency >= low_hz) & (frequency < high_hz)
    return float(spectrum[band].sum()), float(spectrum.sum())


DRIFT_WINDOWS_S = (0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0)
"""The lags over which the drift's increments are measured: from under its correlation time to over it."""


@dataclass(frozen=True)
class Drift:
    """A per-axis (north, east, down) Ornstein-Uhlenbeck velocity fitted to a drift's increments."""

    std_mps: tuple[float, float, float]
    tau_s: tuple[float, float, float]
    samples: int
    """How many vehicle-flights it was measured over."""


def drift_residual(t: np.ndarray, position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
    """(K, 3): the position's displacement minus the (trapezoidal) integral of the reported velocity."""
    steps = 0.5 * (velocity[1:] + velocity[:-1]) * np.diff(t)[:, None]
    integral = np.vstack([np.zeros(3), np.cumsum(steps, axis=0)])
    residual: np.ndarray = position - position[0] - integral
    return residual


def _increment_variance(std: float, tau: float, lag: np.ndarray) -> np.ndarray:
    """Var[x(t + lag) - x(t)] of the integral x of an OU velocity with this std and correlation time."""
    variance: np.ndarray = 2.0 * std * std * tau * tau * (lag / tau - 1.0 + np.exp(-lag / tau))
    return variance


def estimator_drift(flights: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> Drift:
    """The drift of ``flights`` (each: times, positions (K, 3), reported velocities (K, 3) of one vehicle in
    the air): the mean squared increment of :func:`drift_residual` over each of :data:`DRIFT_WINDOWS_S`, over
    every flight, fitted per axis by an OU velocity's (in logarithms, so every lag counts alike). Increments
    need no mean taken away, so a short flight biases nothing."""
    lags = np.array(DRIFT_WINDOWS_S)
    sums = np.zeros((len(lags), 3))
    counts = np.zeros(len(lags))
    used = 0
    for t, position, velocity in flights:
        if len(t) < 2:
            continue
        residual = drift_residual(t, position, velocity)
        grid = np.arange(t[0], t[-1], _GRID_S)
        resampled = np.column_stack([np.interp(grid, t, residual[:, k]) for k in range(3)])
        took = False
        for i, lag in enumerate(lags):
            shift = round(lag / _GRID_S)
            if len(grid) > 2 * shift:
                increments = resampled[shift:] - resampled[:-shift]
                sums[i] += (increments**2).sum(axis=0)
                counts[i] += len(increments)
                took = True
        used += took
    fitted = counts > 0
    if fitted.sum() < 3:
        raise ValueError("the flights are too short to measure a drift (need 3 s or more in the air)")
    variance = sums[fitted] / counts[fitted, None]
    std, tau = [], []
    for k in range(3):
        measured = np.log(variance[:, k] + 1e-12)

        def misfit(x: np.ndarray, measured: np.ndarray = measured) -> np.ndarray:
            predicted: np.ndarray = np.log(_increment_variance(x[0], x[1], lags[fitted]) + 1e-12) - measured
            return predicted

        fit = least_squares(misfit, [0.2, 3.0], bounds=([1e-4, 0.05], [5.0, 120.0]))
        std.append(float(fit.x[0]))
        tau.append(float(fit.x[1]))
    return Drift((std[0], std[1], std[2]), (tau[0], tau[1], tau[2]), used)

"""What a recorded flight says about the plant beyond a replay's RMS: pure functions on sample arrays.

- :func:`frequency_response`: gain and phase lag of a response against a swept sine (a chirp) it answers,
  window by window, so a model's answer can be set beside real PX4's at each frequency.
- :func:`loop_response`: gain and phase lag of a response against the input that drives it, from records of
  any input (a formation loop's own commands while it holds), pooled over many records: what the controller
  sees of the plant at each frequency, in closed loop.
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
from scipy.signal import csd, hilbert, welch

__all__ = [
    "DRIFT_WINDOWS_S", "Drift", "LoopResponse", "band_power", "drift_residual", "estimator_drift", "frequency_response",
    "loop_response",
]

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


@dataclass(frozen=True)
class LoopResponse:
    """A response against its input per frequency (the bins of one segment's spectrum)."""

    frequency_hz: np.ndarray
    gain: np.ndarray
    lag_deg: np.ndarray
    """Phase lag in degrees in [0, 360)."""
    coherence: np.ndarray
    """How much of the response's power the input explains linearly at that frequency, 0 to 1."""
    segments: int
    """How many segments the spectra were averaged over."""
    segment_s: float
    """How long each segment was (s)."""


def loop_response(
    records: Sequence[tuple[np.ndarray, np.ndarray]], rate_hz: float, segment_s: float = 6.4
) -> LoopResponse:
    """The response ``y`` against the input ``u`` of every (u, y) record (each evenly sampled at ``rate_hz``):
    Welch's cross spectrum over the input's spectrum (Hann segments of ``segment_s``, half overlapping, each
    record's mean removed), summed over the records by their number of segments. Records shorter than a segment
    are left out; none long enough is a ValueError.

    The input need not be a test signal: a loop's own command works, as long as the noise in ``y`` is not
    what the loop feeds back to ``u`` (on a model whose reported velocity is the plant's, the loop's commands
    give the plant's own response)."""
    per = round(segment_s * rate_hz)
    cross: np.ndarray | float = 0.0
    input_power: np.ndarray | float = 0.0
    output_power: np.ndarray | float = 0.0
    segments = 0
    frequency = np.zeros(0)
    for u, y in records:
        if len(u) < per:
            continue
        count = (len(u) - per) // (per // 2) + 1
        frequency, p_uy = csd(u, y, fs=rate_hz, nperseg=per)
        _, p_uu = welch(u, fs=rate_hz, nperseg=per)
        _, p_yy = welch(y, fs=rate_hz, nperseg=per)
        cross = cross + count * p_uy
        input_power = input_power + count * p_uu
        output_power = output_power + count * p_yy
        segments += count
    if segments == 0:
        raise ValueError(f"no record is as long as a segment of {segment_s} s")
    with np.errstate(divide="ignore", invalid="ignore"):
        response = np.asarray(cross) / np.asarray(input_power)
        coherence = np.abs(np.asarray(cross)) ** 2 / (np.asarray(input_power) * np.asarray(output_power))
    return LoopResponse(frequency, np.abs(response), -np.degrees(np.angle(response)) % 360.0, coherence, segments, segment_s)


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

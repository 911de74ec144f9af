"""ADRC: fhan, fal, TD, ESO, NLSEF and limit against hand-computed values; properties; closed loop."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from swarmctl.control.adrc import AdrcController, AdrcParams
from swarmctl.control.baselines import PController, PParams
from swarmctl.control.dynamics import PointMassDynamics, WindParams
from swarmctl.control.han import fal, fhan
from swarmctl.errors import ConfigError

finite = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False, allow_infinity=False)


# --- fhan ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("x1", "x2", "expected"),
    [
        # far away: bang-bang, -r*sign(a). d = 0.02, y = 1, a1 = sqrt(0.02*8.02) = 0.4005, a2 = 0.19025 > d.
        (1.0, 0.0, -2.0),
        # linear zone: |y| < d, so a = x1 + 2*h0*x2 = 0.001 and fhan = -r*a/d = -2*0.001/0.02 = -0.1.
        (0.001, 0.0, -0.1),
        # linear zone with rate: a = -0.012 + 2*0.1*0.05 = -0.002, fhan = -2*(-0.002)/0.02 = 0.2.
        (-0.012, 0.05, 0.2),
        # |y| > d, |a| < d: a0 = -0.1, y = 0.4, a1 = sqrt(0.02*3.22) = 0.2537716, a2 = -0.1 + (a1 - 0.02)/2
        # = 0.0168858; sa = 1: fhan = -2*(0.0168858/0.02 - 1) - 2 = -1.6885775.
        (0.5, -1.0, -1.6885775404495205),
        # moving fast towards the target: a2 = 0.2 + (sqrt(0.02*1.70) - 0.02)/2 = 0.2822 > d: brake at -r.
        (0.01, 2.0, -2.0),
    ],
)
def test_fhan_hand_values(x1: float, x2: float, expected: float) -> None:
    assert float(fhan(x1, x2, 2.0, 0.1)) == pytest.approx(expected, rel=1e-9, abs=1e-12)


def test_fhan_is_elementwise_with_per_axis_gains() -> None:
    x1 = np.array([[1.0, 0.001, 0.5], [-1.0, -0.001, -0.5]])
    x2 = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]])
    r = np.array([2.0, 2.0, 2.0])
    out = fhan(x1, x2, r, 0.1)
    assert out.shape == (2, 3)
    assert_allclose(out[0], [-2.0, -0.1, -1.6885775404495205], rtol=1e-9)
    assert_allclose(out[1], -out[0], rtol=1e-12)  # fhan is odd


@given(finite, finite, st.floats(0.1, 10.0), st.floats(0.01, 0.5))
def test_fhan_is_odd_finite_and_bounded_by_r(x1: float, x2: float, r: float, h0: float) -> None:
    value = float(fhan(x1, x2, r, h0))
    assert math.isfinite(value)
    assert float(fhan(-x1, -x2, r, h0)) == pytest.approx(-value, rel=1e-9, abs=1e-9)
    # |fhan| <= r everywhere: in the linear zone |a| <= d, outside it it is r*sign(a).
    assert abs(value) <= r * (1 + 1e-9)


def test_compiled_fhan_and_fal_compute_what_their_python_source_does() -> None:
    # fhan and fal run as compiled ufuncs; their scalar source (what NUMBA_DISABLE_JIT=1 runs) must give the same
    # numbers, at zero (sign(0) = 0), on both sides of fhan's linear zone and of fal's delta, and broadcasting.
    from swarmctl.control import han

    rng = np.random.default_rng(5)
    x1 = np.concatenate([[0.0, 0.02, -0.02, 1e-9], rng.normal(0.0, 2.0, 60)]).reshape(-1, 1)
    x2 = np.concatenate([[0.0, -1.0, 0.5, 0.0], rng.normal(0.0, 1.0, 60)]).reshape(-1, 1)
    r, h0 = np.array([2.0, 1.0, 3.5]), np.array([0.1, 0.05, 0.2])
    compiled = fhan(x1, x2, r, h0)
    assert compiled.shape == (64, 3)
    python = [[han._fhan_scalar(float(a), float(b), float(c), float(d)) for c, d in zip(r, h0, strict=True)]
              for a, b in zip(x1[:, 0], x2[:, 0], strict=True)]
    assert_allclose(compiled, python, rtol=1e-14, atol=1e-15)
    e = np.concatenate([[0.0, 0.1, -0.1, 0.1 + 1e-12], rng.normal(0.0, 1.0, 60)]).reshape(-1, 1)
    alpha, delta = np.array([0.5, 0.75, 0.25]), np.array([0.1, 0.1, 0.3])
    python = [[han._fal_scalar(float(x), float(a), float(d)) for a, d in zip(alpha, delta, strict=True)]
              for x in e[:, 0]]
    assert_allclose(fal(e, alpha, delta), python, rtol=1e-14, atol=1e-15)
    assert float(fhan(0.0, 0.0, 2.0, 0.1)) == 0.0 and float(fal(0.0, 0.5, 0.1)) == 0.0


# --- fal ----------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("e", "expected"),
    [
        (0.0, 0.0),
        (0.05, 0.05 / math.sqrt(0.1)),  # |e| <= delta: e / delta**(1 - alpha) = 0.158114
        (-0.05, -0.05 / math.sqrt(0.1)),
        (0.1, math.sqrt(0.1)),  # at delta both branches agree: 0.316228
        (-0.4, -math.sqrt(0.4)),  # |e| > delta: |e|**alpha * sign(e) = -0.632456
        (4.0, 2.0),
    ],
)
def test_fal_hand_values(e: float, expected: float) -> None:
    assert float(fal(e, 0.5, 0.1)) == pytest.approx(expected, rel=1e-12, abs=1e-15)


def test_fal_per_axis_parameters() -> None:
    e = np.array([[0.5, 0.5, 0.05]])
    out = fal(e, np.array([0.5, 0.75, 0.5]), np.array([0.1, 0.1, 0.1]))
    assert_allclose(out, [[0.5**0.5, 0.5**0.75, 0.05 / 0.1**0.5]], rtol=1e-12)


@given(finite, finite, st.floats(0.05, 0.95), st.floats(0.01, 2.0))
def test_fal_is_odd_monotone_and_continuous(e1: float, e2: float, alpha: float, delta: float) -> None:
    lo, hi = sorted((e1, e2))
    assert float(fal(lo, alpha, delta)) <= float(fal(hi, alpha, delta)) + 1e-12
    assert float(fal(-e1, alpha, delta)) == pytest.approx(-float(fal(e1, alpha, delta)), abs=1e-12)
    inside = float(fal(delta * (1 - 1e-9), alpha, delta))
    outside = float(fal(delta * (1 + 1e-9), alpha, delta))
    assert inside == pytest.approx(outside, rel=1e-6)


# --- TD, ESO, NLSEF, limit: one controller step by hand -----------------------------------------------------


def _params(**kw: object) -> AdrcParams:
    base: dict[str, object] = {
        "r": 2.0,
        "h0": 0.1,
        "w0": 5.0,
        "b": 1.0,
        "m": 1.0,
        "alpha": 0.5,
        "delta": 0.1,
        "velocity_lag_s": 0.0,
    }
    base.update(kw)
    return AdrcParams(**base)  # type: ignore[arg-type]


def test_tracking_differentiator_first_steps_by_hand() -> None:
    ctl = AdrcController(_params(), dt=0.05, n=1)
    ctl.reset(np.zeros((1, 3)))
    ref = np.array([[1.0, 0.0, 0.0]])
    ctl.step(ref, np.zeros((1, 3)))
    # fh = fhan(0 - 1, 0, 2, 0.1) = +2; v1 = 0 + dt*0 = 0; v2 = 0 + dt*2 = 0.1
    assert_allclose(ctl.tracked_reference, [[0.0, 0.0, 0.0]], atol=1e-15)
    assert_allclose(ctl.reference_rate, [[0.1, 0.0, 0.0]], rtol=1e-12)
    ctl.step(ref, np.zeros((1, 3)))
    # fh = fhan(-1, 0.1, 2, 0.1) = +2 (still far); v1 = 0 + 0.05*0.1 = 0.005; v2 = 0.1 + 0.05*2 = 0.2
    assert_allclose(ctl.tracked_reference, [[0.005, 0.0, 0.0]], rtol=1e-12)
    assert_allclose(ctl.reference_rate, [[0.2, 0.0, 0.0]], rtol=1e-12)


def test_tracking_differentiator_follows_a_step_without_overshoot() -> None:
    dt = 0.05
    ctl = AdrcController(_params(), dt=dt, n=1)
    ctl.reset(np.zeros((1, 3)))
    ref = np.array([[5.0, -3.0, 0.0]])
    v1 = []
    v2 = []
    for _ in range(200):
        ctl.step(ref, np.zeros((1, 3)))
        v1.append(ctl.tracked_reference[0])
        v2.append(ctl.reference_rate[0])
    v1_arr, v2_arr = np.array(v1), np.array(v2)
    assert v1_arr[:, 0].max() <= 5.0 + 1e-9 and v1_arr[:, 1].min() >= -3.0 - 1e-9
    assert_allclose(v1_arr[-1], [5.0, -3.0, 0.0], atol=1e-6)
    # v1(k+1) = v1(k) + dt*v2(k): v2 is the derivative of v1.
    assert_allclose(np.diff(v1_arr, axis=0), dt * v2_arr[:-1], atol=1e-12)
    # the TD accelerates at most r: |dv2/dt| <= r.
    assert (np.abs(np.diff(v2_arr, axis=0)) <= 2.0 * dt + 1e-12).all()


def test_eso_nlsef_and_limit_by_hand() -> None:
    # beta1 = 10, beta2 = 25, dt = 0.05, no modelled lag.
    ctl = AdrcController(_params(), dt=0.05, n=1)
    ctl.reset(np.zeros((1, 3)))
    ctl.commit(np.array([[1.0, 0.0, 0.0]]))
    u = ctl.step(np.zeros((1, 3)), np.array([[0.2, 0.0, 0.0]]))
    # e = z1 - y = -0.2; z1 = 0 + 0.05*(0 + 10*0.2 + 1*1) = 0.15; z2 = 0 - 0.05*25*(-0.2) = 0.25
    assert_allclose(ctl.estimated_position, [[0.15, 0.0, 0.0]], rtol=1e-12)
    assert_allclose(ctl.disturbance, [[0.25, 0.0, 0.0]], rtol=1e-12)
    # TD at rest on the reference: v1 = v2 = 0. u = (0 + 1*fal(0 - 0.15) - 0.25)/1 = -sqrt(0.15) - 0.25
    assert_allclose(u, [[-math.sqrt(0.15) - 0.25, 0.0, 0.0]], rtol=1e-12)


def test_control_gain_b_divides_and_limit_clips_per_axis() -> None:
    ctl = AdrcController(_params(b=2.0, u_max_xy=0.3, u_max_z=0.2), dt=0.05, n=1)
    ctl.reset(np.zeros((1, 3)))
    ctl.commit(np.array([[1.0, 0.0, 0.0]]))
    u = ctl.step(np.zeros((1, 3)), np.array([[0.2, 0.0, -0.01]]))
    # x: z1 = 0.05*(2 + 2*1) = 0.2, z2 = 0.25, u = (-fal(0.2) - 0.25)/2 = (-sqrt(0.2) - 0.25)/2 = -0.3486,
    #    limited to -0.3
    # z: e = 0.01, z1 = 0.05*(-10*0.01) = -0.005, z2 = -0.05*25*0.01 = -0.0125,
    #    u = (fal(0.005) + 0.0125)/2 = (0.005/sqrt(0.1) + 0.0125)/2 = 0.0141557
    assert_allclose(u, [[-0.3, 0.0, (0.005 / math.sqrt(0.1) + 0.0125) / 2.0]], rtol=1e-9)


def test_modelled_lag_feeds_the_eso_the_lagged_command() -> None:
    lag = 0.3
    ctl = AdrcController(_params(velocity_lag_s=lag, px4_model=False), dt=0.05, n=1)
    ctl.reset(np.zeros((1, 3)))
    ctl.commit(np.array([[1.0, 0.0, 0.0]]))
    ctl.step(np.zeros((1, 3)), np.array([[0.2, 0.0, 0.0]]))
    w = 1.0 - math.exp(-0.05 / lag)  # the modelled velocity after one step towards the command 1 m/s
    assert_allclose(ctl.estimated_position[0, 0], 0.05 * (10 * 0.2 + w), rtol=1e-12)


def test_first_command_after_reset_has_no_bump() -> None:
    p = AdrcParams(px4_model=False)
    ctl = AdrcController(p, dt=0.05, n=2)
    here = np.array([[3.0, -4.0, -10.0], [0.0, 0.0, -5.0]])
    ctl.reset(here)
    assert_allclose(ctl.step(here, here), 0.0, atol=1e-15)
    ctl.reset(here)
    u = ctl.step(here + np.array([100.0, -100.0, 50.0]), here)
    # v1 = z1 = y, so the error is zero; only the TD's first acceleration shows: |u| = r*(dt + lag).
    assert np.abs(u).max() == pytest.approx(p.r * (0.05 + p.velocity_lag_s), rel=1e-12)  # type: ignore[operator]


def test_first_command_with_the_px4_model_is_the_inverted_td_acceleration() -> None:
    p = AdrcParams(delay_s=0.0)
    ctl = AdrcController(p, dt=0.05, n=1)
    here = np.array([[3.0, -4.0, -10.0]])
    ctl.reset(here)
    assert_allclose(ctl.step(here, here), 0.0, atol=1e-15)
    ctl.reset(here)
    u = ctl.step(here + np.array([100.0, 0.0, 0.0]), here)
    # From rest the model's velocity must rise at wanted/lag, PX4 gives vel_p*(u - w): u = r*(dt+lag)/(lag*P).
    lag, r = 0.2, 1.5
    assert (p.velocity_lag_s, p.r) == (lag, r)
    assert u[0, 0] == pytest.approx(r * (0.05 + lag) / (lag * 1.8), rel=1e-9)
    assert_allclose(u[0, 1:], 0.0, atol=1e-15)


@settings(max_examples=50, deadline=None)
@given(
    st.integers(1, 5),
    st.lists(st.tuples(finite, finite, finite, finite, finite, finite), min_size=1, max_size=8),
)
def test_output_finite_and_within_limit_for_any_finite_input(
    n: int, samples: list[tuple[float, ...]]
) -> None:
    p = AdrcParams()
    ctl = AdrcController(p, dt=0.05, n=n)
    for s in samples:
        reference = np.tile(s[:3], (n, 1))
        measured = np.tile(s[3:], (n, 1))
        u = ctl.step(reference, measured)
        assert np.isfinite(u).all()
        assert (np.abs(u) <= p.u_max + 1e-12).all()
        ctl.commit(u)


def test_commit_makes_the_eso_leave_an_added_velocity_alone() -> None:
    """An extra velocity added after the ADRC (repulsion) must not be estimated as a disturbance."""
    dt = 0.05
    extra = np.array([[0.5, 0.0, 0.0]])

    def run(commit: bool) -> tuple[np.ndarray, np.ndarray]:
        ctl = AdrcController(_params(), dt=dt, n=1)
        x = np.zeros((1, 3))
        ctl.reset(x)
        for _ in range(600):
            u = ctl.step(np.zeros((1, 3)), x)
            applied = u + extra
            if commit:
                ctl.commit(applied)
            x = x + dt * applied  # the paper's particle model x' = v
        return x, ctl.disturbance

    x_commit, z2_commit = run(commit=True)
    x_own, z2_own = run(commit=False)
    # Committed: f = 0 is estimated, the vehicle yields to the extra velocity until m*fal(e) balances it:
    # fal(e) = -0.5 -> e = -0.25 (|e| > delta: e = -0.5**2), i.e. x = +0.25.
    assert_allclose(z2_commit, 0.0, atol=1e-6)
    assert x_commit[0, 0] == pytest.approx(0.25, abs=1e-4)
    # Not committed: the observer takes the extra velocity for a disturbance and cancels it.
    assert z2_own[0, 0] == pytest.approx(0.5, abs=1e-4)
    assert abs(x_own[0, 0]) < 1e-4


# --- closed loop on the PX4-like model ----------------------------------------------------------------------


def _closed_loop(
    controller: object,
    start: np.ndarray,
    reference: np.ndarray,
    seconds: float,
    rate: float,
    wind: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> np.ndarray:
    dt = 1.0 / rate
    dyn = PointMassDynamics(start, wind=WindParams(mean=wind))
    trace = []
    for _ in range(int(seconds * rate)):
        y, _ = dyn.measure()
        u = controller.step(reference, y)  # type: ignore[attr-defined]
        controller.commit(u)  # type: ignore[attr-defined]
        dyn.step(u, dt)
        trace.append(dyn.position.copy())
    return np.array(trace)


def test_constant_disturbance_adrc_rejects_it_p_keeps_d_over_kp() -> None:
    start = np.array([[0.0, 0.0, -10.0]])
    wind = (1.0, 0.0, 0.0)
    adrc = AdrcController(AdrcParams(), dt=0.05, n=1)
    trace = _closed_loop(adrc, start, start, seconds=30.0, rate=20.0, wind=wind)
    assert np.abs(trace[-40:, 0, :] - start[0]).max() < 0.01
    assert adrc.disturbance[0, 0] == pytest.approx(1.0, abs=0.01)  # z2 estimates the drift
    for kp in (1.0, 2.0):
        p = PController(PParams(kp=kp), dt=0.05, n=1)
        trace = _closed_loop(p, start, start, seconds=30.0, rate=20.0, wind=wind)
        assert trace[-1, 0, 0] == pytest.approx(1.0 / kp, rel=0.02)


@pytest.mark.parametrize("rate", [20.0, 50.0])
@pytest.mark.parametrize(("axis", "step"), [(0, 5.0), (1, -5.0), (2, -2.0)])
def test_step_response_overshoot_below_5_percent(rate: float, axis: int, step: float) -> None:
    start = np.array([[0.0, 0.0, -10.0]])
    reference = start.copy()
    reference[0, axis] += step
    trace = _closed_loop(AdrcController(AdrcParams(), dt=1.0 / rate, n=1), start, reference, 15.0, rate)
    along = (trace[:, 0, axis] - reference[0, axis]) * np.sign(step)
    assert along.max() < 0.05 * abs(step)
    assert abs(along[-1]) < 0.01  # and it gets there


# --- validation ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("alpha", 0.0),
        ("alpha", 1.0),
        ("alpha", (0.5, 0.5, 1.5)),
        ("delta", 0.0),
        ("r", -1.0),
        ("h0", 0.0),
        ("w0", float("nan")),
        ("b", 0.0),
        ("m", (1.0, 1.0)),
        ("velocity_lag_s", -0.1),
        ("u_max_xy", 0.0),
        ("u_max_z", float("inf")),
    ],
)
def test_bad_parameters_raise_config_error_naming_the_field(field: str, value: object) -> None:
    with pytest.raises(ConfigError, match=field):
        AdrcParams(**{field: value})  # type: ignore[arg-type]


def test_h0_must_not_be_below_dt() -> None:
    AdrcParams(h0=0.05).validate_for(0.05)  # equal is allowed
    with pytest.raises(ConfigError, match="h0"):
        AdrcParams(h0=0.02).validate_for(0.05)
    with pytest.raises(ConfigError, match="h0"):
        AdrcController(AdrcParams(h0=0.02), dt=0.05, n=1)


def test_eso_eigenvalues_are_one_minus_w0_dt() -> None:
    eig = AdrcParams(w0=(5.0, 10.0, 20.0)).eso_eigenvalues(0.05)
    assert_allclose(np.abs(eig), [[0.75, 0.75], [0.5, 0.5], [0.0, 0.0]], atol=1e-6)


def test_unstable_eso_at_the_given_dt_is_rejected() -> None:
    AdrcParams(w0=38.0).validate_for(0.05)  # w0*dt = 1.9: eigenvalue -0.9, stable
    with pytest.raises(ConfigError, match="unstable"):
        AdrcParams(w0=45.0).validate_for(0.05)  # w0*dt = 2.25: eigenvalue -1.25
    with pytest.raises(ConfigError, match="axis D"):
        AdrcController(AdrcParams(w0=(5.0, 5.0, 45.0)), dt=0.05, n=1)
    AdrcController(AdrcParams(w0=45.0, h0=0.02), dt=0.02, n=1)  # the same gain is fine at 50 Hz


def test_bad_shapes_and_non_finite_inputs_raise() -> None:
    ctl = AdrcController(AdrcParams(), dt=0.05, n=2)
    with pytest.raises(ConfigError, match="measured"):
        ctl.step(np.zeros((2, 3)), np.zeros((3, 3)))
    with pytest.raises(ConfigError, match="reference"):
        ctl.step(np.zeros((2, 2)), np.zeros((2, 3)))
    bad = np.zeros((2, 3))
    bad[1, 0] = np.nan
    with pytest.raises(ConfigError, match=r"\[1\]"):
        ctl.step(np.zeros((2, 3)), bad)
    with pytest.raises(ConfigError, match="dt"):
        AdrcController(AdrcParams(), dt=0.0, n=1)
    with pytest.raises(ConfigError, match="n "):
        AdrcController(AdrcParams(), dt=0.05, n=0)


def test_the_paper_controller_is_untouched_by_the_px4_model() -> None:
    rng = np.random.default_rng(3)
    with_model = AdrcController(AdrcParams(velocity_lag_s=0.0, px4_model=True), dt=0.05, n=3)
    without = AdrcController(AdrcParams(velocity_lag_s=0.0, px4_model=False), dt=0.05, n=3)
    for _ in range(50):
        reference, measured, extra = rng.normal(size=(3, 3, 3)) * 3
        assert_allclose(with_model.step(reference, measured, extra), without.step(reference, measured, extra))
        assert_allclose(with_model.predict(measured), measured)
        applied = rng.normal(size=(3, 3))
        with_model.commit(applied)
        without.commit(applied)


def test_px4_loop_model_predicts_the_simulated_px4() -> None:
    # Two implementations of the same loop: the exact discretisation in the observer and the dynamics' substeps.
    from swarmctl.control.dynamics import DynamicsParams, PointMassDynamics
    from swarmctl.control.eso import Px4VelocityLoopModel

    model = Px4VelocityLoopModel(AdrcParams(), dt=0.05)
    dyn = PointMassDynamics(np.array([[0.0, 0.0, -10.0]]), params=DynamicsParams(setpoint_delay_s=0.0))
    state = model.steady_state(np.zeros((1, 3)))
    setpoints = np.repeat([[1.0, -0.5, 0.3], [0.0, 2.0, -0.5], [-1.5, 0.0, 0.0]], 40, axis=0)
    worst = 0.0
    for sp in setpoints:
        dyn.step(sp[None], 0.05)
        state = model.step(state, sp[None])
        worst = max(worst, float(np.abs(model.velocity(state) - dyn.velocity).max()))
    assert worst < 0.02


def test_compiled_px4_loop_step_computes_what_its_python_source_does() -> None:
    from swarmctl.control import eso

    model = eso.Px4VelocityLoopModel(AdrcParams(), dt=0.05)
    rng = np.random.default_rng(11)
    state, setpoint = rng.normal(0.0, 1.0, (7, 3, 4)), rng.normal(0.0, 2.0, (7, 3))
    compiled = model.step(state, setpoint)
    assert_allclose(compiled, eso._loop_step_python(model.phi, model.gamma, state, setpoint), rtol=0, atol=1e-14)
    # the matrix form it replaced
    assert_allclose(compiled, np.einsum("aij,naj->nai", model.phi, state) + model.gamma * setpoint[..., None],
                    rtol=0, atol=1e-13)


def test_compiled_observer_sample_and_look_ahead_compute_what_their_python_source_does() -> None:
    from swarmctl.control import eso

    model = eso.Px4VelocityLoopModel(AdrcParams(), dt=0.05)
    rng = np.random.default_rng(12)
    n = 5
    state, queued = rng.normal(0.0, 1.0, (n, 3, 4)), rng.normal(0.0, 1.0, (2, n, 3))
    arrays = [rng.normal(0.0, 1.0, (n, 3)) for _ in range(5)]  # acting, applied, velocity, z1, z2
    measured = rng.normal(0.0, 1.0, (n, 3))
    gains = (np.array([True, True, False]), np.array([0.2, 0.2, 0.3]), np.full(3, 8.0), np.full(3, 16.0), np.ones(3))
    args = (state, *arrays, measured, model.phi, model.gamma, *gains, 0.05)
    for compiled, python in zip(eso._update(*args), eso._update_python(*args), strict=True):
        assert_allclose(compiled, python, rtol=0, atol=1e-14)
    # on the axis without the PX4 model the velocity is the first-order lag towards the command applied
    velocity = eso._update(*args)[1]
    assert_allclose(velocity[:, 2], arrays[2][:, 2] + 0.3 * (arrays[1][:, 2] - arrays[2][:, 2]), rtol=1e-14)
    args = (arrays[3], arrays[4], np.ones(3), state, queued, model.phi, model.gamma, 0.05)
    for compiled, python in zip(eso._ahead(*args), eso._ahead_python(*args), strict=True):
        assert_allclose(compiled, python, rtol=0, atol=1e-14)
    wanted, tau = rng.normal(0.0, 1.0, (n, 3)), np.array([0.2, 0.0, 0.2])
    expected = [[eso._setpoint_for_scalar(*state[k, a, [0, 1, 3]], wanted[k, a], tau[a], model.drag[a], model.vel_d[a],
                                          model.vel_p[a]) for a in range(3)] for k in range(n)]
    assert_allclose(model.setpoint_for(state, wanted, tau), expected, rtol=1e-14)


def test_compiled_feedback_computes_what_its_python_source_and_the_numpy_steps_it_replaced_do() -> None:
    # Mixed axes (PX4 model on north and east, the paper's down), a delay of two commands, errors inside and
    # outside fal's linear zone, commands beyond the limit: compiled, Python source and the numpy composition
    # (look ahead, eq. 12/14 with fal, the limit, PX4's inversion, the limit) agree.
    from swarmctl.control import eso
    from swarmctl.control.controller import limit

    model = eso.Px4VelocityLoopModel(AdrcParams(), dt=0.05)
    rng = np.random.default_rng(13)
    n = 6
    state, queued = rng.normal(0.0, 1.0, (n, 3, 4)), rng.normal(0.0, 1.0, (2, n, 3))
    z1, z2, v1, v2, fh = (rng.normal(0.0, 1.0, (n, 3)) for _ in range(5))
    v1[0] = z1[0] + 0.01  # inside fal's linear zone
    px4_axes, b, lag = np.array([True, True, False]), np.array([1.0, 1.0, 1.0]), np.array([0.2, 0.2, 0.0])
    m, alpha, delta, u_max = np.full(3, 2.0), np.full(3, 0.5), np.full(3, 0.1), np.array([1.5, 1.5, 0.8])
    args = (z1, z2, b, state, queued, model.phi, model.gamma, 0.05, 2, px4_axes, v1, v2, fh, lag, m, alpha, delta,
            u_max, model.drag, model.vel_d, model.vel_p)
    compiled, python = eso._feedback(*args), eso._feedback_python(*args)
    assert_allclose(compiled, python, rtol=0, atol=1e-14)
    position, ahead_state = eso._ahead(z1, z2, b, state, queued, model.phi, model.gamma, 0.05)
    ahead = np.where(px4_axes, position - v2 * (0.05 * 2), z1)
    command = limit((v2 + lag * fh + m * fal(v1 - ahead, alpha, delta) - z2) / b, u_max)
    expected = np.where(px4_axes, limit(model.setpoint_for(ahead_state, command, lag), u_max), command)
    assert_allclose(compiled, expected, rtol=0, atol=1e-14)
    assert (np.abs(compiled) == u_max).any() and (np.abs(compiled) < u_max).any()


def test_inversion_makes_px4_fly_the_shaped_first_order_response() -> None:
    from swarmctl.control.eso import Px4VelocityLoopModel

    params = AdrcParams()
    model = Px4VelocityLoopModel(params, dt=0.01)
    state = model.steady_state(np.zeros((1, 3)))
    lag = params.axis("velocity_lag_s")
    wanted = np.array([[1.0, 0.0, 0.0]])
    velocity = []
    for _ in range(300):
        state = model.step(state, model.setpoint_for(state, wanted, lag))
        velocity.append(model.velocity(state)[0, 0])
    t = np.arange(1, 301) * 0.01
    # PX4's own P plateau (0.66) and slow integral are gone: 63 % within the shaped lag plus the attitude lag,
    # which the inversion leaves to the observer (it costs an 8 % velocity overshoot), and the setpoint reached.
    reached = float(t[np.argmax(np.array(velocity) >= 0.63)])
    assert reached <= 0.2 + 0.17 + 0.02
    assert max(velocity) < 1.1
    assert velocity[-1] == pytest.approx(1.0, abs=0.01)


def test_repulsion_is_scaled_for_px4s_proportional_plateau() -> None:
    ctl = AdrcController(AdrcParams(), dt=0.05, n=1)
    here = np.array([[0.0, 0.0, -5.0]])
    ctl.reset(here)
    extra = np.array([[0.5, -0.5, 0.0]])
    ctl.step(here, here, extra)
    assert_allclose(ctl.added_extra, extra * np.array([(1.8 + 0.91) / 1.8, (1.8 + 0.91) / 1.8, 1.0]))


def test_a_planned_reference_is_tracked_without_the_tds_lag() -> None:
    """Given the plan's rate, ADRC takes the plan as its arranged transition (v1, v2) instead of letting fhan
    chase it: on a 1 m/s ramp the reference it tracks is the ramp itself, not a lagging copy."""
    from swarmctl.control.adrc import AdrcController, AdrcParams

    dt, n, ticks = 0.05, 1, 40
    planned, chasing = AdrcController(AdrcParams(), dt, n), AdrcController(AdrcParams(), dt, n)
    for c in (planned, chasing):
        c.reset(np.zeros((n, 3)))
    for k in range(1, ticks + 1):
        ref = np.array([[k * dt, 0.0, 0.0]])
        planned.step(ref, ref, reference_rate=np.array([[1.0, 0.0, 0.0]]))
        chasing.step(ref, ref)
    assert planned.tracked_reference[0, 0] == pytest.approx(ticks * dt)
    assert planned.reference_rate[0, 0] == pytest.approx(1.0)
    assert ticks * dt - chasing.tracked_reference[0, 0] > 0.01  # fhan chasing the same ramp from rest trails it


def test_a_moving_reference_with_its_rate_is_followed_and_its_steps_still_arranged() -> None:
    """Given only the rate of a reference that moves (a moving leader, not a plan), the TD closes on the moving
    reference: on a steady 1 m/s ramp it ends one tick ahead of it (v1 is the next sample's), against the
    v**2/(2r) + h0*v = 0.43 m a point-chasing TD trails by. A 1 m step of the moving reference is still arranged:
    the TD's rate never changes faster than r."""
    from swarmctl.control.adrc import AdrcController, AdrcParams

    dt, n = 0.05, 1
    moving, chasing = AdrcController(AdrcParams(), dt, n), AdrcController(AdrcParams(), dt, n)
    for c in (moving, chasing):
        c.reset(np.zeros((n, 3)))
    rate = np.array([[1.0, 0.0, 0.0]])
    rates = []
    for k in range(1, 301):
        ref = np.array([[k * dt * 1.0, 0.0, 1.0 if k > 200 else 0.0]])
        moving.step(ref, ref, reference_rate=rate, arranged=False)
        chasing.step(ref, ref)
        rates.append(moving.reference_rate[0].copy())
        if k == 200:
            assert moving.tracked_reference[0, 0] - ref[0, 0] == pytest.approx(1.0 * dt, abs=1e-6)
            assert ref[0, 0] - chasing.tracked_reference[0, 0] == pytest.approx(1.0**2 / (2 * 1.5) + 0.1 * 1.0, abs=0.01)
    assert np.abs(np.diff(np.array(rates), axis=0)).max() <= 1.5 * dt + 1e-9
    assert moving.tracked_reference[0, 2] == pytest.approx(1.0, abs=1e-3)  # the step arrived, smoothly

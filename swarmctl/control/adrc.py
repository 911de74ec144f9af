"""First-order active disturbance rejection control (ADRC), vectorised over vehicles and axes.

Each axis of each vehicle is the first-order plant of eq. 3, ``x' = f(t) + b*u``: ``x`` is the position, ``u``
the velocity command and ``f`` the total disturbance (wind, model error). The controller is the composition of
the paper's section 2.2:

- tracking differentiator (TD, eq. 15): ``v1`` follows the reference without overshoot, ``v2 ~ dv1/dt``;
- linear extended state observer (ESO, eq. 5): ``z1 ~ x``, ``z2 ~ f``, with ``beta1 = 2*w0``,
  ``beta2 = w0**2`` (both observer poles at ``-w0``; ``beta1 < beta2`` as the paper asks whenever ``w0 > 2``);
- nonlinear state error feedback (NLSEF, eq. 12/14): ``u = (v2 + m*fal(v1 - z1, alpha, delta) - z2) / b``;
- output limit (eq. 16): ``u`` clipped per axis to ``[-u_max, u_max]``.

The ESO is fed the command that was actually applied (after repulsion was added and the limit and any safety
override applied), through :meth:`AdrcController.commit`. Fed with the ADRC's own output instead, the observer
would read the repulsion as a disturbance and cancel it.

Where the paper is silent: a PX4 vehicle in velocity offboard does not fly its setpoint at once. PX4's velocity
loop is a PID (MPC_XY_VEL_P/I/D_ACC) against the airframe's drag: a fast part reaches about two thirds of a
setpoint within a second, and the integral closes the rest over seconds (see
:mod:`swarmctl.control.dynamics`, fitted to PX4's recorded step response). Left inside ``f``, that loop makes
the observer fight PX4's own integrator: on real PX4 SITL the paper's structure with a 0.3 s lag model overshot
0.7 m and never settled fig12. So, with ``px4_model`` (the default):

- the ESO's plant is ``x' = f + b*w``, where ``w`` is the velocity
  :class:`~swarmctl.control.eso.Px4VelocityLoopModel` predicts from the commands actually applied (PX4's
  PID, drag and attitude lag with the vehicle's gains);
- the controller predicts over the setpoint's delay ``delay_s`` (a Smith predictor on that model);
- the NLSEF asks for ``v2 + velocity_lag_s*fh + m*fal(...) - z2`` (the TD's rate with the feed-forward of a
  first-order response of ``velocity_lag_s``), and the setpoint sent is the one that makes the modelled PX4
  loop fly that velocity as the first-order response ``w' = (wanted - w)/velocity_lag_s``: it leaves out what
  PX4's integral already gives and adds what drag takes;
- the repulsion is added after it, as eq. 19 says, scaled by ``(vel_p + drag)/vel_p`` so that PX4's P term
  flies it whole, and computed (by :class:`~swarmctl.control.law.FormationLaw`) at the positions
  :meth:`AdrcController.predict` gives: where the vehicles will be once the command acts.

With ``px4_model: false`` the vehicle is modelled as a first-order lag of ``velocity_lag_s`` (the ESO input is
the command through that lag, plus the ``velocity_lag_s*fh`` feed-forward). With ``velocity_lag_s = 0`` the
controller is exactly the paper's, whatever ``px4_model`` says.

Discretisation (fixed step ``dt``, one :meth:`AdrcController.step` per sample ``k``), in Han's usual order:

1. modelled velocity ``w``: the PX4 model stepped exactly (zero-order hold) with the command sent
   ``round(delay_s/dt)`` samples ago; or ``w += (1 - exp(-dt/velocity_lag_s)) * (u(k-1) - w)``; or
   ``w = u(k-1)`` (the paper);
2. ESO, explicit Euler with the measurement ``y(k)``: ``e = z1 - y; z1 += dt*(z2 - beta1*e + b*w);
   z2 += -dt*beta2*e``;
3. TD (eq. 15) with the reference ``v(k)``: ``fh = fhan(v1 - v, v2, r, h0); v1 += dt*v2; v2 += dt*fh``;
4. NLSEF and limit from the updated states:
   ``u(k) = limit((v2 + velocity_lag_s*fh + m*fal(v1 - z1, alpha, delta) - z2) / b)``, then the PX4 inversion
   (with ``z1`` and ``v1`` taken ahead over the delay) and the limit again.

The observer's error dynamics are ``[[1 - dt*beta1, dt], [-dt*beta2, 1]]``, a double eigenvalue at
``1 - w0*dt``: the discrete ESO is stable only for ``0 < w0*dt < 2``; :meth:`AdrcParams.validate_for` checks
the eigenvalues and rejects gains outside the unit circle.

Defaults (:class:`AdrcParams`), tuned on :class:`~swarmctl.control.dynamics.PointMassDynamics` with PX4's
default gains and the estimator drift of real PX4 SITL, at 20 Hz, and checked on real PX4 SITL (README,
docs/results.md): a 5 m step settles to 0.3 m in ~3 s with about 0.1 m overshoot, the formation holds within
about 0.05 m RMS against the estimator's 0.2 m/s drift, and a constant 1 m/s wind leaves no steady-state error.

==============  ================  ======================================================================
parameter       default           why
==============  ================  ======================================================================
r               1.5 m/s^2         TD acceleration: slow enough for the repulsion to act on converging moves
h0              0.1 s             TD filter step; >= dt at every rate from 10 Hz up (the paper's h0 > h)
w0              10 rad/s          ESO bandwidth: follows PX4's estimator drift (0.2 m/s over seconds);
                                  w0*dt = 0.5 at 20 Hz, 1.0 at 10 Hz, inside the bound w0*dt < 2
b               1.0               a velocity setpoint moves the position at that velocity (eq. 1)
m               1.5               NLSEF gain; in the linear zone the gain is m/delta**(1-alpha) = 2.7 1/s
alpha           0.75              fal exponent: a higher gain for small errors, a lower one for large errors
delta           0.1 m             fal linear zone, so the gain stays finite at zero error
velocity_lag_s  0.2 s             the velocity response the command shapes PX4 to fly; 0 = the paper
px4_model       true              model PX4's velocity loop (below); false: a first-order lag
vel_p           1.8, 1.8, 4.0     PX4's MPC_XY_VEL_P_ACC, MPC_Z_VEL_P_ACC
vel_i           0.4, 0.4, 2.0     PX4's MPC_XY_VEL_I_ACC, MPC_Z_VEL_I_ACC
vel_d           0.2, 0.2, 0.0     PX4's MPC_XY_VEL_D_ACC, MPC_Z_VEL_D_ACC
drag            0.91, 0.91, 1.3   the airframe's drag per unit mass, 1/s (fitted on PX4's SIH quadrotor)
attitude_tau_s  0.17, 0.17, 0.01  attitude (thrust) lag from acceleration setpoint to acceleration (fitted)
delay_s         0.1 s             setpoint-to-telemetry delay over MAVSDK (measured on real PX4 SITL)
u_max_xy        3.0 m/s           horizontal command limit
u_max_z         1.0 m/s           vertical command limit (PX4 climbs and sinks slower than it flies)
==============  ================  ======================================================================
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmctl.control.controller import (
    Controller,
    ControllerSettings,
    check_dt,
    check_params,
    check_states,
)
from swarmctl.control.eso import ExtendedStateObserver
from swarmctl.control.han import TrackingDifferentiator
from swarmctl.errors import ConfigError
from swarmctl.forwarding import forwarded
from swarmctl.settings import Gain, flag, gain, limited, speed

__all__ = ["AdrcController", "AdrcParams"]


@dataclass(frozen=True)
class AdrcParams(ControllerSettings):
    """Gains of the first-order ADRC. Every gain is one float for all axes or a 3-tuple (north, east, down).

    See the module docstring for the defaults and why. ``__post_init__`` checks the ranges the paper gives
    (``0 < alpha < 1``, ``delta > 0``, ...); :meth:`validate_for` checks what depends on the sample time.
    """

    r: Gain = gain(1.5)
    """TD fast factor: the largest acceleration of ``v1`` (m/s^2)."""
    h0: Gain = gain(0.1)
    """TD filter step (s); must be >= dt."""
    w0: Gain = gain(10.0)
    """ESO bandwidth (rad/s): beta1 = 2*w0, beta2 = w0**2."""
    b: Gain = gain(1.0)
    """Control gain of the plant x' = f + b*u."""
    m: Gain = gain(1.5)
    """NLSEF gain (1/s in the linear zone, scaled by delta**(alpha-1))."""
    alpha: Gain = gain(0.75, 0.0, 1.0, rule="strictly between 0 and 1 on every axis")
    """fal exponent, 0 < alpha < 1."""
    delta: Gain = gain(0.1)
    """fal linear zone (m), > 0."""
    u_max_xy: float = speed(3.0)
    """Command limit on the north and east axes (m/s)."""
    u_max_z: float = speed(1.0)
    """Command limit on the down axis (m/s)."""
    velocity_lag_s: Gain = gain(0.2, zero=True)
    """Time constant (s) of the velocity response the controller shapes and models; 0 = the paper exactly."""
    px4_model: bool = flag(True)
    """The observer models PX4's velocity PID and the airframe (``vel_*``, ``drag``, ``attitude_tau_s``) and
    the command inverts it, so the vehicle flies a first-order response of ``velocity_lag_s``; False: the
    vehicle is modelled as that first-order lag itself."""
    vel_p: Gain = gain((1.8, 1.8, 4.0))
    """PX4's velocity P gains (MPC_XY_VEL_P_ACC, MPC_XY_VEL_P_ACC, MPC_Z_VEL_P_ACC), 1/s."""
    vel_i: Gain = gain((0.4, 0.4, 2.0), zero=True)
    """PX4's velocity I gains (MPC_XY_VEL_I_ACC, MPC_Z_VEL_I_ACC), 1/s^2."""
    vel_d: Gain = gain((0.2, 0.2, 0.0), zero=True)
    """PX4's velocity D gains (MPC_XY_VEL_D_ACC, MPC_Z_VEL_D_ACC)."""
    drag: Gain = gain((0.91, 0.91, 1.3), zero=True)
    """The airframe's linear drag per unit mass (1/s); fitted on PX4's SIH quadrotor."""
    attitude_tau_s: Gain = gain((0.17, 0.17, 0.01))
    """Lag (s) from PX4's acceleration setpoint to the acceleration flown (attitude loop; thrust vertically)."""
    delay_s: float = limited(0.1, 0.0, 1.0, rule="a number of seconds from 0 to 1")
    """Delay (s) from a setpoint leaving to its effect showing in telemetry, rounded to whole ticks; the
    controller predicts over it (a Smith predictor on the PX4 model). Measured on MAVSDK flights of real PX4
    SITL at 20 Hz: 0.1 s (PX4 itself, from its own clock: 0.06 s)."""

    @property
    def beta1(self) -> np.ndarray:
        return 2.0 * self.axis("w0")

    @property
    def beta2(self) -> np.ndarray:
        return self.axis("w0") ** 2

    def eso_eigenvalues(self, dt: float) -> np.ndarray:
        """(3, 2) eigenvalues of the Euler-discretised observer error dynamics per axis at step ``dt``."""
        dt = check_dt(dt)
        out = np.empty((3, 2), dtype=complex)
        for axis, (beta1, beta2) in enumerate(zip(self.beta1, self.beta2)):
            matrix = np.array([[1.0 - dt * beta1, dt], [-dt * beta2, 1.0]])
            out[axis] = np.linalg.eigvals(matrix)
        return out

    def validate_for(self, dt: float) -> None:
        """ConfigError unless they work at sample time ``dt``: h0 >= dt and the discrete ESO is stable."""
        dt = check_dt(dt)
        h0 = self.axis("h0")
        # A relative tolerance so that h0 = dt computed as 1/rate is not rejected by rounding.
        if (h0 < dt * (1.0 - 1e-9)).any():
            raise ConfigError(f"AdrcParams.h0 must be >= dt = {dt:g} s (the TD filter step), got {self.h0!r}")
        radius = np.abs(self.eso_eigenvalues(dt)).max(axis=1)
        if (radius >= 1.0).any():
            axis = int(np.argmax(radius))
            w0_max = 2.0 / dt
            raise ConfigError(
                f"AdrcParams.w0 = {self.w0!r} makes the discrete ESO unstable at dt = {dt:g} s "
                f"(axis {'NED'[axis]}: eigenvalue radius {radius[axis]:.3g} >= 1); "
                f"w0 must be < {w0_max:g} rad/s at this rate (w0*dt < 2), and well below that in practice"
            )


class AdrcController(Controller):
    """First-order ADRC for ``n`` vehicles x 3 axes, stepped as (n, 3) arrays at a fixed ``dt``: the
    :class:`~swarmctl.control.han.TrackingDifferentiator`, the
    :class:`~swarmctl.control.eso.ExtendedStateObserver` and the NLSEF with the limit between them.

    Usage per sample: ``u = step(reference, measured)``; build the command actually sent from ``u`` (add
    repulsion, limit, safety override); ``commit(applied)``. If ``commit`` is not called, the ESO assumes the
    limited output of ``step`` was applied. The first ``step`` without a ``reset`` resets at the measurement.
    """

    def __init__(self, params: AdrcParams, dt: float, n: int) -> None:
        self.params = check_params(params, AdrcParams)
        super().__init__(dt, n)
        params.validate_for(self.dt)
        self._td = TrackingDifferentiator(params.axis("r"), params.axis("h0"), self.dt)
        self._eso = ExtendedStateObserver(params, self.dt, self.n)
        self._m = params.axis("m")
        self._alpha = params.axis("alpha")
        self._delta = params.axis("delta")
        self._u_max = params.u_max
        self.added_extra = np.zeros((self.n, 3))
        """The velocity ``step`` last added on top of the position control (the repulsion, as shaped)."""
        self._td.reset(np.zeros((self.n, 3)))
        self._eso.reset(np.zeros((self.n, 3)))
        self._initialised = False

    def reset(
        self, measured: np.ndarray, reference: np.ndarray | None = None, velocity: np.ndarray | None = None
    ) -> None:
        """Start TD and ESO at the current state: v1 = z1 = measured, v2 = z2 = 0, last command 0.

        No bump: the position error starts at zero, so the first command is only the TD's first acceleration
        (at most ``r*(dt + velocity_lag_s)``), and the TD shapes the approach to whatever reference follows.
        ``velocity`` (N, 3), if known, starts the modelled velocity there instead of at rest. ``reference`` is
        accepted for interface symmetry and shape-checked only: starting the TD at a distant reference would
        turn it into a step.
        """
        y = check_states(measured, self.n, "measured")
        if reference is not None:
            check_states(reference, self.n, "reference")
        self._td.reset(y)
        self._eso.reset(y, velocity)
        self.added_extra = np.zeros_like(y)
        self._initialised = True

    def _step(
        self, v: np.ndarray, y: np.ndarray, extra: np.ndarray | None, v_rate: np.ndarray | None, arranged: bool
    ) -> np.ndarray:
        """One sample: update the ESO (with the last committed command) and the TD; the limited command, plus
        ``extra`` shaped for PX4's loop.

        With ``reference_rate`` and ``arranged`` the reference is a planned transition moving at that velocity;
        it is then the transition itself (v1 = reference, v2 = its rate), which is the TD's job otherwise:
        arranging the transition process. With ``reference_rate`` alone the reference moves (the leader does) and
        the TD closes on it moving (:meth:`~swarmctl.control.han.TrackingDifferentiator.track`). None: the TD
        arranges it, as in the paper."""
        if not self._initialised:
            self.reset(y)
        self._eso.update(y)
        if v_rate is None:
            fh = self._td.track(v)
        elif arranged:
            fh = self._td.follow(v, check_states(v_rate, self.n, "reference_rate"))
        else:
            fh = self._td.track(v, check_states(v_rate, self.n, "reference_rate"))
        command = self._nlsef(fh)
        self.added_extra = np.zeros_like(command)
        if extra is not None:
            extra = self._eso.shape_extra(check_states(extra, self.n, "extra"))
            command = command + extra
            self.added_extra = extra
        self._eso.applied = command
        return command.copy()

    def _nlsef(self, fh: np.ndarray) -> np.ndarray:
        """Eq. 12/14 and the limit from the updated states, through the observer's model of PX4's loop (with
        ``z1`` and ``v1`` taken ahead over the delay, then PX4's inversion and the limit again):
        :meth:`~swarmctl.control.eso.ExtendedStateObserver.feedback`."""
        td = self._td
        return self._eso.feedback(td.v1, td.v2, fh, self._m, self._alpha, self._delta, self._u_max)

    def commit(self, applied: np.ndarray) -> None:
        """Record the command actually sent; the ESO's next update uses it instead of ``step``'s output."""
        self._eso.applied = check_states(applied, self.n, "applied").copy()

    def predict(self, measured: np.ndarray) -> np.ndarray:
        """(n, 3) where the vehicles will be once a command sent now has taken effect: ``measured`` moved on by
        the observer's velocity (z2 + b*w) over the setpoint delay and ``velocity_lag_s``; ``measured`` itself
        on the paper's axes."""
        y = check_states(measured, self.n, "measured")
        if not self._initialised:
            return y.copy()
        return self._eso.predict(y)

    @property
    def disturbance(self) -> np.ndarray:
        """(n, 3) z2: the ESO's estimate of the total disturbance f (m/s)."""
        return self._eso.z2.copy()

    tracked_reference = forwarded[np.ndarray]("_td.v1", "(n, 3) v1: the TD's smoothed reference.", copy=True)
    reference_rate = forwarded[np.ndarray]("_td.v2", "(n, 3) v2: the TD's estimate of the reference's rate.", copy=True)
    estimated_position = forwarded[np.ndarray]("_eso.z1", "(n, 3) z1: the ESO's estimate of the position.", copy=True)

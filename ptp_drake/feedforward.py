"""Estimates of the target-motion term de/dt that the constant law cancels (``RunConfig.feedforward``).

For a moving surface the task error obeys de/dt = L v + de/dt|_target; the proportional law v = -lambda K* e
leaves a steady lag e = (lambda M)^-1 r for a drift rate r (docs/tracking.md). With an estimate r^ of the drift
the law v = -K* (lambda e + r^) (control.ServoLaw.twist) removes it. Two estimates, each a discrete LeafSystem
at the control period T with inputs ``e`` (k, the measured error at t_k) and ``V_C`` (6, the twist applied on
[t_k, t_k+1): the plant's input, after the command delay), and output ``r_hat`` (k, depends on e and the state,
not on V_C, so the feedthrough controller forms no algebraic loop):

* :class:`KalmanFeedforward` (``kalman``), as ViSP's moving-target servo examples estimate de/dt: per component
  of e, a constant-velocity model x = (e, r), e_k+1 = e_k + T (r_k + (L* v_k)_i), r_k+1 = r_k + w, e measured.
  The gain is the steady-state Kalman gain (Drake's ``DiscreteTimeSteadyStateKalmanFilter``), so the filter is
  linear time-invariant and the loop's stability follows from its matrices (tracking.py). The filter state holds
  the prediction (e^-, r^-) for the next instant; it starts at NaN and takes the first measurement as e^-.
* :class:`IntegralFeedforward` (``integral``): r^_k = r^_k-1 + g T e_k (a PI law), g = lambda^2 / 4 by default
  (the double root of s^2 + lambda s + g in continuous time).
"""

from __future__ import annotations

import numpy as np
from pydrake.autodiffutils import AutoDiffXd
from pydrake.systems.estimators import DiscreteTimeSteadyStateKalmanFilter
from pydrake.systems.framework import BasicVector_, LeafSystem_, SystemBase
from pydrake.systems.scalar_conversion import TemplateSystem

from .errors import ConfigError
from .scalar import scalar_value

SCALARS = [float, AutoDiffXd]
#: Kalman tuning: the standard deviation of the measured error (feature units) and of the change of the drift
#: rate over one second (feature units per s per sqrt(s)); only their ratio matters: 2 /s^1.5 puts the filter's
#: roots at 0.911 +- 0.082i at T = 40 ms (a time constant of 0.45 s, docs/tracking.md), 18 times faster than the
#: paper's 1/lambda.
KALMAN_MEASUREMENT_STD = 1e-3
KALMAN_RATE_STD = 2e-3


def kalman_gains(period: float, measurement_std: float = KALMAN_MEASUREMENT_STD, rate_std: float = KALMAN_RATE_STD):
    """(m1, m2): the steady-state Kalman gain of the filtered estimate, x^_k = x^-_k + m (e_k - e^-_k).

    Drake's DiscreteTimeSteadyStateKalmanFilter gives the predictor gain L of x^-_k+1 = A x^-_k + B u + L (y - C
    x^-_k) with A = [[1, T], [0, 1]], C = [1, 0], W = diag(0, rate_std^2 T), V = measurement_std^2; the filtered
    gain is m = A^-1 L.
    """
    T = float(period)
    if not (T > 0 and measurement_std > 0 and rate_std > 0):
        raise ConfigError(f"feedforward: the Kalman filter needs T, its noise levels > 0; got {T}, {measurement_std}")
    A = np.array([[1.0, T], [0.0, 1.0]])
    L = DiscreteTimeSteadyStateKalmanFilter(
        A, np.array([[1.0, 0.0]]), np.diag([0.0, rate_std**2 * T]), np.array([[measurement_std**2]])
    )
    m = np.linalg.solve(A, L).reshape(2)
    return float(m[0]), float(m[1])


def _nan(x) -> bool:
    return bool(np.isnan(scalar_value(x)))


@TemplateSystem.define("KalmanFeedforward_", T_list=SCALARS)
def KalmanFeedforward_(T):
    class Impl(LeafSystem_[T]):
        """The constant-velocity Kalman estimate of de/dt (module docstring); ``L_star`` (k x 6) maps the applied
        twist to its rate of e. Discrete state (e^-, r^-) (2k), updated every ``period`` from t = 0."""

        def _construct(self, L_star=None, period=0.04, gains=None, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.L_star = np.asarray(L_star, float)
            self.period = float(period)
            self.gains = tuple(kalman_gains(self.period) if gains is None else gains)
            self.k = k = self.L_star.shape[0]
            self.DeclareDiscreteState(BasicVector_[T](np.full(2 * k, np.nan)))
            self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
            self._e = self.DeclareVectorInputPort("e", k)
            self._V = self.DeclareVectorInputPort("V_C", 6)
            ticket = {SystemBase.xd_ticket(), self.input_port_ticket(self._e.get_index())}
            self._r = self.DeclareVectorOutputPort("r_hat", k, self._calc, prerequisites_of_calc=ticket)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.L_star, other.period, other.gains, converter=converter)

        def _estimates(self, context):
            """(e^, r^): the filtered estimate at t_k from the prediction and the measured e_k."""
            z = context.get_discrete_state_vector().CopyToVector()
            e = self._e.Eval(context)
            e_pred, r_pred = z[: self.k], z[self.k :]
            if _nan(z[0]):  # the first measurement: no innovation, no drift known yet
                e_pred, r_pred = e, np.zeros(self.k)
            y = e - e_pred
            m1, m2 = self.gains
            return e_pred + m1 * y, r_pred + m2 * y

        def _calc(self, context, output):
            output.SetFromVector(self._estimates(context)[1])

        def _update(self, context, discrete_state):
            e_hat, r_hat = self._estimates(context)
            u = self.L_star @ self._V.Eval(context)  # the rate of e the applied twist makes (model L*)
            discrete_state.set_value(0, np.concatenate([e_hat + self.period * (r_hat + u), r_hat]))

    return Impl


@TemplateSystem.define("IntegralFeedforward_", T_list=SCALARS)
def IntegralFeedforward_(T):
    class Impl(LeafSystem_[T]):
        """r^_k = r^_k-1 + g T e_k (module docstring); discrete state r^_k-1 (k). Input ``V_C`` is unused (the same
        ports as KalmanFeedforward)."""

        def _construct(self, k=3, period=0.04, gain=0.0, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.k, self.period, self.gain = int(k), float(period), float(gain)
            self.DeclareDiscreteState(BasicVector_[T](np.zeros(self.k)))
            self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
            self._e = self.DeclareVectorInputPort("e", self.k)
            self.DeclareVectorInputPort("V_C", 6)
            ticket = {SystemBase.xd_ticket(), self.input_port_ticket(self._e.get_index())}
            self.DeclareVectorOutputPort("r_hat", self.k, self._calc, prerequisites_of_calc=ticket)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.k, other.period, other.gain, converter=converter)

        def _r(self, context):
            return context.get_discrete_state_vector().CopyToVector() + self.gain * self.period * self._e.Eval(context)

        def _calc(self, context, output):
            output.SetFromVector(self._r(context))

        def _update(self, context, discrete_state):
            discrete_state.set_value(0, self._r(context))

    return Impl


KalmanFeedforward = KalmanFeedforward_[None]
IntegralFeedforward = IntegralFeedforward_[None]


def integral_gain(gain: float) -> float:
    """The integral gain g = lambda^2 / 4 (1/s^2)."""
    return 0.25 * float(gain) ** 2


def make_feedforward(kind: str, L_star: np.ndarray, period: float, gain: float):
    """The feedforward system of ``kind`` (``kalman`` or ``integral``) for a law of gain lambda at period T."""
    if kind == "kalman":
        return KalmanFeedforward(L_star, period)
    if kind == "integral":
        return IntegralFeedforward(np.shape(L_star)[0], period, integral_gain(gain))
    raise ConfigError(f"feedforward: no system for {kind!r}")

"""Ocean current for marine craft: constant mean plus bounded first-order Gauss-Markov variations (NED).

Model (T. I. Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed., Wiley 2021,
Ch. 10 "Environmental forces and moments", Sec. 10.3 "Ocean current forces and moments" -- Sec. 8.3 in the
2011 1st edition -- cited below as "Fossen Sec. 10.3"; 3-D irrotational current): the current is
described by its speed ``V_c`` [m/s] and two direction angles, the horizontal direction ``beta_c`` [rad] and
the vertical angle ``alpha_c`` [rad]. Its NED velocity is (Fossen Sec. 10.3, transformation
``v_c^n = R_{y,alpha_c}^T R_{z,-beta_c}^T [V_c, 0, 0]^T``)::

    u_c^n = V_c cos(alpha_c) cos(beta_c)      (North)
    v_c^n = V_c sin(beta_c)                   (East)
    w_c^n = V_c sin(alpha_c) cos(beta_c)      (Down)

so ``beta_c`` is the direction the current flows *towards*, measured from North towards East, and
``alpha_c > 0`` makes the current flow downwards. Each of ``x in {V_c, alpha_c, beta_c}`` follows a
first-order Gauss-Markov process about its mean ``m`` (Fossen Sec. 10.3: ``V_c_dot + mu V_c = w``,
written here about the mean so that a constant current is the ``sigma = 0`` special case)::

    x_dot = -mu (x - m) + w,      E[w(t) w(s)] = sigma^2 delta(t - s),      x in [x_min, x_max]

``mu`` [1/s] >= 0 is the inverse time constant and ``sigma`` [unit/sqrt(s)] the white-noise intensity; the
stationary standard deviation (wide bounds) is ``sigma / sqrt(2 mu)``. The process is discretised *exactly*
(Ornstein-Uhlenbeck transition, any ``dt``)::

    x_{k+1} = m + (x_k - m) exp(-mu dt) + sigma sqrt((1 - exp(-2 mu dt)) / (2 mu)) n_k,    n_k ~ N(0, 1)

(``sigma sqrt(dt) n_k``, a random walk, when ``mu = 0``), then kept in ``[x_min, x_max]`` by reflection at
the bounds (default; keeps the density smooth) or by clipping (Fossen's saturation). Three samples per step
(:data:`CURRENT_NOISE_SIZE`), ordered ``[V_c, alpha_c, beta_c]``.

Derivative. Between samples the current is taken as the piecewise-linear (in NED) interpolation of the
sampled velocities, so :func:`current_velocity` returns ``v_c^n(t_k)`` together with its exact derivative on
the step just taken, ``a_c^n = (v_c^n(t_k) - v_c^n(t_{k-1})) / dt`` [m/s^2]; it is zero for a fresh state.
Recommended use: ``state = current_step(...)``, then integrate the vehicle over that same step with
``current_velocity(state, params)`` (e.g. :func:`sixdof.dynamics.marine.current_in_body`). Note that the
derivative of a white-noise-driven process has no finite limit: the random part of ``a_c^n`` has standard
deviation ``~ sigma / sqrt(dt)``.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from sixdof.dynamics.backend import Array, check_array, is_tracer, namespace
from sixdof.dynamics.disturbances.base import DisturbanceFunctions, check_dt, check_noise
from sixdof.dynamics.params import params_dataclass, static_field

__all__ = [
    "CURRENT_NOISE_SIZE",
    "CurrentParams",
    "CurrentState",
    "CURRENT_MODEL",
    "current_init",
    "current_step",
    "current_velocity",
    "current_ned",
    "stationary_std",
]

#: standard-normal samples per :func:`current_step`: one each for ``V_c``, ``alpha_c``, ``beta_c``.
CURRENT_NOISE_SIZE = 3

_COMPONENTS = ("speed", "alpha", "beta")
_UNITS = {"speed": "m/s", "alpha": "rad", "beta": "rad"}


@params_dataclass
class CurrentParams:
    """Ocean-current parameters (NED). Default: no current (zero mean, no variation).

    For each of ``speed`` (``V_c`` [m/s]), ``alpha`` (vertical angle ``alpha_c`` [rad]) and ``beta``
    (horizontal direction ``beta_c`` [rad], towards which the current flows, from North towards East):
    ``*_mean``, bounds ``*_min <= *_mean <= *_max`` (may be +-inf), Gauss-Markov ``*_mu`` [1/s] >= 0 and
    white-noise intensity ``*_sigma`` [unit/sqrt(s)] >= 0 (Fossen 2021, Sec. 10.3).
    """

    speed_mean: Any = 0.0  # [m/s]
    speed_min: Any = 0.0  # [m/s], >= 0 (a speed)
    speed_max: Any = float("inf")  # [m/s]
    speed_mu: Any = 0.0  # [1/s]
    speed_sigma: Any = 0.0  # [m/s / sqrt(s)]
    alpha_mean: Any = 0.0  # [rad]
    alpha_min: Any = -np.pi / 2  # [rad]
    alpha_max: Any = np.pi / 2  # [rad]
    alpha_mu: Any = 0.0  # [1/s]
    alpha_sigma: Any = 0.0  # [rad / sqrt(s)]
    beta_mean: Any = 0.0  # [rad]
    beta_min: Any = float("-inf")  # [rad]
    beta_max: Any = float("inf")  # [rad]
    beta_mu: Any = 0.0  # [1/s]
    beta_sigma: Any = 0.0  # [rad / sqrt(s)]
    bound_mode: str = static_field("reflect")  # "reflect" or "clip"

    def validate(self) -> None:
        for c in _COMPONENTS:
            u = _UNITS[c]
            mean, lo, hi, mu, sig = (float(np.asarray(getattr(self, f"{c}_{k}"), dtype=np.float64))
                                     for k in ("mean", "min", "max", "mu", "sigma"))
            if not np.isfinite(mean):
                raise ValueError(f"parameter {c}_mean must be finite [{u}], got {mean:g}")
            if np.isnan(lo) or np.isnan(hi):
                raise ValueError(f"parameters {c}_min/{c}_max must not be NaN")
            if lo > hi:
                raise ValueError(f"parameter {c}_min must be <= {c}_max [{u}], got {c}_min={lo:g} > {c}_max={hi:g}")
            if not lo <= mean <= hi:
                raise ValueError(f"parameter {c}_mean={mean:g} must lie in [{c}_min, {c}_max] = [{lo:g}, {hi:g}] [{u}]")
            if not np.isfinite(mu) or mu < 0:
                raise ValueError(f"parameter {c}_mu must be non-negative and finite [1/s], got {mu:g}")
            if not np.isfinite(sig) or sig < 0:
                raise ValueError(f"parameter {c}_sigma must be non-negative and finite [{u}/sqrt(s)], got {sig:g}")
        if float(self.speed_min) < 0:
            raise ValueError(f"parameter speed_min must be >= 0 [m/s], got {float(self.speed_min):g}")
        if self.bound_mode not in ("reflect", "clip"):
            raise ValueError(f"parameter bound_mode must be 'reflect' or 'clip', got {self.bound_mode!r}")


class CurrentState(NamedTuple):
    """``x``: ``[V_c, alpha_c, beta_c]`` now; ``x_prev``: one step earlier; ``inv_dt``: 1/(last dt) [1/s]."""

    x: Array
    x_prev: Array
    inv_dt: Array


def _stack(xp: Any, p: CurrentParams, key: str) -> Array:
    return xp.stack([xp.asarray(getattr(p, f"{c}_{key}"), dtype=float) for c in _COMPONENTS])


def stationary_std(params: CurrentParams) -> np.ndarray:
    """Analytic stationary std ``sigma / sqrt(2 mu)`` of ``[V_c, alpha_c, beta_c]`` without bounds (inf if mu=0)."""
    sig = np.array([float(getattr(params, f"{c}_sigma")) for c in _COMPONENTS])
    mu = np.array([float(getattr(params, f"{c}_mu")) for c in _COMPONENTS])
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(sig == 0, 0.0, sig / np.sqrt(2 * mu))


def _reflect(xp: Any, x: Array, lo: Array, hi: Array) -> Array:
    """Fold ``x`` back into ``[lo, hi]`` by mirror reflection at the bounds (bounds may be infinite)."""
    lo_f = xp.isfinite(lo)
    hi_f = xp.isfinite(hi)
    lo_s = xp.where(lo_f, lo, 0.0)
    hi_s = xp.where(hi_f, hi, 0.0)
    w = hi_s - lo_s
    w_s = xp.where(w > 0, w, 1.0)
    y = xp.mod(x - lo_s, 2.0 * w_s)  # in [0, 2w)
    y = xp.where(y > w_s, 2.0 * w_s - y, y)
    both = xp.where(w > 0, lo_s + y, lo_s)
    only_lo = lo_s + xp.abs(x - lo_s)
    only_hi = hi_s - xp.abs(hi_s - x)
    return xp.where(lo_f & hi_f, both, xp.where(lo_f, only_lo, xp.where(hi_f, only_hi, x)))


def current_init(params: CurrentParams, initial: Array | None = None) -> CurrentState:
    """State at rest: ``[V_c, alpha_c, beta_c]`` = the means, or ``initial`` (3,) (must be within bounds)."""
    xp = namespace(params, initial)
    if initial is None:
        x0 = _stack(xp, params, "mean")
    else:
        x0 = check_array("initial", initial, (3,))
        if not is_tracer(x0):
            lo = np.array([float(getattr(params, f"{c}_min")) for c in _COMPONENTS])
            hi = np.array([float(getattr(params, f"{c}_max")) for c in _COMPONENTS])
            a = np.asarray(x0)
            if np.any(a < lo) or np.any(a > hi):
                raise ValueError(f"initial {a.tolist()} is outside the bounds [{lo.tolist()}, {hi.tolist()}]")
        x0 = xp.asarray(x0, dtype=float)
    return CurrentState(x=x0, x_prev=x0, inv_dt=xp.asarray(0.0))


def current_step(state: CurrentState, params: CurrentParams, dt: Any, noise: Array) -> CurrentState:
    """Advance the current by ``dt`` [s] using ``noise`` ``(CURRENT_NOISE_SIZE,)`` standard-normal samples."""
    noise = check_noise(noise, CURRENT_NOISE_SIZE)
    check_dt(dt)
    xp = namespace(state, params, dt, noise)
    m = _stack(xp, params, "mean")
    mu = _stack(xp, params, "mu")
    sig = _stack(xp, params, "sigma")
    z = 2.0 * mu * dt
    # variance factor (1 - exp(-2 mu dt)) / (2 mu) = dt * phi(2 mu dt), phi(z) = (1 - e^-z)/z, phi(0) = 1
    z_s = xp.where(z > 1e-12, z, 1.0)
    phi = xp.where(z > 1e-12, -xp.expm1(-z_s) / z_s, 1.0 - 0.5 * z)
    x = m + (state.x - m) * xp.exp(-mu * dt) + sig * xp.sqrt(dt * phi) * noise
    lo = _stack(xp, params, "min")
    hi = _stack(xp, params, "max")
    if params.bound_mode == "reflect":
        x = _reflect(xp, x, lo, hi)
    else:
        x = xp.clip(x, lo, hi)
    return CurrentState(x=x, x_prev=state.x, inv_dt=xp.asarray(1.0 / dt) * xp.ones_like(state.inv_dt))


def current_ned(x: Array) -> Array:
    """NED current velocity [m/s] of ``[V_c, alpha_c, beta_c]`` (Fossen 2021, Sec. 10.3)."""
    xp = namespace(x)
    V, a, b = x[0], x[1], x[2]
    return xp.stack([V * xp.cos(a) * xp.cos(b), V * xp.sin(b), V * xp.sin(a) * xp.cos(b)])


def current_velocity(state: CurrentState, params: CurrentParams) -> tuple[Array, Array]:
    """``(v_c_n [m/s], a_c_n [m/s^2])`` in NED: velocity now and its derivative over the last step."""
    del params  # the velocity depends on the state only; kept for a uniform interface
    v = current_ned(state.x)
    a = (v - current_ned(state.x_prev)) * state.inv_dt
    return v, a


#: This module bundled as a :class:`~sixdof.dynamics.disturbances.base.StochasticDisturbance`.
CURRENT_MODEL = DisturbanceFunctions(
    noise_size=CURRENT_NOISE_SIZE, init=current_init, step=current_step, velocity=current_velocity
)

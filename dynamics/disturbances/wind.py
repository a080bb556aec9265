"""Wind for quadcopters (ENU world): mean wind + Dryden turbulence + discrete 1-cosine gusts.

``wind_velocity = mean + R_turb (u_g, v_g, w_g) + gust(t)`` [m/s], all in the ENU world frame.

**Mean wind**: horizontal, speed ``mean_speed`` [m/s] blowing *towards* azimuth ``direction`` [rad], measured
counter-clockwise from East (world x): ``mean_speed [cos d, sin d, 0]``. (Meteorological "wind from"
``psi_from``, clockwise from North, corresponds to ``d = 3 pi / 2 - psi_from``.)

**Dryden turbulence** (MIL-F-8785C, 5 Nov 1980, Sec. 3.7 "Atmospheric disturbances", Dryden form of the
random-turbulence model; same spectra in MIL-HDBK-1797). Frozen-turbulence (Taylor) hypothesis: a spatial
field flown through at airspeed ``V`` gives temporal spectra ``Phi(omega) = Phi(Omega = omega / V) / V``.
One-sided spectra in ``omega`` [rad/s], normalised so that ``int_0^inf Phi(omega) d omega = sigma^2``::

    Phi_u(omega) = sigma_u^2 (2 L_u / (pi V)) / (1 + (L_u omega / V)^2)
    Phi_v(omega) = sigma_v^2 (L_v / (pi V)) (1 + 3 (L_v omega / V)^2) / (1 + (L_v omega / V)^2)^2     (w alike)

i.e. forming filters ``H_u = sigma_u sqrt(2 L_u/(pi V)) / (1 + T_u s)`` and
``H_v = sigma_v sqrt(L_v/(pi V)) (1 + sqrt(3) T_v s) / (1 + T_v s)^2`` with ``T = L / V``, driven by unit white
noise. (MIL-HDBK-1797 writes the same v/w spectra with half the scale length, ``2 L_v = L_u``.)
Autocorrelations: ``R_u(tau) = sigma_u^2 exp(-tau/T_u)``, ``R_v(tau) = sigma_v^2 exp(-tau/T_v) (1 - tau/(2 T_v))``.

*Low-altitude model* (``turbulence="low_altitude"``, MIL-F-8785C 3.7.3.4 and Figs. 10-11, h in ft, valid
below 1000 ft)::

    L_w = h,  L_u = L_v = h / (0.177 + 0.000823 h)^1.2,  sigma_w = 0.1 W20,
    sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4

with ``W20`` the wind speed at 20 ft (6.1 m); MIL-F-8785C gives W20 = 15 kt (light), 30 kt (moderate) and
45 kt (severe), see :data:`W20_MIL`. The altitude is held in [10 ft, 1000 ft] (the formulas give L_w -> 0 at
the ground; above 1000 ft the medium/high-altitude model, not implemented, applies: use
``turbulence="direct"``). With ``turbulence="direct"`` the user gives ``sigma`` and ``length_scale``.

*Axes*: as recommended for the low-altitude model, the turbulence components are along the mean wind
(``turbulence_axes="wind"``: u along ``direction`` horizontally, v horizontal to its left, w up) or along the
world axes (``"world"``); any other frame (e.g. the body axes, ``R(q)``) can be passed to
:func:`wind_velocity`. The turbulence is zero-mean, so the up/down sign convention of w does not matter.

*Discretisation*: exact, with an output intensity independent of ``dt`` and of the airspeed/altitude history.
The filter states are kept normalised (stationary covariance = identity): for u,
``z_{k+1} = a z_k + sqrt(1 - a^2) n_k``, ``a = exp(-V dt / L_u)``, output ``sigma_u z``; for v and w the
second-order filter in dimensionless time ``theta = V dt / L`` has the closed-form transition
``Phi = exp(-theta) [[1 + theta, theta], [-theta, 1 - theta]]`` and discrete noise covariance
``Q = I - Phi Phi^T`` (= the Van Loan integral, since the continuous filter is stationary with covariance I),
applied through its Cholesky factor; output ``sigma (z_1 + sqrt(3) z_2) / 2``. Five samples per step
(:data:`WIND_NOISE_SIZE`): ``[n_u, n_v1, n_v2, n_w1, n_w2]``.

**Discrete gust** (MIL-F-8785C Sec. 3.7, discrete-gust model: "1-cosine" shape
``v = (V_m / 2)(1 - cos(pi x / d_m))`` over the gust length ``d_m``), here in time and per world axis with
start ``gust_start``, duration ``gust_duration`` and amplitude ``gust_amplitude``:
``gust_shape="full"`` (default): a pulse rising over ``d_m = duration / 2`` to the peak ``amplitude`` and
falling back to zero, zero before and after; ``gust_shape="hold"``: the MIL-F-8785C ramp, rising over the
whole duration and then held at ``amplitude``.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from sixdof.dynamics.backend import Array, check_array, matvec, namespace, stack
from sixdof.dynamics.disturbances.base import DisturbanceFunctions, check_dt, check_noise
from sixdof.dynamics.params import array_field, params_dataclass, static_field

__all__ = [
    "WIND_NOISE_SIZE",
    "FT",
    "KNOT",
    "W20_MIL",
    "WindParams",
    "WindState",
    "DrydenDiscretization",
    "WIND_MODEL",
    "turbulence_scales",
    "dryden_discretization",
    "wind_init",
    "wind_step",
    "wind_velocity",
    "gust_velocity",
    "mean_wind",
    "dryden_psd",
]

#: standard-normal samples per :func:`wind_step` (1 for u, 2 each for the second-order v and w filters).
WIND_NOISE_SIZE = 5
FT = 0.3048  # m per ft
KNOT = 1852.0 / 3600.0  # m/s per knot
#: W20 (wind speed at 20 ft) [m/s] per turbulence severity, MIL-F-8785C low-altitude model (15/30/45 kt).
W20_MIL = {"light": 15.0 * KNOT, "moderate": 30.0 * KNOT, "severe": 45.0 * KNOT}

_H_MIN_FT = 10.0
_H_MAX_FT = 1000.0
_SQRT3 = float(np.sqrt(3.0))


@params_dataclass
class WindParams:
    """Wind parameters (ENU world). Defaults: calm (no mean wind, W20 = 0 so no turbulence, no gust).

    ``turbulence`` (static): "low_altitude" (sigma, L from ``w20`` and altitude, MIL-F-8785C 3.7.3.4) or
    "direct" (``sigma`` [m/s] and ``length_scale`` [m] for u, v, w as given). ``airspeed`` [m/s] and
    ``altitude`` [m above ground] are the nominal values used when :func:`wind_step` is not given them;
    the airspeed used in the filters is never below ``min_airspeed`` (the frozen-field time scale L/V
    diverges at hover).
    """

    mean_speed: Any = 0.0  # [m/s]
    direction: Any = 0.0  # [rad], azimuth blown towards, CCW from East
    w20: Any = 0.0  # wind speed at 20 ft [m/s] (low-altitude model)
    sigma: Any = array_field([0.0, 0.0, 0.0])  # [m/s] (direct mode)
    # [m] (direct mode); default = MIL-F-8785C medium/high-altitude Dryden scale 1750 ft
    length_scale: Any = array_field([1750 * FT, 1750 * FT, 1750 * FT])
    altitude: Any = 10.0  # nominal altitude above ground [m] (a typical indoor/outdoor quadcopter height)
    airspeed: Any = 5.0  # nominal airspeed [m/s] (a typical small-multirotor cruise speed)
    min_airspeed: Any = 0.5  # [m/s]
    gust_start: Any = array_field([0.0, 0.0, 0.0])  # [s], per world axis
    gust_duration: Any = array_field([1.0, 1.0, 1.0])  # [s], > 0
    gust_amplitude: Any = array_field([0.0, 0.0, 0.0])  # [m/s]
    turbulence: str = static_field("low_altitude")
    turbulence_axes: str = static_field("wind")
    gust_shape: str = static_field("full")

    def validate(self) -> None:
        def scalar(name: str) -> float:
            return float(np.asarray(getattr(self, name), dtype=np.float64))

        def vec(name: str) -> np.ndarray:
            a = np.asarray(getattr(self, name), dtype=np.float64)
            if a.shape != (3,):
                raise ValueError(f"parameter {name} must have shape (3,) (u, v, w or x, y, z), got {a.shape}")
            return a

        for name, unit in (("mean_speed", "m/s"), ("w20", "m/s")):
            v = scalar(name)
            if not np.isfinite(v) or v < 0:
                raise ValueError(f"parameter {name} must be non-negative and finite [{unit}], got {v:g}")
        if not np.isfinite(scalar("direction")):
            raise ValueError(f"parameter direction must be finite [rad], got {scalar('direction'):g}")
        for name, unit in (("altitude", "m"), ("airspeed", "m/s"), ("min_airspeed", "m/s")):
            v = scalar(name)
            if not np.isfinite(v) or v <= 0:
                raise ValueError(f"parameter {name} must be positive and finite [{unit}], got {v:g}")
        s = vec("sigma")
        if not np.all(np.isfinite(s)) or np.any(s < 0):
            raise ValueError(f"parameter sigma must be non-negative and finite [m/s], got {s.tolist()}")
        L = vec("length_scale")
        if not np.all(np.isfinite(L)) or np.any(L <= 0):
            raise ValueError(f"parameter length_scale must be positive and finite [m], got {L.tolist()}")
        d = vec("gust_duration")
        if not np.all(np.isfinite(d)) or np.any(d <= 0):
            raise ValueError(f"parameter gust_duration must be positive and finite [s], got {d.tolist()}")
        for name in ("gust_start", "gust_amplitude"):
            if not np.all(np.isfinite(vec(name))):
                raise ValueError(f"parameter {name} must be finite, got {vec(name).tolist()}")
        if self.turbulence not in ("low_altitude", "direct"):
            raise ValueError(f"parameter turbulence must be 'low_altitude' or 'direct', got {self.turbulence!r}")
        if self.turbulence_axes not in ("wind", "world"):
            raise ValueError(f"parameter turbulence_axes must be 'wind' or 'world', got {self.turbulence_axes!r}")
        if self.gust_shape not in ("full", "hold"):
            raise ValueError(f"parameter gust_shape must be 'full' or 'hold', got {self.gust_shape!r}")


class WindState(NamedTuple):
    """``z``: normalised Dryden filter states (5,) (stationary covariance I); ``turbulence``: the current
    turbulence velocity ``(u_g, v_g, w_g)`` [m/s] in the turbulence axes."""

    z: Array
    turbulence: Array


class DrydenDiscretization(NamedTuple):
    """Exact one-step matrices: ``z_{k+1} = Phi z_k + S n_k``, ``(u_g, v_g, w_g) = C z``.

    ``Phi``, ``S`` (5, 5) block diagonal (``S S^T = Q = I - Phi Phi^T``), ``C`` (3, 5) includes the sigmas.
    """

    Phi: Array
    S: Array
    C: Array


def turbulence_scales(params: WindParams, altitude: Any = None) -> tuple[Array, Array]:
    """``(sigma (3,) [m/s], L (3,) [m])`` for u, v, w (low-altitude MIL-F-8785C 3.7.3.4 or direct values)."""
    xp = namespace(params, altitude)
    if params.turbulence == "direct":
        return xp.asarray(params.sigma, dtype=float), xp.asarray(params.length_scale, dtype=float)
    h = params.altitude if altitude is None else altitude
    h_ft = xp.clip(xp.asarray(h, dtype=float) / FT, _H_MIN_FT, _H_MAX_FT)
    den = 0.177 + 0.000823 * h_ft  # MIL-F-8785C Fig. 10 / Fig. 11 (h in ft)
    L_w = h_ft * FT
    L_uv = h_ft / den**1.2 * FT
    sig_w = 0.1 * xp.asarray(params.w20, dtype=float)
    sig_uv = sig_w / den**0.4
    return stack(xp, [sig_uv, sig_uv, sig_w]), stack(xp, [L_uv, L_uv, L_w])


def _p3(xp: Any, x: Array) -> Array:
    """1 - exp(-x) (1 + x + x^2/2) (regularised lower incomplete gamma P(3, x)) without cancellation."""
    xs = xp.minimum(x, 0.1)
    series = xp.exp(-xs) * xs**3 / 6.0 * (
        1.0 + xs * (1 / 4 + xs * (1 / 20 + xs * (1 / 120 + xs * (1 / 840 + xs * (1 / 6720 + xs * (1 / 60480
        + xs / 604800))))))
    )  # sum_{j>=0} 6 x^j / (j + 3)!, truncation error < 2e-15 relative for x < 0.1
    direct = 1.0 - xp.exp(-x) * (1.0 + x + 0.5 * x * x)
    return xp.where(x < 0.1, series, direct)


def _second_order_blocks(xp: Any, th: Array) -> tuple[Array, Array]:
    """Transition and Cholesky factor of Q for the normalised second-order Dryden filter at theta = V dt / L."""
    e = xp.exp(-th)
    Phi = e * stack(xp, [stack(xp, [1.0 + th, th]), stack(xp, [-th, 1.0 - th])])
    x = 2.0 * th
    e2 = xp.exp(-x)
    q11 = _p3(xp, x)  # = 1 - e^{-2 th} (1 + 2 th + 2 th^2)
    q12 = 0.5 * x * x * e2  # = 2 th^2 e^{-2 th}
    q22 = -xp.expm1(-x) + e2 * (x - 0.5 * x * x)  # = 1 - e^{-2 th} (1 - 2 th + 2 th^2)
    s11 = xp.sqrt(q11)
    pos = s11 > 0
    s21 = xp.where(pos, q12 / xp.where(pos, s11, 1.0), 0.0)
    s22 = xp.sqrt(xp.maximum(q22 - s21 * s21, 0.0))
    z = xp.zeros_like(th)
    S = stack(xp, [stack(xp, [s11, z]), stack(xp, [s21, s22])])
    return Phi, S


def _block_diag5(xp: Any, a: Array, B: Array, C: Array) -> Array:
    z = xp.zeros_like(a)
    z2 = xp.zeros((2,), dtype=B.dtype)
    r0 = stack(xp, [a, z, z, z, z])
    r1 = xp.concatenate([z[None], B[0], z2])
    r2 = xp.concatenate([z[None], B[1], z2])
    r3 = xp.concatenate([z[None], z2, C[0]])
    r4 = xp.concatenate([z[None], z2, C[1]])
    return stack(xp, [r0, r1, r2, r3, r4])


def _output_matrix(xp: Any, sigma: Array) -> Array:
    z = xp.zeros_like(sigma[0])
    c1, c2 = 0.5, 0.5 * _SQRT3
    return stack(xp,
        [
            stack(xp, [sigma[0], z, z, z, z]),
            stack(xp, [z, c1 * sigma[1], c2 * sigma[1], z, z]),
            stack(xp, [z, z, z, c1 * sigma[2], c2 * sigma[2]]),
        ]
    )


def dryden_discretization(
    params: WindParams, dt: Any, airspeed: Any = None, altitude: Any = None
) -> DrydenDiscretization:
    """Exact discretisation over ``dt`` [s] at ``airspeed`` [m/s] and ``altitude`` [m] (closed form, jittable).

    Precompute it when airspeed and altitude are fixed and pass it to :func:`wind_step` as ``matrices``.
    """
    check_dt(dt)
    xp = namespace(params, dt, airspeed, altitude)
    V = params.airspeed if airspeed is None else airspeed
    V = xp.maximum(xp.asarray(V, dtype=float), params.min_airspeed)
    sigma, L = turbulence_scales(params, altitude)
    th = V * dt / L  # dimensionless step per component
    a_u = xp.exp(-th[0])
    s_u = xp.sqrt(-xp.expm1(-2.0 * th[0]))  # sqrt(1 - a^2)
    Phi_v, S_v = _second_order_blocks(xp, th[1])
    Phi_w, S_w = _second_order_blocks(xp, th[2])
    Phi = _block_diag5(xp, a_u, Phi_v, Phi_w)
    S = _block_diag5(xp, s_u, S_v, S_w)
    return DrydenDiscretization(Phi=Phi, S=S, C=_output_matrix(xp, sigma))


def wind_init(params: WindParams, noise: Array | None = None, altitude: Any = None) -> WindState:
    """Initial state: turbulence filters at rest (``noise=None``) or drawn from their stationary distribution
    with ``noise`` (``WIND_NOISE_SIZE`` standard-normal samples), so statistics hold from t = 0."""
    xp = namespace(params, noise, altitude)
    if noise is None:
        z = xp.zeros(WIND_NOISE_SIZE)
    else:
        z = xp.asarray(check_noise(noise, WIND_NOISE_SIZE), dtype=float)
    sigma, _ = turbulence_scales(params, altitude)
    return WindState(z=z, turbulence=_output_matrix(xp, sigma) @ z)


def wind_step(
    state: WindState,
    params: WindParams,
    dt: Any,
    noise: Array,
    airspeed: Any = None,
    altitude: Any = None,
    matrices: DrydenDiscretization | None = None,
) -> WindState:
    """Advance the turbulence by ``dt`` [s] with ``noise`` (``WIND_NOISE_SIZE``,) standard-normal samples.

    ``airspeed`` [m/s] (air-relative speed of the vehicle, floored at ``min_airspeed``) and ``altitude`` [m]
    default to the nominal values in ``params``; ``matrices`` (from :func:`dryden_discretization`) overrides
    both and skips the (cheap) closed-form evaluation.
    """
    noise = check_noise(noise, WIND_NOISE_SIZE)
    if airspeed is not None:
        airspeed = check_array("airspeed", airspeed, ())
    if altitude is not None:
        altitude = check_array("altitude", altitude, ())
    if matrices is None:
        matrices = dryden_discretization(params, dt, airspeed, altitude)
    else:
        check_dt(dt)
    # matvec: BLAS on numpy; on JAX a sum of columns, elementwise under vmap (no (N, 5) x (5, 5) matmul calls)
    z = matvec(matrices.Phi, state.z) + matvec(matrices.S, noise)
    return WindState(z=z, turbulence=matvec(matrices.C, z))


def mean_wind(params: WindParams) -> Array:
    """Mean wind velocity (ENU) [m/s]."""
    xp = namespace(params)
    d = xp.asarray(params.direction, dtype=float)
    U = xp.asarray(params.mean_speed, dtype=float)
    return stack(xp, [U * xp.cos(d), U * xp.sin(d), xp.zeros_like(U)])


def gust_velocity(params: WindParams, t: Any) -> Array:
    """Discrete 1-cosine gust (ENU, per axis) at time ``t`` [s] (MIL-F-8785C Sec. 3.7 discrete gust)."""
    xp = namespace(params, t)
    t = xp.asarray(t, dtype=float)
    A = xp.asarray(params.gust_amplitude, dtype=float)
    D = xp.asarray(params.gust_duration, dtype=float)
    s = t - xp.asarray(params.gust_start, dtype=float)  # time into the gust [s]
    if params.gust_shape == "full":
        d_m = 0.5 * D  # build-up time; the pulse rises over d_m and decays over the next d_m
        inside = (s >= 0) & (s <= D)
        return xp.where(inside, 0.5 * A * (1.0 - xp.cos(np.pi * s / d_m)), 0.0)
    ramp = 0.5 * A * (1.0 - xp.cos(np.pi * s / D))
    return xp.where(s < 0, 0.0, xp.where(s <= D, ramp, A))


def _turbulence_rotation(xp: Any, params: WindParams) -> Array:
    if params.turbulence_axes == "world":
        return xp.eye(3)
    d = xp.asarray(params.direction, dtype=float)
    c, s = xp.cos(d), xp.sin(d)
    o, z = xp.ones_like(c), xp.zeros_like(c)
    return stack(xp, [stack(xp, [c, -s, z]), stack(xp, [s, c, z]), stack(xp, [z, z, o])])


def wind_velocity(state: WindState, params: WindParams, t: Any, R_turb_to_world: Array | None = None) -> Array:
    """Total wind velocity (3,) [m/s] in the ENU world frame at time ``t`` [s].

    ``R_turb_to_world`` (3, 3) overrides the turbulence axes (e.g. ``quat_to_rotmat(q)`` for body axes).
    """
    xp = namespace(state, params, t, R_turb_to_world)
    if R_turb_to_world is None:
        R = _turbulence_rotation(xp, params)
    else:
        R = check_array("R_turb_to_world", R_turb_to_world, (3, 3))
    return mean_wind(params) + matvec(R, state.turbulence) + gust_velocity(params, t)


def dryden_psd(omega: Any, sigma: Any, L: Any, V: Any, component: str) -> np.ndarray:
    """Analytic one-sided Dryden PSD [(m/s)^2 / (rad/s)] at ``omega`` [rad/s]; ``component`` "u", "v" or "w".

    Normalised so that ``int_0^inf PSD d omega = sigma^2`` (MIL-F-8785C Dryden form with Omega = omega / V).
    """
    x = np.asarray(L, dtype=float) * np.asarray(omega, dtype=float) / V
    if component == "u":
        return sigma**2 * 2.0 * L / (np.pi * V) / (1.0 + x**2)
    if component in ("v", "w"):
        return sigma**2 * L / (np.pi * V) * (1.0 + 3.0 * x**2) / (1.0 + x**2) ** 2
    raise ValueError(f"component must be 'u', 'v' or 'w', got {component!r}")


#: This module bundled as a :class:`~sixdof.dynamics.disturbances.base.StochasticDisturbance`.
WIND_MODEL = DisturbanceFunctions(noise_size=WIND_NOISE_SIZE, init=wind_init, step=wind_step, velocity=wind_velocity)

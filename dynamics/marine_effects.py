"""Identified marine effects as pure functions of explicit parameters (numpy or JAX, from the arguments).

One definition serves the three places an effect must mean the same thing: the grey-box
:class:`~sixdof.identify.marine_model.MarineModel` that identifies it, the synthetic log generator
(:mod:`sixdof.identify.synthetic`) that plants it, and the AUV/ROV envs that simulate a calibrated vehicle
(:class:`~sixdof.identify.calibrated.CalibratedAUVParams` / ``CalibratedROVParams``, which carry the fields
below). Frames: NED world, FRD body.

* actuator dead band (ROV thruster force [N], AUV fin deflection [rad]) and thrust factor (ROV per
  thruster; AUV propeller, applied as a shaft-speed factor sqrt(k) because propeller thrust ~ n^2,
  Fossen 2021 eq. 9.2),
* constant ocean current ``current_ned`` [m/s] (added to the env's own current),
* body-velocity sensor (DVL) bias ``velocity_bias`` [m/s, FRD]: measured = true + bias,
* sensor delay ``sensor_delay`` [s]: the state measurements seen at time t are those of time t - d
  (linear interpolation between control steps), at most :data:`SENSOR_DELAY_MAX`.
"""

from __future__ import annotations

import math
from typing import Any

from sixdof.dynamics.backend import namespace

__all__ = [
    "SENSOR_DELAY_MAX",
    "dead_band",
    "rov_thrust_effects",
    "auv_control_effects",
    "has_marine_effects",
    "delay_history_length",
    "push_history",
    "delayed_sample",
    "current_offset",
    "velocity_bias",
    "init_history",
    "seen_measurements",
]

SENSOR_DELAY_MAX = 0.5  # s, largest sensor delay the identification fits and the envs simulate

_FIELDS = ("current_ned", "dead_zone", "velocity_bias", "sensor_delay", "thrust_factor")


def dead_band(u: Any, width: Any) -> Any:
    """Symmetric dead band of ``width``: 0 for |u| <= width, else u - width sign(u) (continuous)."""
    xp = namespace(u, width)
    return xp.where(xp.abs(u) > width, u - width * xp.sign(u), 0.0 * u)


def rov_thrust_effects(f: Any, dead_zone: Any, thrust_factor: Any) -> Any:
    """Thruster forces [N] (..., 8) after a force dead band [N] and per-thruster thrust factors (8,)."""
    xp = namespace(f, thrust_factor)
    return dead_band(f, dead_zone) * xp.asarray(thrust_factor)


def auv_control_effects(u: Any, dead_zone: Any, thrust_factor: Any) -> Any:
    """AUV controls [rudder rad, stern planes rad, propeller rpm] after a fin dead band [rad] and a propeller
    thrust factor (scalar or (1,)), applied as the shaft-speed factor sqrt(k)."""
    xp = namespace(u, thrust_factor)
    k = xp.reshape(xp.asarray(thrust_factor), (-1,))[0]
    fins = dead_band(u[..., :2], dead_zone)
    rpm = u[..., 2:3] * xp.sqrt(xp.clip(k, 1e-6, None))
    return xp.concatenate([fins, rpm], axis=-1)


def has_marine_effects(vehicle: Any) -> bool:
    """True when ``vehicle`` carries identified marine effects (a calibrated AUV/ROV parameter set)."""
    return all(hasattr(vehicle, n) for n in _FIELDS)


def delay_history_length(dt: float) -> int:
    """Number of past measurement vectors an env keeps to delay them by up to SENSOR_DELAY_MAX at step dt."""
    return int(math.ceil(SENSOR_DELAY_MAX / float(dt) - 1e-9)) + 2


def push_history(history: Any, sample: Any) -> Any:
    """(L, n) history, newest first, with ``sample`` (n,) pushed in front and the oldest dropped."""
    xp = namespace(history, sample)
    return xp.concatenate([sample[None, :], history[:-1]], axis=0)


def delayed_sample(history: Any, delay: Any, dt: float) -> Any:
    """The sample of ``delay`` [s] ago from a newest-first ``history`` (L, n) taken every ``dt`` [s]:
    linear interpolation between neighbouring entries; delays beyond the history are clipped to its end."""
    xp = namespace(history, delay)
    L = history.shape[0]
    s = xp.clip(delay / dt, 0.0, float(L - 1))
    i = xp.floor(s)
    f = s - i
    idx = xp.arange(L)
    w = (1.0 - f) * (idx == i) + f * (idx == i + 1)  # one-hot weights: works traced, no dynamic indexing
    return w.astype(history.dtype) @ history


# ---- env helpers: each is the identity (or zero) for a vehicle without identified effects -----------------
def current_offset(vehicle: Any, xp: Any) -> Any:
    """The vehicle's identified constant current [m/s, NED] (zeros for a nominal vehicle)."""
    return xp.asarray(vehicle.current_ned) * 1.0 if has_marine_effects(vehicle) else xp.zeros(3)


def velocity_bias(vehicle: Any, xp: Any) -> Any:
    """The vehicle's identified DVL bias [m/s, body FRD] (zeros for a nominal vehicle)."""
    return xp.asarray(vehicle.velocity_bias) * 1.0 if has_marine_effects(vehicle) else xp.zeros(3)


def init_history(meas: Any, vehicle: Any, dt: float) -> Any:
    """Initial newest-first measurement history: ``meas`` repeated; one entry for a vehicle without effects."""
    xp = namespace(meas)
    L = delay_history_length(dt) if has_marine_effects(vehicle) else 1
    return xp.tile(meas[None, :], (L, 1))


def seen_measurements(history: Any, vehicle: Any, dt: float) -> Any:
    """The measurements an observer sees now: the newest, or those ``vehicle.sensor_delay`` [s] ago."""
    if history.shape[0] == 1 or not has_marine_effects(vehicle):
        return history[0]
    return delayed_sample(history, vehicle.sensor_delay, dt)

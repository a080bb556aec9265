"""Position fix in the world frame [m]: GNSS (white noise + first-order Gauss-Markov drift) or motion capture.

Per axis (world axes: NED for marine craft, ENU for quadcopters; axis 2 is the vertical either way)::

    p_m     = p + d_k + sigma_w n_w
    d_k+1   = a d_k + sigma_d sqrt(1 - a^2) n_d,   a = exp(-dt / tau)   (exact discretisation, stationary std
                                                                          sigma_d; tau = inf: constant offset)
    d_0     = sigma_d n_0                                               (drawn from the stationary law)

One module, two parameter sets: :func:`gps_params` (u-blox M8-class receiver) and :func:`mocap_params`
(Vicon-class motion capture: sub-millimetre white noise, no drift).
Noise per step (:data:`POSITION_NOISE_SIZE` = 6): ``[n_w (3), n_d (3)]``; reset: 3 (``n_0``); 1 uniform.
Reference for the Gauss-Markov error model: R. G. Brown, P. Y. C. Hwang, *Introduction to Random Signals and
Applied Kalman Filtering*, 4th ed., Wiley 2012, sec. 2.9 (first-order Gauss-Markov process) and ch. 9 (GPS).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import numpy as np

from sixdof.dynamics.backend import Array, check_array, namespace
from sixdof.dynamics.params import array_field, params_dataclass, require_nonnegative
from sixdof.dynamics.sensors.base import (
    constant_size,
    UNIFORM_SIZE,
    ChannelParams,
    ChannelState,
    SensorModel,
    channel_init,
    channel_step,
    check_dt,
    check_samples,
    init_samples,
    require_positive_or_inf,
)

__all__ = [
    "POSITION_NOISE_SIZE",
    "POSITION_INIT_NOISE_SIZE",
    "PositionParams",
    "PositionState",
    "gps_params",
    "mocap_params",
    "position_init",
    "position_step",
    "position_noise_size",
    "position_init_noise_size",
    "position_uniform_size",
    "POSITION",
]

POSITION_NOISE_SIZE = 6
POSITION_INIT_NOISE_SIZE = 3

# u-blox M8 (NEO-M8N) datasheet: horizontal position accuracy 2.5 m CEP (GPS). For a circular Gaussian
# CEP = sqrt(2 ln 2) sigma = 1.1774 sigma, so sigma_h = 2.12 m per horizontal axis; the vertical error is taken
# as twice the horizontal one (the usual GNSS VDOP/HDOP ratio).
_GPS_SIGMA_H = 2.5 / math.sqrt(2.0 * math.log(2.0))


@params_dataclass
class PositionParams:
    """Position sensor error model (per world axis). Defaults = :func:`gps_params`."""

    white_std: Any = array_field([0.1, 0.1, 0.2])  # white noise 1-sigma [m]
    drift_std: Any = array_field([_GPS_SIGMA_H, _GPS_SIGMA_H, 2.0 * _GPS_SIGMA_H])  # stationary drift 1-sigma [m]
    drift_tau: Any = 60.0  # drift correlation time [s] (inf: constant offset)
    channel: ChannelParams = dataclasses.field(default_factory=lambda: ChannelParams(rate_hz=10.0))

    def validate(self) -> None:
        require_nonnegative("white_std", self.white_std, "m")
        require_nonnegative("drift_std", self.drift_std, "m")
        require_positive_or_inf("drift_tau", self.drift_tau, "s")
        for n in ("white_std", "drift_std", "drift_tau"):
            shape = np.shape(getattr(self, n))
            if shape not in ((), (3,)):
                raise ValueError(f"parameter {n} must be a scalar or have shape (3,), got {shape}")


def gps_params(**overrides: Any) -> PositionParams:
    """GNSS receiver (u-blox M8-class).

    Stationary drift sigma from the M8 datasheet's 2.5 m CEP (see ``_GPS_SIGMA_H``), 0.1 m (horizontal) /
    0.2 m (vertical) white noise on top, drift correlation time 60 s (the default of the PX4 Gazebo GPS plugin,
    PX4-SITL_gazebo gps_plugin), 10 Hz navigation rate (M8 datasheet, max. update rate for single GNSS
    is 18 Hz; 10 Hz is the common PX4/ArduPilot configuration).
    """
    return dataclasses.replace(PositionParams(), **overrides)


def mocap_params(**overrides: Any) -> PositionParams:
    """Motion capture (Vicon-class): 0.5 mm white noise, no drift, 100 Hz.

    Merriaux et al., "A Study of Vicon System Positioning Performance", Sensors 17(7):1591, 2017, report static
    position noise well below 1 mm and dynamic errors of a few mm; 100 Hz is the rate used with the Crazyflie
    (Crazyswarm, Preiss et al., ICRA 2017).
    """
    base = PositionParams(
        white_std=np.full(3, 0.5e-3),
        drift_std=np.zeros(3),
        drift_tau=math.inf,
        channel=ChannelParams(rate_hz=100.0),
    )
    return dataclasses.replace(base, **overrides)


class PositionState(NamedTuple):
    drift: Array  # (3,) Gauss-Markov drift [m]
    channel: ChannelState


position_noise_size = constant_size(POSITION_NOISE_SIZE)
position_init_noise_size = constant_size(POSITION_INIT_NOISE_SIZE)
position_uniform_size = constant_size(UNIFORM_SIZE)


def position_init(params: PositionParams, noise: Array | None = None) -> PositionState:
    """Reset: drift ``sigma_d n_0`` from ``noise`` (3,) (``None``: zero drift)."""
    n0 = init_samples(noise, POSITION_INIT_NOISE_SIZE)
    xp = namespace(params, n0)
    return PositionState(drift=xp.asarray(params.drift_std) * n0, channel=channel_init(params.channel, (3,)))


def position_step(
    state: PositionState,
    position: Array,
    params: PositionParams,
    dt: Any,
    noise: Array,
    uniform: Array,
) -> tuple[PositionState, Array, Array]:
    """One step; ``position`` (3,) true world position [m]. Returns ``(state, p_m (3) [m], valid)``."""
    p = check_array("position", position, (3,))
    check_dt(dt)
    noise, uniform = check_samples(noise, POSITION_NOISE_SIZE, uniform)
    xp = namespace(state, p, params, dt, noise, uniform)
    p_m = p + state.drift + params.white_std * noise[0:3]
    a = xp.exp(-dt / xp.asarray(params.drift_tau, dtype=float))
    drift = a * state.drift + params.drift_std * xp.sqrt(1.0 - a * a) * noise[3:6]
    ch, out, valid = channel_step(state.channel, p_m, params.channel, dt, uniform[0])
    return PositionState(drift, ch), out, valid


POSITION = SensorModel(
    name="position",
    truth_names=("position",),
    measurement_shape=(3,),
    init=position_init,
    step=position_step,
    noise_size=position_noise_size,
    init_noise_size=position_init_noise_size,
    uniform_size=position_uniform_size,
    default_params=gps_params,
)

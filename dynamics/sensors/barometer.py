"""Barometric altimeter (quadcopter; ENU world, altitude = z up) [m].

International Standard Atmosphere troposphere (U.S. Standard Atmosphere 1976, eq. 33a, lapse rate L)::

    p(h)   = p0 (1 - L h / T0)^(g0 M / (R L))             h: geopotential altitude above MSL [m]
    h(p)   = (T0 / L) (1 - (p / p0)^(R L / (g0 M)))
    p_m    = Q(p(h_origin + z) + b_p + sigma_p n)          measured pressure (b_p turn-on offset)
    z_m    = h(p_m) - h_origin                              reported altitude above the world origin [m]

Noise per step: 1 std normal; reset: 1 (offset); 1 uniform per step.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

from sixdof.dynamics.backend import Array, check_array, namespace
from sixdof.dynamics.params import params_dataclass, require_nonnegative, require_positive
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
)
from sixdof.dynamics.sensors.depth import quantize

__all__ = [
    "BARO_NOISE_SIZE",
    "BARO_INIT_NOISE_SIZE",
    "BarometerParams",
    "BarometerState",
    "pressure_from_altitude",
    "altitude_from_pressure",
    "baro_init",
    "baro_step",
    "baro_noise_size",
    "baro_init_noise_size",
    "baro_uniform_size",
    "BAROMETER",
]

BARO_NOISE_SIZE = 1
BARO_INIT_NOISE_SIZE = 1


@params_dataclass
class BarometerParams:
    """Barometer. Defaults: Bosch BMP388 on the Crazyflie 2.1.

    Atmosphere: U.S. Standard Atmosphere 1976 (p0, T0, L, g0, M, R below). Sensor: BMP388 relative accuracy
    +-0.08 hPa (~ +-0.66 m, BMP388 datasheet BST-BMP388-DS001) used as the 1-sigma turn-on offset; 50 Hz output
    as read by the Crazyflie firmware (sensors_bmi088_bmp388.c: SENSORS_READ_BARO_HZ 50, 8x pressure
    oversampling). The white noise 1 Pa (~ 8 cm) is an engineering estimate of the filtered output, not a
    datasheet figure.
    """

    p0: float = 101325.0  # sea-level standard pressure [Pa]
    T0: float = 288.15  # sea-level standard temperature [K]
    lapse: float = 0.0065  # temperature lapse rate L [K/m]
    g0: float = 9.80665  # standard gravity [m/s^2]
    molar_mass: float = 0.0289644  # molar mass of dry air M [kg/mol]
    gas_constant: float = 8.3144598  # universal gas constant R [J/(mol K)]
    origin_altitude: float = 0.0  # altitude of the world origin above MSL [m]
    noise_std: float = 1.0  # white pressure noise 1-sigma [Pa]
    offset_std: float = 8.0  # turn-on pressure offset 1-sigma [Pa]
    resolution: float = 0.0  # quantisation step [Pa] (0 = off)
    channel: ChannelParams = dataclasses.field(default_factory=lambda: ChannelParams(rate_hz=50.0))

    def validate(self) -> None:
        for n, u in (("p0", "Pa"), ("T0", "K"), ("lapse", "K/m"), ("g0", "m/s^2"), ("molar_mass", "kg/mol"),
                     ("gas_constant", "J/(mol K)")):
            require_positive(n, getattr(self, n), u)
        require_nonnegative("noise_std", self.noise_std, "Pa")
        require_nonnegative("offset_std", self.offset_std, "Pa")
        require_nonnegative("resolution", self.resolution, "Pa")
        h_max = self.T0 / self.lapse
        if not -h_max < self.origin_altitude < h_max:
            raise ValueError(f"parameter origin_altitude must lie in (-T0/L, T0/L) = +-{h_max:g} m, "
                             f"got {self.origin_altitude:g}")


class BarometerState(NamedTuple):
    offset: Array  # () turn-on pressure offset [Pa]
    channel: ChannelState


def _exponent(params: BarometerParams) -> Array:
    return params.g0 * params.molar_mass / (params.gas_constant * params.lapse)


def pressure_from_altitude(h_msl: Array, params: BarometerParams) -> Array:
    """ISA pressure [Pa] at altitude ``h_msl`` [m above MSL]."""
    return params.p0 * (1.0 - params.lapse * h_msl / params.T0) ** _exponent(params)


def altitude_from_pressure(p: Array, params: BarometerParams) -> Array:
    """ISA altitude [m above MSL] for pressure ``p`` [Pa] (inverse of :func:`pressure_from_altitude`)."""
    return params.T0 / params.lapse * (1.0 - (p / params.p0) ** (1.0 / _exponent(params)))


baro_noise_size = constant_size(BARO_NOISE_SIZE)
baro_init_noise_size = constant_size(BARO_INIT_NOISE_SIZE)
baro_uniform_size = constant_size(UNIFORM_SIZE)


def baro_init(params: BarometerParams, noise: Array | None = None) -> BarometerState:
    """Reset: pressure offset ``offset_std * noise[0]`` (``None``: no offset)."""
    n0 = init_samples(noise, BARO_INIT_NOISE_SIZE)
    xp = namespace(params, n0)
    return BarometerState(offset=xp.asarray(params.offset_std * n0[0]), channel=channel_init(params.channel, ()))


def baro_step(
    state: BarometerState,
    altitude: Array,
    params: BarometerParams,
    dt: Any,
    noise: Array,
    uniform: Array,
) -> tuple[BarometerState, Array, Array]:
    """One step; ``altitude`` = true z [m, ENU up, above the world origin]. Returns ``(state, z_m, valid)``."""
    z = check_array("altitude", altitude, ())
    check_dt(dt)
    noise, uniform = check_samples(noise, BARO_NOISE_SIZE, uniform)
    xp = namespace(state, z, params, dt, noise, uniform)
    p = pressure_from_altitude(params.origin_altitude + z, params) + state.offset + params.noise_std * noise[0]
    p = quantize(xp.maximum(p, 1.0), params.resolution)
    z_m = altitude_from_pressure(p, params) - params.origin_altitude
    ch, out, valid = channel_step(state.channel, z_m, params.channel, dt, uniform[0])
    return BarometerState(state.offset, ch), out, valid


BAROMETER = SensorModel(
    name="barometer",
    truth_names=("altitude",),
    measurement_shape=(),
    init=baro_init,
    step=baro_step,
    noise_size=baro_noise_size,
    init_noise_size=baro_init_noise_size,
    uniform_size=baro_uniform_size,
    default_params=BarometerParams,
)

"""Depth from a pressure transducer (marine; NED world, depth = z_n positive down) [m].

Hydrostatic model (Fossen 2021 uses rho = 1026 kg/m^3, g = 9.81 m/s^2 for sea water)::

    p      = p_atm + rho g max(z, 0)                     true absolute pressure [Pa] (in air above the surface)
    p_m    = Q(sat(p + b_p + sigma_p n, 0, p_max))        measured pressure; b_p turn-on offset, Q quantiser
    z_m    = (p_m - p_atm_ref) / (rho g)                  reported depth [m]

``Q(p) = resolution * round(p / resolution)`` (``resolution = 0`` disables it). ``p_atm_ref`` is the surface
pressure the sensor's firmware subtracts (ArduSub/BlueOS zero the depth at power-up); a weather change makes
``p_atm != p_atm_ref`` and shows up as a depth offset. Noise per step: 1 std normal; reset: 1 (offset);
1 uniform per step.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

from sixdof.dynamics.backend import Array, check_array, namespace
from sixdof.dynamics.marine import GRAVITY, RHO_SEAWATER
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

__all__ = [
    "DEPTH_NOISE_SIZE",
    "DEPTH_INIT_NOISE_SIZE",
    "DepthParams",
    "DepthState",
    "pressure_from_depth",
    "depth_from_pressure",
    "quantize",
    "depth_init",
    "depth_step",
    "depth_noise_size",
    "depth_init_noise_size",
    "depth_uniform_size",
    "DEPTH",
]

DEPTH_NOISE_SIZE = 1
DEPTH_INIT_NOISE_SIZE = 1


@params_dataclass
class DepthParams:
    """Pressure depth sensor. Defaults: Blue Robotics Bar30 (TE MS5837-30BA) in sea water.

    MS5837-30BA datasheet (TE Connectivity, rev. C2 12/2019): range 0-30 bar, RMS resolution 0.2 mbar
    (= 20 Pa, "water depth resolution of 2 mm") at OSR 8192, conversion time ~18 ms per pressure/temperature
    pair at OSR 8192, hence the 25 Hz output rate.
    """

    rho: float = RHO_SEAWATER  # water density [kg/m^3] (sixdof.dynamics.marine)
    g: float = GRAVITY  # gravitational acceleration [m/s^2]
    p_atm: float = 101325.0  # true surface (atmospheric) pressure [Pa] (ISA sea level)
    p_atm_ref: float = 101325.0  # surface pressure assumed by the conversion [Pa]
    noise_std: float = 20.0  # white pressure noise 1-sigma [Pa] (0.2 mbar RMS resolution)
    offset_std: float = 0.0  # turn-on offset 1-sigma [Pa] (0: zeroed at the surface at power-up)
    resolution: float = 0.0  # quantisation step [Pa] (0 = off)
    p_max: float = 30e5  # full scale [Pa] (30 bar)
    channel: ChannelParams = dataclasses.field(default_factory=lambda: ChannelParams(rate_hz=25.0))

    def validate(self) -> None:
        require_positive("rho", self.rho, "kg/m^3")
        require_positive("g", self.g, "m/s^2")
        require_positive("p_atm", self.p_atm, "Pa")
        require_positive("p_atm_ref", self.p_atm_ref, "Pa")
        require_nonnegative("noise_std", self.noise_std, "Pa")
        require_nonnegative("offset_std", self.offset_std, "Pa")
        require_nonnegative("resolution", self.resolution, "Pa")
        require_positive("p_max", self.p_max, "Pa")


class DepthState(NamedTuple):
    offset: Array  # () turn-on pressure offset [Pa]
    channel: ChannelState


def pressure_from_depth(depth: Array, params: DepthParams) -> Array:
    """True absolute pressure [Pa] at depth ``z`` [m, positive down]; ``p_atm`` above the surface."""
    xp = namespace(depth, params)
    return params.p_atm + params.rho * params.g * xp.maximum(depth, 0.0)


def depth_from_pressure(pressure: Array, params: DepthParams) -> Array:
    """Depth [m] from absolute pressure [Pa] with the sensor's reference ``p_atm_ref``."""
    return (pressure - params.p_atm_ref) / (params.rho * params.g)


def quantize(x: Array, resolution: Array) -> Array:
    """``resolution * round(x / resolution)``; identity where ``resolution == 0``."""
    xp = namespace(x, resolution)
    res = xp.asarray(resolution, dtype=float)
    safe = xp.where(res > 0, res, 1.0)
    return xp.where(res > 0, xp.round(x / safe) * safe, x)


depth_noise_size = constant_size(DEPTH_NOISE_SIZE)
depth_init_noise_size = constant_size(DEPTH_INIT_NOISE_SIZE)
depth_uniform_size = constant_size(UNIFORM_SIZE)


def depth_init(params: DepthParams, noise: Array | None = None) -> DepthState:
    """Reset: pressure offset ``offset_std * noise[0]`` (``None``: no offset)."""
    n0 = init_samples(noise, DEPTH_INIT_NOISE_SIZE)
    xp = namespace(params, n0)
    return DepthState(offset=xp.asarray(params.offset_std * n0[0]), channel=channel_init(params.channel, ()))


def depth_step(
    state: DepthState,
    depth: Array,
    params: DepthParams,
    dt: Any,
    noise: Array,
    uniform: Array,
) -> tuple[DepthState, Array, Array]:
    """One step; ``depth`` = true z_n [m, NED, scalar]. Returns ``(state, depth_m [m, scalar], valid)``."""
    z = check_array("depth", depth, ())
    check_dt(dt)
    noise, uniform = check_samples(noise, DEPTH_NOISE_SIZE, uniform)
    xp = namespace(state, z, params, dt, noise, uniform)
    p = pressure_from_depth(z, params) + state.offset + params.noise_std * noise[0]
    p = quantize(xp.clip(p, 0.0, params.p_max), params.resolution)
    ch, out, valid = channel_step(state.channel, depth_from_pressure(p, params), params.channel, dt, uniform[0])
    return DepthState(state.offset, ch), out, valid


DEPTH = SensorModel(
    name="depth",
    truth_names=("depth",),
    measurement_shape=(),
    init=depth_init,
    step=depth_step,
    noise_size=depth_noise_size,
    init_noise_size=depth_init_noise_size,
    uniform_size=depth_uniform_size,
    default_params=DepthParams,
)

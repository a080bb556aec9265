"""Doppler velocity log (AUV/ROV): velocity over ground in body axes [m/s] (FRD), bottom-track mode.

Per axis i (DVL axes aligned with the body axes, at the body origin)::

    v_m,i = v_i + k_p v_i n_p,i + sigma_0 n_0,i          proportional (scale) + constant white noise

so the 1-sigma error per axis is ``sqrt((k_p v_i)^2 + sigma_0^2)``. The sample is invalid (no bottom lock; the
channel then holds the last value and reports ``valid = 0``) when the altitude above the seabed is outside
``[min_altitude, max_altitude]`` or the speed exceeds ``max_speed``.
Truth: ``v_body`` (3,) velocity of the body over the ground in body axes (``nu[0:3]`` of the marine state, which
sixdof keeps relative to the earth), ``altitude`` () height above the seabed [m].
Noise per step (:data:`DVL_NOISE_SIZE` = 6): ``[n_p (3), n_0 (3)]``; reset: none; 1 uniform per step.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

from sixdof.dynamics.backend import Array, check_array, namespace
from sixdof.dynamics.params import params_dataclass, require_nonnegative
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
    "DVL_NOISE_SIZE",
    "DVL_INIT_NOISE_SIZE",
    "DVLParams",
    "DVLState",
    "dvl_init",
    "dvl_step",
    "dvl_noise_size",
    "dvl_init_noise_size",
    "dvl_uniform_size",
    "DVL",
]

DVL_NOISE_SIZE = 6
DVL_INIT_NOISE_SIZE = 0


@params_dataclass
class DVLParams:
    """DVL error model. Defaults: Water Linked DVL A50 (standard edition), the BlueROV2's DVL.

    Water Linked DVL A50 documentation (waterlinked.github.io/docs/dvl/dvl-a50): bottom-lock altitude
    0.05-50 m, max velocity 2 m/s, +-0.1 cm/s long-term accuracy (taken as the constant term), ping rate
    4-26 Hz depending on altitude (5 Hz: range mode 1.5-14 m, docs.waterlinked.com/dvl/range-mode); the
    standard edition's 1 % velocity accuracy (vs 0.1 % for the performance edition, Blue Robotics forum
    "DVL-A50 Accuracy") is used as the proportional term.
    """

    scale_std: float = 0.01  # proportional noise k_p, 1-sigma [-]
    noise_std: float = 0.001  # constant noise sigma_0, 1-sigma [m/s]
    min_altitude: float = 0.05  # bottom lock lost below [m]
    max_altitude: float = 50.0  # bottom lock lost above [m]
    max_speed: float = 2.0  # tracking lost above this speed [m/s]
    channel: ChannelParams = dataclasses.field(default_factory=lambda: ChannelParams(rate_hz=5.0))

    def validate(self) -> None:
        require_nonnegative("scale_std", self.scale_std)
        require_nonnegative("noise_std", self.noise_std, "m/s")
        require_nonnegative("min_altitude", self.min_altitude, "m")
        require_positive_or_inf("max_altitude", self.max_altitude, "m")
        require_positive_or_inf("max_speed", self.max_speed, "m/s")
        if not self.max_altitude > self.min_altitude:
            raise ValueError(f"parameter max_altitude ({self.max_altitude:g} m) must exceed min_altitude "
                             f"({self.min_altitude:g} m)")


class DVLState(NamedTuple):
    channel: ChannelState


dvl_noise_size = constant_size(DVL_NOISE_SIZE)
dvl_init_noise_size = constant_size(DVL_INIT_NOISE_SIZE)
dvl_uniform_size = constant_size(UNIFORM_SIZE)


def dvl_init(params: DVLParams, noise: Array | None = None) -> DVLState:
    """Reset (no random initial state; ``noise`` must be ``None`` or empty)."""
    init_samples(noise, DVL_INIT_NOISE_SIZE)
    return DVLState(channel=channel_init(params.channel, (3,)))


def dvl_step(
    state: DVLState,
    v_body: Array,
    altitude: Array,
    params: DVLParams,
    dt: Any,
    noise: Array,
    uniform: Array,
) -> tuple[DVLState, Array, Array]:
    """One step; returns ``(state, v_m (3) [m/s, body], valid)``. See the module docstring."""
    v = check_array("v_body", v_body, (3,))
    alt = check_array("altitude", altitude, ())
    check_dt(dt)
    noise, uniform = check_samples(noise, DVL_NOISE_SIZE, uniform)
    xp = namespace(state, v, alt, params, dt, noise, uniform)
    v_m = v + params.scale_std * v * noise[0:3] + params.noise_std * noise[3:6]
    lock = (alt >= params.min_altitude) & (alt <= params.max_altitude) \
        & (xp.sum(v * v) <= xp.asarray(params.max_speed, dtype=float) ** 2)
    ch, out, valid = channel_step(state.channel, v_m, params.channel, dt, uniform[0], xp.where(lock, 1.0, 0.0))
    return DVLState(ch), out, valid


DVL = SensorModel(
    name="dvl",
    truth_names=("v_body", "altitude"),
    measurement_shape=(3,),
    init=dvl_init,
    step=dvl_step,
    noise_size=dvl_noise_size,
    init_noise_size=dvl_init_noise_size,
    uniform_size=dvl_uniform_size,
    default_params=DVLParams,
)

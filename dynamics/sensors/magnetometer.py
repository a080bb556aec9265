"""3-axis magnetometer with hard/soft-iron distortion and a tilt-compensated heading output.

Field model (body axes, uT)::

    m_m = sat(S_soft (R(q)^T m_world) + b_hard + sigma n)

Heading: de-rotate the measured field by roll and pitch, ``m_h = Ry(theta) Rx(phi) m_m``, which for an
undistorted, noise-free field equals ``Rz(psi)^T m_world``; hence (Fossen 2021 zyx angles, any world frame)::

    psi_m = atan2(m_world,y, m_world,x) - atan2(m_h,y, m_h,x)        wrapped to (-pi, pi]

In NED this is the familiar ``psi = D + atan2(-m_h,y, m_h,x)`` with declination D; in ENU the same formula gives
the zyx yaw measured from East. Roll and pitch for the tilt compensation come from the true attitude ``q`` unless
an attitude estimate ``q_tilt`` is passed to :func:`mag_step` (then heading errors from a wrong tilt show up as
in a real AHRS). The heading is computed from the *measured* field, so soft/hard iron and noise corrupt it.

Measurement layout (4,): ``[m_x, m_y, m_z (uT, body), psi_m (rad)]``. Noise per step: 3 std normals; reset:
none; 1 uniform per step.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import numpy as np

from sixdof.dynamics.backend import Array, check_array, namespace
from sixdof.dynamics.params import array_field, params_dataclass, require_nonnegative
from sixdof.dynamics.rotations import quat_to_euler, quat_to_rotmat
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
    "MAG_NOISE_SIZE",
    "MAG_INIT_NOISE_SIZE",
    "ZURICH_FIELD",
    "earth_field",
    "MagnetometerParams",
    "MagnetometerState",
    "mag_params_marine",
    "mag_params_quad",
    "mag_heading",
    "mag_init",
    "mag_step",
    "mag_noise_size",
    "mag_init_noise_size",
    "mag_uniform_size",
    "MAGNETOMETER",
]

MAG_NOISE_SIZE = 3
MAG_INIT_NOISE_SIZE = 0

# Earth field at Zurich (47.38 N, 8.54 E), World Magnetic Model values as tabulated by PX4
# (src/lib/world_magnetic_model/geo_magnetic_tables.hpp): total intensity 48.1 uT, inclination 63.2 deg (down),
# declination 2.6 deg (east).
ZURICH_FIELD = {"total_ut": 48.1, "inclination_deg": 63.2, "declination_deg": 2.6}


def earth_field(total_ut: float, inclination_deg: float, declination_deg: float, frame: str = "NED") -> np.ndarray:
    """Earth field vector [uT] in the world frame from total intensity F, inclination I and declination D.

    NED: ``[F cos I cos D, F cos I sin D, F sin I]`` (WMM X, Y, Z; Chulliat et al. 2020, sec. 1.1);
    ENU: ``[F cos I sin D, F cos I cos D, -F sin I]``.
    """
    inc, dec = math.radians(inclination_deg), math.radians(declination_deg)
    n, e, d = total_ut * math.cos(inc) * math.cos(dec), total_ut * math.cos(inc) * math.sin(dec), \
        total_ut * math.sin(inc)
    if frame.upper() == "NED":
        return np.array([n, e, d])
    if frame.upper() == "ENU":
        return np.array([e, n, -d])
    raise ValueError(f"frame must be 'NED' or 'ENU', got {frame!r}")


@params_dataclass
class MagnetometerParams:
    """Magnetometer. Defaults: ST LIS3MDL (+-4 gauss, ultra-high-performance mode) in the Zurich field, NED.

    LIS3MDL datasheet (ST DocID024204): RMS noise 3.2 mgauss = 0.32 uT (X/Y axes, +-4 gauss, UHP), full scale
    +-4 gauss = +-400 uT. 20 Hz output: the Crazyflie firmware's magnetometer read rate
    (sensors_bmi088_bmp388.c: SENSORS_READ_MAG_HZ 20).
    """

    field_world: Any = array_field(earth_field(**ZURICH_FIELD, frame="NED"))  # m_world [uT]
    soft_iron: Any = array_field(np.eye(3))  # S_soft [-]
    hard_iron: Any = array_field([0.0, 0.0, 0.0])  # b_hard, body axes [uT]
    noise_std: Any = 0.32  # white noise 1-sigma per axis [uT]
    range_ut: Any = 400.0  # saturation [uT]
    channel: ChannelParams = dataclasses.field(default_factory=lambda: ChannelParams(rate_hz=20.0))

    def validate(self) -> None:
        fw = np.asarray(self.field_world, dtype=np.float64)
        if fw.shape != (3,) or not np.all(np.isfinite(fw)):
            raise ValueError(f"parameter field_world must be a finite (3,) vector [uT], got {fw.tolist()}")
        if np.hypot(fw[0], fw[1]) <= 0:
            raise ValueError("parameter field_world has no horizontal component: heading is undefined")
        s = np.asarray(self.soft_iron, dtype=np.float64)
        if s.shape != (3, 3) or not np.all(np.isfinite(s)):
            raise ValueError(f"parameter soft_iron must be a finite 3x3 matrix, got shape {s.shape}")
        if abs(np.linalg.det(s)) < 1e-9:
            raise ValueError(f"parameter soft_iron must be non-singular, det = {np.linalg.det(s):.3g}")
        hi = np.asarray(self.hard_iron, dtype=np.float64)
        if hi.shape != (3,) or not np.all(np.isfinite(hi)):
            raise ValueError(f"parameter hard_iron must be a finite (3,) vector [uT], got {hi.tolist()}")
        require_nonnegative("noise_std", self.noise_std, "uT")
        require_positive_or_inf("range_ut", self.range_ut, "uT")


def mag_params_marine(**overrides: Any) -> MagnetometerParams:
    """Defaults with the field in NED (marine craft)."""
    return dataclasses.replace(MagnetometerParams(), **overrides)


def mag_params_quad(**overrides: Any) -> MagnetometerParams:
    """Defaults with the field in ENU (quadcopters)."""
    base = MagnetometerParams(field_world=earth_field(**ZURICH_FIELD, frame="ENU"))
    return dataclasses.replace(base, **overrides)


class MagnetometerState(NamedTuple):
    channel: ChannelState


mag_noise_size = constant_size(MAG_NOISE_SIZE)
mag_init_noise_size = constant_size(MAG_INIT_NOISE_SIZE)
mag_uniform_size = constant_size(UNIFORM_SIZE)


def mag_heading(m_body: Array, phi: Array, theta: Array, field_world: Array) -> Array:
    """Tilt-compensated heading [rad] in (-pi, pi] from a body-frame field and roll ``phi`` / pitch ``theta``."""
    xp = namespace(m_body, phi, theta, field_world)
    cf, sf = xp.cos(phi), xp.sin(phi)
    ct, st = xp.cos(theta), xp.sin(theta)
    mhx = ct * m_body[0] + st * (sf * m_body[1] + cf * m_body[2])
    mhy = cf * m_body[1] - sf * m_body[2]
    # angle(f) - angle(m_h) of the horizontal field f and the levelled measurement m_h, wrapped: one atan2 of
    # (m_h x f, m_h . f) instead of two atan2 and a wrap (XLA:CPU runs atan2 as scalar code)
    f0, f1 = field_world[0], field_world[1]
    return xp.arctan2(mhx * f1 - mhy * f0, mhx * f0 + mhy * f1)


def mag_init(params: MagnetometerParams, noise: Array | None = None) -> MagnetometerState:
    """Reset (no random initial state)."""
    init_samples(noise, MAG_INIT_NOISE_SIZE)
    return MagnetometerState(channel=channel_init(params.channel, (4,)))


def mag_step(
    state: MagnetometerState,
    q: Array,
    params: MagnetometerParams,
    dt: Any,
    noise: Array,
    uniform: Array,
    q_tilt: Array | None = None,
) -> tuple[MagnetometerState, Array, Array]:
    """One step; ``q`` (4,) true attitude (body -> world). Returns ``(state, [m (3) uT, psi_m rad], valid)``.

    ``q_tilt`` (4,), optional: attitude whose roll/pitch are used for tilt compensation (default: ``q``).
    """
    q = check_array("q", q, (4,))
    qt = q if q_tilt is None else check_array("q_tilt", q_tilt, (4,))
    check_dt(dt)
    noise, uniform = check_samples(noise, MAG_NOISE_SIZE, uniform)
    xp = namespace(state, q, qt, params, dt, noise, uniform)
    m_body = quat_to_rotmat(q).T @ xp.asarray(params.field_world)
    m = xp.asarray(params.soft_iron) @ m_body + params.hard_iron + params.noise_std * noise
    m = xp.clip(m, -xp.asarray(params.range_ut), xp.asarray(params.range_ut))
    eul = quat_to_euler(qt)
    psi = mag_heading(m, eul[0], eul[1], params.field_world)
    raw = xp.concatenate([m, psi[None]])
    ch, out, valid = channel_step(state.channel, raw, params.channel, dt, uniform[0])
    return MagnetometerState(ch), out, valid


MAGNETOMETER = SensorModel(
    name="magnetometer",
    truth_names=("q",),
    measurement_shape=(4,),
    init=mag_init,
    step=mag_step,
    noise_size=mag_noise_size,
    init_noise_size=mag_init_noise_size,
    uniform_size=mag_uniform_size,
    default_params=mag_params_marine,
)

"""Strapdown IMU: 3-axis gyroscope [rad/s] and accelerometer (specific force) [m/s^2] in body axes.

Per axis, at loop step k with step ``dt`` (Kalibr / Trawny-Roumeliotis continuous-time model, discretised)::

    omega_m = sat(omega + b_g,k + (N_g / sqrt(dt_s)) n_g + A_g sin(phi_k))
    f_m     = sat(f     + b_a,k + (N_a / sqrt(dt_s)) n_a + A_a sin(phi_k))
    b_k+1   = b_k + K sqrt(dt) n_b              (bias random walk, K in unit/s/sqrt(Hz))
    b_0     = sigma_0 n_0                      (turn-on bias, from the reset samples)
    phi_k+1 = phi_k + 2 pi f_vib dt  (mod 2 pi) (vibration phase, deterministic, kept in the state)

``N`` is the white-noise density [unit/sqrt(Hz)], ``dt_s = max(dt, 1/f_s)`` the sample interval (the loop step,
or the sensor's own sample period when ``channel.rate_hz`` is below the loop rate), ``sat`` clips to
``+-range``. Truth inputs:

* ``omega_body`` (3,): angular velocity of the body w.r.t. the inertial (world) frame, body axes [rad/s];
* ``specific_force_body`` (3,): ``f = a_body - g_body`` [m/s^2], the quantity an accelerometer senses, where
  ``a_body = R^T p_ddot`` is the inertial acceleration of the IMU point in body axes and ``g_body = R^T g_world``
  (NED: ``g_world = [0, 0, +g]``; ENU: ``[0, 0, -g]``). At rest it reads ``-g_body`` (1 g "up").
  :func:`specific_force` computes it from the state and its derivative.

Measurement layout (6,): ``[omega_m (3), f_m (3)]``; both share one output channel (rate, latency, dropout).
Noise per step (:data:`IMU_NOISE_SIZE` = 12 std normals): ``[n_g white (3), n_a white (3), n_g walk (3),
n_a walk (3)]``; reset (:data:`IMU_INIT_NOISE_SIZE` = 6): ``[n_g0 (3), n_a0 (3)]``; 1 uniform per step.

References: J. Rehder et al., "Extending kalibr: Calibrating the extrinsics of multiple IMUs and of individual
axes", ICRA 2016, and the Kalibr wiki "IMU Noise Model" (discretisation sigma_d = N/sqrt(dt),
sigma_bd = K sqrt(dt)); N. Trawny, S. Roumeliotis, "Indirect Kalman filter for 3D attitude estimation",
TR 2005-002, Univ. Minnesota, sec. 3.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import numpy as np

from sixdof.dynamics.backend import Array, check_array, namespace
from sixdof.dynamics.params import array_field, params_dataclass, require_nonnegative
from sixdof.dynamics.rotations import cross, quat_to_rotmat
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
    sample_interval,
)

__all__ = [
    "IMU_NOISE_SIZE",
    "IMU_INIT_NOISE_SIZE",
    "IMUParams",
    "IMUState",
    "bmi088_params",
    "adis16448_params",
    "imu_init",
    "imu_step",
    "imu_noise_size",
    "imu_init_noise_size",
    "imu_uniform_size",
    "specific_force",
    "IMU",
]

IMU_NOISE_SIZE = 12
IMU_INIT_NOISE_SIZE = 6

_DEG = math.pi / 180.0
_G0 = 9.80665  # standard gravity [m/s^2] (for datasheet values in g)


def _vec3(v: Any) -> Any:
    return array_field([v, v, v])


@params_dataclass
class IMUParams:
    """IMU error model; vectors are per body axis. Defaults: Bosch BMI088 as configured on the Crazyflie 2.1
    (see :func:`bmi088_params` for the sources)."""

    gyro_noise_density: Any = _vec3(0.014 * _DEG)  # N_g [rad/s/sqrt(Hz)]
    gyro_random_walk: Any = _vec3(4.0e-6)  # K_g [rad/s^2/sqrt(Hz)]
    gyro_bias_std: Any = _vec3(1.0 * _DEG)  # turn-on bias 1-sigma [rad/s]
    gyro_range: Any = _vec3(2000.0 * _DEG)  # saturation [rad/s]
    accel_noise_density: Any = _vec3(175e-6 * _G0)  # N_a [m/s^2/sqrt(Hz)]
    accel_random_walk: Any = _vec3(2.0e-4)  # K_a [m/s^3/sqrt(Hz)]
    accel_bias_std: Any = _vec3(20e-3 * _G0)  # turn-on bias 1-sigma [m/s^2]
    accel_range: Any = _vec3(24.0 * _G0)  # saturation [m/s^2]
    vibration_freq_hz: float = 0.0  # vibration frequency [Hz] (0 = off)
    vibration_gyro_amp: Any = _vec3(0.0)  # vibration amplitude on the gyro [rad/s]
    vibration_accel_amp: Any = _vec3(0.0)  # vibration amplitude on the accelerometer [m/s^2]
    vibration_phase0: float = 0.0  # vibration phase at reset [rad]
    channel: ChannelParams = dataclasses.field(default_factory=lambda: ChannelParams(rate_hz=1000.0))

    def validate(self) -> None:
        for n in ("gyro_noise_density", "gyro_random_walk", "gyro_bias_std", "accel_noise_density",
                  "accel_random_walk", "accel_bias_std", "vibration_freq_hz"):
            require_nonnegative(n, getattr(self, n))
        require_positive_or_inf("gyro_range", self.gyro_range, "rad/s")
        require_positive_or_inf("accel_range", self.accel_range, "m/s^2")
        for n in ("vibration_gyro_amp", "vibration_accel_amp", "vibration_phase0"):
            if not np.all(np.isfinite(np.asarray(getattr(self, n), dtype=np.float64))):
                raise ValueError(f"parameter {n} must be finite")
        for n in ("gyro_noise_density", "gyro_random_walk", "gyro_bias_std", "gyro_range", "accel_noise_density",
                  "accel_random_walk", "accel_bias_std", "accel_range", "vibration_gyro_amp",
                  "vibration_accel_amp"):
            shape = np.shape(getattr(self, n))
            if shape not in ((), (3,)):
                raise ValueError(f"parameter {n} must be a scalar or have shape (3,), got {shape}")


def bmi088_params(**overrides: Any) -> IMUParams:
    """Bosch BMI088 on the Crazyflie 2.1 (quadcopter default).

    * gyro noise density 0.014 deg/s/sqrt(Hz) (BMI088 datasheet BST-BMI088-DS001, gyro spec table; confirmed
      by Bosch Sensortec support, community.bosch-sensortec.com thread 18011), zero-rate offset +-1 deg/s typ.
      (same source) taken as the 1-sigma turn-on bias;
    * accelerometer noise density 175 ug/sqrt(Hz) and zero-g offset 20 mg typ. (BMI088 datasheet, accel spec
      table);
    * ranges +-2000 deg/s and +-24 g, sample rate 1 kHz as set by the Crazyflie firmware
      (bitcraze/crazyflie-firmware src/hal/src/sensors_bmi088_bmp388.c: BMI088_GYRO_RANGE_2000_DPS,
      BMI088_ACCEL_RANGE_24G, SENSORS_READ_RATE_HZ 1000);
    * bias random walks are not specified by the datasheet: K_g = 4e-6 rad/s^2/sqrt(Hz) and
      K_a = 2e-4 m/s^3/sqrt(Hz) are Kalibr's example values for the ADIS16448 (Kalibr wiki, "yaml formats",
      as quoted in ethz-asl/kalibr issue #63), an upper-end MEMS figure.
    """
    return dataclasses.replace(IMUParams(), **overrides)


def adis16448_params(**overrides: Any) -> IMUParams:
    """Analog Devices ADIS16448 (the Kalibr reference IMU; a common AUV/ROV MEMS IMU).

    Noise densities from the ADIS16448 datasheet (rate noise density 0.0135 deg/s/sqrt(Hz), accelerometer
    noise density 0.23 mg/sqrt(Hz), as quoted in ethz-asl/kalibr issue #63); ranges +-1000 deg/s and +-18 g
    (datasheet); random walks from Kalibr's ADIS16448 example (K_g = 4e-6 rad/s^2/sqrt(Hz),
    K_a = 2e-4 m/s^3/sqrt(Hz), same source). Turn-on biases are set to zero: the ADIS16448 is factory
    calibrated over temperature and the user normally removes the residual with its offset registers.
    Output rate 819.2 Hz (datasheet, internal sample rate).
    """
    base = IMUParams(
        gyro_noise_density=np.full(3, 0.0135 * _DEG),
        gyro_random_walk=np.full(3, 4.0e-6),
        gyro_bias_std=np.zeros(3),
        gyro_range=np.full(3, 1000.0 * _DEG),
        accel_noise_density=np.full(3, 0.23e-3 * _G0),
        accel_random_walk=np.full(3, 2.0e-4),
        accel_bias_std=np.zeros(3),
        accel_range=np.full(3, 18.0 * _G0),
        channel=ChannelParams(rate_hz=819.2),
    )
    return dataclasses.replace(base, **overrides)


class IMUState(NamedTuple):
    gyro_bias: Array  # (3,) current gyro bias [rad/s]
    accel_bias: Array  # (3,) current accelerometer bias [m/s^2]
    vib_phase: Array  # () vibration phase [rad]
    channel: ChannelState


imu_noise_size = constant_size(IMU_NOISE_SIZE, "Standard normals per step: 12.")
imu_init_noise_size = constant_size(IMU_INIT_NOISE_SIZE, "Standard normals at reset (turn-on biases): 6.")
imu_uniform_size = constant_size(UNIFORM_SIZE, "Uniform samples per step: 1 (dropout).")


def imu_init(params: IMUParams, noise: Array | None = None) -> IMUState:
    """Reset: turn-on biases ``b_0 = sigma_0 n_0`` from ``noise`` (6,) (``None``: zero biases)."""
    n0 = init_samples(noise, IMU_INIT_NOISE_SIZE)
    xp = namespace(params, n0)
    return IMUState(
        gyro_bias=xp.asarray(params.gyro_bias_std) * n0[0:3],
        accel_bias=xp.asarray(params.accel_bias_std) * n0[3:6],
        vib_phase=xp.asarray(params.vibration_phase0, dtype=float) * xp.ones(()),
        channel=channel_init(params.channel, (6,)),
    )


def imu_step(
    state: IMUState,
    omega_body: Array,
    specific_force_body: Array,
    params: IMUParams,
    dt: Any,
    noise: Array,
    uniform: Array,
) -> tuple[IMUState, Array, Array]:
    """One IMU step; returns ``(state, [omega_m (3) rad/s, f_m (3) m/s^2], valid)``. See the module docstring."""
    omega = check_array("omega_body", omega_body, (3,))
    f = check_array("specific_force_body", specific_force_body, (3,))
    check_dt(dt)
    noise, uniform = check_samples(noise, IMU_NOISE_SIZE, uniform)
    xp = namespace(state, omega, f, params, dt, noise, uniform)

    sqrt_dts = xp.sqrt(sample_interval(params.channel, dt))
    vib = xp.sin(state.vib_phase)
    gyro = omega + state.gyro_bias + params.gyro_noise_density / sqrt_dts * noise[0:3] \
        + params.vibration_gyro_amp * vib
    accel = f + state.accel_bias + params.accel_noise_density / sqrt_dts * noise[3:6] \
        + params.vibration_accel_amp * vib
    gyro = xp.clip(gyro, -xp.asarray(params.gyro_range), xp.asarray(params.gyro_range))
    accel = xp.clip(accel, -xp.asarray(params.accel_range), xp.asarray(params.accel_range))

    sqrt_dt = xp.sqrt(xp.asarray(dt, dtype=float))
    new_gyro_bias = state.gyro_bias + params.gyro_random_walk * sqrt_dt * noise[6:9]
    new_accel_bias = state.accel_bias + params.accel_random_walk * sqrt_dt * noise[9:12]
    new_phase = xp.mod(state.vib_phase + 2.0 * math.pi * params.vibration_freq_hz * dt, 2.0 * math.pi)

    ch, out, valid = channel_step(state.channel, xp.concatenate([gyro, accel]), params.channel, dt, uniform[0])
    return IMUState(new_gyro_bias, new_accel_bias, new_phase, ch), out, valid


def specific_force(
    q: Array,
    v_body: Array,
    omega_body: Array,
    v_body_dot: Array,
    omega_body_dot: Array,
    g_world: Array,
    r_imu: Array | None = None,
) -> Array:
    """True specific force at the IMU, body axes [m/s^2]: ``f = a_imu - R(q)^T g_world``.

    ``v_body``/``v_body_dot`` are the body-frame velocity of the body origin and its time derivative as
    integrated by the vehicle (``nu_dot``), so the inertial acceleration of the origin is
    ``a_o = v_dot + omega x v`` (Fossen 2021, eq. 3.16 applied to a non-rotating world frame); at a lever arm
    ``r_imu`` [m, body] ``a_imu = a_o + omega_dot x r + omega x (omega x r)``. ``g_world`` is gravity in the world
    frame (NED ``[0, 0, g]``, ENU ``[0, 0, -g]``).
    """
    xp = namespace(q, v_body, omega_body, v_body_dot, omega_body_dot, g_world, r_imu)
    q = check_array("q", q, (4,))
    v = check_array("v_body", v_body, (3,))
    w = check_array("omega_body", omega_body, (3,))
    vd = check_array("v_body_dot", v_body_dot, (3,))
    wd = check_array("omega_body_dot", omega_body_dot, (3,))
    g = check_array("g_world", g_world, (3,))
    a = vd + cross(w, v)
    if r_imu is not None:
        r = check_array("r_imu", r_imu, (3,))
        a = a + cross(wd, r) + cross(w, cross(w, r))
    return a - quat_to_rotmat(q).T @ g


IMU = SensorModel(
    name="imu",
    truth_names=("omega_body", "specific_force_body"),
    measurement_shape=(6,),
    init=imu_init,
    step=imu_step,
    noise_size=imu_noise_size,
    init_noise_size=imu_init_noise_size,
    uniform_size=imu_uniform_size,
    default_params=bmi088_params,
)

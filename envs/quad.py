"""Quadcopter tasks: ``QuadHover-v0``, ``QuadWaypoint-v0`` and ``QuadTrack-v0`` (Crazyflie 2.x by default).

One functional :class:`QuadTask` serves all three (``mode`` = "hover", "waypoint" or "track"); the env
classes below are thin shells whose docstrings are the user manual. Frames: ENU world, FLU body.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import numpy as np

from sixdof.dynamics import quadcopter as qd
from sixdof.dynamics.actuators import ActuatorParams, ActuatorState, actuator_init
from sixdof.dynamics.actuators import actuator_stage_outputs, check_actuator_sampling, stage_mean
from sixdof.dynamics.backend import Array, matvec, namespace, stack
from sixdof.dynamics.battery import BatteryParams, battery_step, crazyflie_battery, iris_battery
from sixdof.dynamics.disturbances.wind import (
    WIND_NOISE_SIZE,
    DrydenDiscretization,
    WindParams,
    WindState,
    dryden_discretization,
    wind_init,
    wind_step,
    wind_velocity,
)
from sixdof.dynamics.mixer import rotor_speeds_from_wrench
from sixdof.dynamics.params import params_dataclass, require_nonnegative, require_positive, static_field
from sixdof.dynamics.rotations import euler_to_quat, quat_multiply, quat_to_rotmat
from sixdof.dynamics.sensors.imu import IMU_INIT_NOISE_SIZE, IMU_NOISE_SIZE, IMUParams, IMUState, bmi088_params, imu_init, imu_step
from sixdof.dynamics.sensors.position import (
    POSITION_INIT_NOISE_SIZE,
    POSITION_NOISE_SIZE,
    PositionParams,
    PositionState,
    mocap_params,
    position_init,
    position_step,
)
from sixdof.envs.common import Samples, repeat, tracking_reward
from sixdof.envs.core import NoiseSizes, StepResult
from sixdof.envs.shell import RESET_OPTIONS_DOC, SixDofEnv, env_initializers
from sixdof.envs.vector_shell import SixDofVectorEnv

__all__ = [
    "QuadTaskParams",
    "QuadTask",
    "QuadHoverEnv",
    "QuadHoverVectorEnv",
    "QuadWaypointEnv",
    "QuadWaypointVectorEnv",
    "QuadTrackEnv",
    "QuadTrackVectorEnv",
]

N_WAYPOINTS = 4
OBS_SIZE = 25
INFO_KEYS = ("position_error", "velocity_error", "in_tolerance", "power", "waypoint_index", "crashed",
             "out_of_bounds", "flipped", "success", "battery_voltage")


@params_dataclass
class QuadTaskParams:
    """Everything a quadcopter episode depends on (a pytree; ``randomize`` paths start here).

    Vehicle, motors, wind and sensors are nested parameter sets; the task fields are in SI units.
    """

    vehicle: qd.QuadParams = dataclasses.field(default_factory=qd.crazyflie)
    motor: ActuatorParams = None  # type: ignore[assignment]  # rotor-speed actuator; default from vehicle
    battery: BatteryParams = None  # type: ignore[assignment]  # default from the vehicle (see default_battery)
    wind: WindParams = dataclasses.field(default_factory=lambda: WindParams(turbulence="direct",
                                                                             sigma=np.array([0.15, 0.15, 0.08]),
                                                                             length_scale=np.array([5.0, 5.0, 2.5]),
                                                                             altitude=1.0, airspeed=1.0))
    imu: IMUParams = dataclasses.field(default_factory=bmi088_params)
    position: PositionParams = dataclasses.field(default_factory=mocap_params)
    wind_speed_max: float = 0.5  # m/s, mean wind speed drawn U(0, max) at reset, direction U(0, 2 pi)
    velocity_noise_std: float = 0.02  # m/s, state-estimator velocity error (Crazyflie EKF-class)
    attitude_noise_std: float = 0.01  # rad, state-estimator attitude error per axis
    target_box: Any = (1.0, 1.0, 0.5)  # m, half-extent of the hover/waypoint target box around (0, 0, z0)
    target_height: float = 1.0  # m, z0
    start_offset: float = 0.5  # m, initial position offset from the target, per axis U(-s, s)
    start_tilt: float = 0.3  # rad, initial roll/pitch U(-s, s)
    start_speed: float = 0.3  # m/s, initial velocity per axis U(-s, s)
    start_rate: float = 1.0  # rad/s, initial body rate per axis U(-s, s)
    tolerance: float = 0.1  # m, "in tolerance" radius; also the waypoint acceptance radius x 1.5
    bound: float = 3.0  # m, episode ends when farther than this from the target
    track_radius: float = 0.8  # m, figure-8 half-width (track mode)
    track_period: float = 8.0  # s, figure-8 period (track mode)
    max_rate_cmd: float = 6.0  # rad/s, body-rate command at |a| = 1 (ctbr control)
    rate_gain: float = 20.0  # 1/s, proportional gain of the ctbr inner body-rate loop
    crash_penalty: float = 10.0  # subtracted once on crash / out of bounds / flip
    success_bonus: float = 10.0  # added once when the last waypoint is reached
    battery_soc0: float = 1.0  # -, battery state of charge at reset (1 = full)
    dt: float = static_field(0.01)  # s, control period (100 Hz, the Crazyflie's position-loop rate)
    substeps: int = static_field(1)  # RK4 physics substeps per control period (10 ms each)
    actuator_sampling: str = static_field("stages")  # motor lag output at the RK4 stage times ("end": held)
    mode: str = static_field("hover")
    control: str = static_field("rotor_speeds")
    sensor_noise: bool = static_field(True)
    motor_lag: bool = static_field(True)
    wind_on: bool = static_field(True)

    def __post_init__(self) -> None:
        if self.motor is None:
            v = self.vehicle
            object.__setattr__(self, "motor", ActuatorParams(tau=np.full(4, float(v.motor_tau)), u_min=float(v.w_min),
                                                             u_max=float(v.w_max), lag=self.motor_lag))
        if self.battery is None:
            object.__setattr__(self, "battery", default_battery(self.vehicle))

    def validate(self) -> None:
        if self.mode not in ("hover", "waypoint", "track"):
            raise ValueError(f"mode must be 'hover', 'waypoint' or 'track', got {self.mode!r}")
        if self.control not in ("rotor_speeds", "ctbr"):
            raise ValueError(f"control must be 'rotor_speeds' or 'ctbr', got {self.control!r}")
        require_positive("dt", self.dt, "s")
        if int(self.substeps) < 1:
            raise ValueError(f"substeps must be >= 1, got {self.substeps}")
        check_actuator_sampling(self.actuator_sampling)
        for n in ("wind_speed_max", "velocity_noise_std", "attitude_noise_std", "start_offset", "start_tilt",
                  "start_speed", "start_rate"):
            require_nonnegative(n, getattr(self, n))
        soc0 = float(self.battery_soc0)
        if not 0.0 <= soc0 <= 1.0:
            raise ValueError(f"battery_soc0 must be a state of charge in [0, 1], got {soc0:g}")
        for n in ("tolerance", "bound", "track_radius", "track_period", "max_rate_cmd", "rate_gain"):
            require_positive(n, getattr(self, n))


def default_battery(vehicle: qd.QuadParams) -> BatteryParams:
    """The battery of a named vehicle: the Iris 3S 5100 mAh pack for "iris", else the Crazyflie 1S 250 mAh."""
    return iris_battery() if vehicle.name == "iris" else crazyflie_battery()


class QuadState(NamedTuple):
    x: Array  # (13,) rigid-body state (ENU/FLU)
    motor: ActuatorState
    wind: WindState
    wind_mean: Array  # (3,) mean wind of this episode [m/s, ENU]
    imu: IMUState
    position: PositionState
    gyro: Array  # (3,) last gyro measurement [rad/s]
    p_meas: Array  # (3,) last position measurement [m]
    waypoints: Array  # (N_WAYPOINTS, 3) [m]; hover: all equal the target
    wp_index: Array  # index of the active waypoint
    track_phase: Array  # rad (track mode)
    prev_action: Array  # (4,)
    time: Array  # s since reset
    soc: Array  # battery state of charge [0, 1]
    wind_matrices: DrydenDiscretization  # the turbulence filter's one-step matrices at the nominal airspeed and
    #                                      altitude, computed once at reset (parameter-derived, not per step)


class QuadTask:
    """Functional core of the quadcopter tasks (see the env docstrings for the manual)."""

    action_size = 4
    obs_size = OBS_SIZE
    info_keys = INFO_KEYS
    constants_field = "wind_matrices"  # the state field that :meth:`constants` rebuilds from the params (see Task)
    vehicle_derived = ("motor", "battery")  # rebuilt from the vehicle when only vehicle params are given

    def __init__(self, mode: str = "hover", vehicle: str = "crazyflie", control: str = "rotor_speeds",
                 dt: float = 0.01, substeps: int = 1, sensor_noise: bool = True, motor_lag: bool = True,
                 wind: bool = True, wind_speed: float = 0.5, turbulence_sigma: float | None = None,
                 gust_amplitude: float = 0.0, gust_start: float = 2.0, gust_duration: float = 1.0,
                 sensor_latency_steps: int = 0, observe_rotors: bool = False, **overrides: Any):
        if not isinstance(vehicle, str):
            raise ValueError(f"vehicle must be a vehicle name ('crazyflie' or 'iris'), got a {type(vehicle).__name__}; "
                             "pass vehicle parameters (a QuadParams, with or without effects) as params= instead")
        self.config = dict(mode=mode, vehicle=vehicle, control=control,
                           dt=dt, substeps=substeps, sensor_noise=sensor_noise, motor_lag=motor_lag, wind=wind,
                           wind_speed=wind_speed, turbulence_sigma=turbulence_sigma, gust_amplitude=gust_amplitude,
                           gust_start=gust_start, gust_duration=gust_duration,
                           sensor_latency_steps=sensor_latency_steps, observe_rotors=bool(observe_rotors),
                           **{k: repr(v) for k, v in overrides.items()})
        self.observe_rotors = bool(observe_rotors)
        self.obs_size = OBS_SIZE + (4 if self.observe_rotors else 0)
        makers = {"crazyflie": qd.crazyflie, "iris": qd.iris}
        if vehicle not in makers:
            raise ValueError(f"vehicle must be one of {sorted(makers)} (vehicle parameters go to params=), got {vehicle!r}")
        veh = makers[vehicle]()
        scale = float(veh.arm_length) / 0.046  # geometric scale w.r.t. the Crazyflie for default distances
        base = QuadTaskParams(vehicle=veh, mode=mode, control=control, dt=dt, substeps=substeps,
                              sensor_noise=sensor_noise, motor_lag=motor_lag, wind_on=wind)
        wind_p = base.wind
        sig = np.asarray(wind_p.sigma) if turbulence_sigma is None else np.full(3, float(turbulence_sigma))
        wind_p = dataclasses.replace(wind_p, sigma=sig, gust_amplitude=np.array([gust_amplitude, 0.0, 0.0]),
                                     gust_start=np.full(3, float(gust_start)),
                                     gust_duration=np.full(3, float(gust_duration)))
        pos_p = base.position
        if sensor_latency_steps:
            ch = dataclasses.replace(pos_p.channel, latency_steps=int(sensor_latency_steps))
            pos_p = dataclasses.replace(pos_p, channel=ch)
        defaults: dict[str, Any] = dict(wind=wind_p, position=pos_p, wind_speed_max=float(wind_speed))
        if scale > 2.0:  # larger vehicles: larger boxes and slower references
            defaults.update(target_box=(3.0, 3.0, 1.0), target_height=2.0, start_offset=1.0, bound=8.0,
                            track_radius=2.5, track_period=16.0, max_rate_cmd=3.0, rate_gain=10.0)
        defaults.update(overrides)
        self._params = dataclasses.replace(base, **defaults)
        self.dt = float(dt)
        self.render_spec = {"frame": "ENU", "extent": 1.5 * scale if scale < 2 else 5.0,
                            "title": f"Quad{mode.capitalize()} ({veh.name})", "length": 4 * float(veh.arm_length)}
        # finite bounds (observations are clipped to them): position error, velocity, R, gyro range, action
        self.obs_high = np.concatenate([np.full(3, 2.0 * float(self._params.bound)), np.full(3, 60.0), np.ones(9),
                                        np.full(3, 40.0), np.ones(4), np.full(3, 10.0),
                                        np.ones(4 if self.observe_rotors else 0)]).astype(np.float32)
        self.obs_low = -self.obs_high

    def default_params(self) -> QuadTaskParams:
        return self._params

    # ---- noise bookkeeping --------------------------------------------------------------------
    def reset_noise(self, params: QuadTaskParams) -> NoiseSizes:
        return NoiseSizes(IMU_INIT_NOISE_SIZE + POSITION_INIT_NOISE_SIZE + WIND_NOISE_SIZE, 12 + 2 + 3 * N_WAYPOINTS + 1)

    def step_noise(self, params: QuadTaskParams) -> NoiseSizes:
        return NoiseSizes(IMU_NOISE_SIZE + POSITION_NOISE_SIZE + WIND_NOISE_SIZE + 6, 2)

    # ---- helpers ------------------------------------------------------------------------------
    def _reference(self, s: QuadState, params: QuadTaskParams, t: Array) -> tuple[Array, Array]:
        """Target position and velocity [m, m/s] at time t."""
        xp = namespace(s.x)
        if params.mode == "track":
            w = 2 * math.pi / params.track_period
            ph = w * t + s.track_phase
            A = params.track_radius
            c = s.waypoints[0]
            pos = c + stack(xp, [A * xp.sin(ph), 0.5 * A * xp.sin(2 * ph), 0.0 * ph])
            vel = stack(xp, [A * w * xp.cos(ph), A * w * xp.cos(2 * ph), 0.0 * ph])
            return pos, vel
        idx = xp.clip(s.wp_index, 0, N_WAYPOINTS - 1)
        onehot = (xp.arange(N_WAYPOINTS) == idx).astype(s.x.dtype)
        return matvec(s.waypoints.T, onehot), xp.zeros(3, dtype=s.x.dtype)  # no batched dot under vmap

    def _observe(self, s: QuadState, params: QuadTaskParams, est_noise: Array) -> Array:
        xp = namespace(s.x)
        target, target_vel = self._reference(s, params, s.time)
        if params.sensor_noise:
            p = s.p_meas
            v = s.x[3:6] + params.velocity_noise_std * est_noise[0:3]
            dth = params.attitude_noise_std * est_noise[3:6]
            dq = xp.concatenate([xp.ones(1, dtype=s.x.dtype), 0.5 * dth])
            q = quat_multiply(s.x[6:10], dq)
            q = q / xp.sqrt(xp.sum(q * q))
            gyro = s.gyro
        else:
            p, v, q, gyro = s.x[0:3], s.x[3:6], s.x[6:10], s.x[10:13]
        R = quat_to_rotmat(q)
        parts = [p - target, v - target_vel, xp.reshape(R, (9,)), gyro, s.prev_action, target_vel]
        if self.observe_rotors:  # rotor speeds (motor state, the lagged actuator) in action units 2 (w/w_max)^2 - 1
            parts.append(2.0 * (s.motor.output / params.vehicle.w_max) ** 2 - 1.0)
        return xp.concatenate(parts)

    def _rotor_command(self, a: Array, s: QuadState, params: QuadTaskParams) -> Array:
        """Normalised action -> commanded rotor speeds [rad/s]."""
        xp = namespace(a)
        v = params.vehicle
        w_max = xp.asarray(v.w_max)
        if params.control == "rotor_speeds":
            frac = 0.5 * (a + 1.0)  # thrust fraction of full thrust per rotor
            return w_max * xp.sqrt(xp.clip(frac, 0.0, 1.0))
        # collective thrust + body rates, with a proportional body-rate loop on the gyro
        T = 0.5 * (a[0] + 1.0) * 4.0 * v.k_T * w_max * w_max
        rate_cmd = params.max_rate_cmd * a[1:4]
        J = xp.asarray(v.inertia)
        om = s.gyro if params.sensor_noise else s.x[10:13]
        tau = J @ (params.rate_gain * (rate_cmd - om)) + xp.cross(om, J @ om)
        return rotor_speeds_from_wrench(T, tau, v)

    # ---- Task API -----------------------------------------------------------------------------
    def constants(self, params: QuadTaskParams, xp: Any) -> DrydenDiscretization:
        """The turbulence filter's one-step matrices at the nominal airspeed and altitude: ``QuadState.wind_matrices``."""
        return dryden_discretization(params.wind, params.dt)

    def reset(self, params: QuadTaskParams, normal: Array, uniform: Array) -> tuple[QuadState, Array]:
        xp = namespace(normal)
        smp = Samples(normal, uniform)
        imu_s = imu_init(params.imu, smp.normal(IMU_INIT_NOISE_SIZE) * (1.0 if params.sensor_noise else 0.0))
        pos_s = position_init(params.position, smp.normal(POSITION_INIT_NOISE_SIZE) * (1.0 if params.sensor_noise else 0.0))
        wind_s = wind_init(params.wind, smp.normal(WIND_NOISE_SIZE))
        u = smp.uniform(12)
        sym = 2.0 * u - 1.0
        box = xp.asarray(params.target_box, dtype=normal.dtype)
        wps = []
        for _ in range(N_WAYPOINTS):
            wps.append(xp.asarray([0.0, 0.0, params.target_height]) + box * (2.0 * smp.uniform(3) - 1.0))
        waypoints = stack(xp, wps)
        if params.mode == "hover":
            waypoints = xp.broadcast_to(waypoints[0], (N_WAYPOINTS, 3)) * 1.0
        track_phase = 2 * math.pi * smp.uniform(1)[0]
        wu = smp.uniform(2)
        speed = params.wind_speed_max * wu[0] * (1.0 if params.wind_on else 0.0)
        direction = 2 * math.pi * wu[1]
        wind_mean = stack(xp, [speed * xp.cos(direction), speed * xp.sin(direction), 0.0 * speed])
        smp.check_consumed()
        s0 = QuadState(x=xp.zeros(13),
                       motor=None,  # type: ignore[arg-type]  # placeholder: _reference reads no motor; replaced below
                       wind=wind_s, wind_mean=wind_mean, imu=imu_s, position=pos_s,
                       gyro=xp.zeros(3), p_meas=xp.zeros(3), waypoints=waypoints, wp_index=xp.asarray(0, dtype=xp.int32),
                       track_phase=track_phase, prev_action=xp.zeros(4), time=xp.asarray(0.0),
                       soc=xp.zeros((), dtype=normal.dtype) + params.battery_soc0,
                       wind_matrices=self.constants(params, xp))
        target, target_vel = self._reference(s0, params, 0.0)
        p0 = target + params.start_offset * sym[0:3]
        v0 = target_vel + params.start_speed * sym[3:6]
        q0 = euler_to_quat(params.start_tilt * sym[6], params.start_tilt * sym[7], math.pi * sym[8])
        om0 = params.start_rate * sym[9:12]
        x0 = xp.concatenate([p0, v0, q0, om0])
        w_h = qd.hover_rotor_speed(params.vehicle, params.vehicle.ground_altitude + p0[2]) * xp.ones(4)
        motor = actuator_init(params.motor, w_h)
        a_h = 2.0 * (w_h / params.vehicle.w_max) ** 2 - 1.0
        s = s0._replace(x=x0, motor=motor, p_meas=p0, gyro=om0, prev_action=a_h)
        obs = self._observe(s, params, xp.zeros(6))
        return s, obs

    def step(self, s: QuadState, action: Array, params: QuadTaskParams, normal: Array, uniform: Array) -> StepResult:
        xp = namespace(action, normal, s.x)
        smp = Samples(normal, uniform)
        dt = params.dt
        h = dt / params.substeps
        w_cmd = self._rotor_command(action, s, params)
        n_imu, n_pos, n_wind, n_est = smp.normal(IMU_NOISE_SIZE), smp.normal(POSITION_NOISE_SIZE), smp.normal(WIND_NOISE_SIZE), smp.normal(6)
        u_imu, u_pos = smp.uniform(1), smp.uniform(1)
        smp.check_consumed()
        # wind (turbulence evolves once per control period; gusts are evaluated at the step time)
        wind_s = wind_step(s.wind, params.wind, dt, n_wind, matrices=s.wind_matrices)
        wind = (s.wind_mean + wind_velocity(wind_s, params.wind, s.time)) if params.wind_on else xp.zeros(3)
        veh = params.vehicle

        def substep(carry):
            x, motor, power, soc, _ = carry
            # rotor speeds at the RK4 stage times (the lag's exact solution), or the end value held
            motor, w, w_mid, w_end = actuator_stage_outputs(motor, w_cmd, params.motor, h, params.actuator_sampling)
            p_shaft = stage_mean(lambda wt: xp.sum(veh.k_Q * wt**3), w, w_mid, w_end)  # W, shaft power (sea-level k_Q)
            soc, vbat = battery_step(soc, p_shaft, params.battery, h)
            # the vehicle's effects (params.vehicle.effects) act inside quad_step
            x = qd.quad_step(x, w, veh, h, wind_world=wind, vbat=vbat, w_mid=w_mid, w_end=w_end)
            return x, motor, power + p_shaft / params.substeps, soc, vbat

        zero = xp.zeros((), dtype=s.x.dtype)
        x, motor, power, soc, vbat = repeat(params.substeps, substep, (s.x, s.motor, zero, s.soc * 1.0, zero))
        time = s.time + dt
        # sensors
        R = quat_to_rotmat(x[6:10])
        accel_world = (x[3:6] - s.x[3:6]) / dt
        f_body = matvec(R.T, accel_world + xp.asarray([0.0, 0.0, params.vehicle.gravity]))
        noise_on = 1.0 if params.sensor_noise else 0.0
        imu_s, imu_m, _ = imu_step(s.imu, x[10:13], f_body, params.imu, dt, n_imu * noise_on, u_imu)
        pos_s, p_m, _ = position_step(s.position, x[0:3], params.position, dt, n_pos * noise_on, u_pos)
        # waypoint logic
        target, target_vel = self._reference(s._replace(time=time), params, time)
        err = x[0:3] - target
        dist = xp.sqrt(xp.sum(err * err))
        reached = (dist < 1.5 * params.tolerance) & (params.mode == "waypoint")
        wp_index = s.wp_index + reached.astype(s.wp_index.dtype) if params.mode == "waypoint" else s.wp_index
        success = (wp_index >= N_WAYPOINTS) if params.mode == "waypoint" else xp.asarray(False)
        new = s._replace(x=x, motor=motor, wind=wind_s, imu=imu_s, position=pos_s, gyro=imu_m[0:3], p_meas=p_m,
                         wp_index=xp.minimum(wp_index, N_WAYPOINTS), prev_action=action * 1.0, time=time, soc=soc)
        obs = self._observe(new, params, n_est * noise_on)
        # episode end
        crashed = x[2] < 0.0
        out = dist > params.bound
        flipped = R[2, 2] < 0.0
        fail = crashed | out | flipped
        verr = x[3:6] - target_vel
        reward = (tracking_reward(err, 0.3) + 0.1 * tracking_reward(verr, 1.0)
                  - 0.05 * xp.sum((action - s.prev_action) ** 2) / 16.0
                  - params.crash_penalty * fail + params.success_bonus * success)
        info = {
            "position_error": dist,
            "velocity_error": xp.sqrt(xp.sum(verr * verr)),
            "in_tolerance": (dist < params.tolerance).astype(x.dtype),
            "power": power,
            "waypoint_index": new.wp_index.astype(x.dtype),
            "crashed": crashed.astype(x.dtype),
            "out_of_bounds": out.astype(x.dtype),
            "flipped": flipped.astype(x.dtype),
            "success": success.astype(x.dtype),
            "battery_voltage": vbat,
        }
        return StepResult(new, obs, reward, fail | success, info)

    def diverged(self, s: QuadState, params: QuadTaskParams) -> Array:
        xp = namespace(s.x)
        finite = xp.all(xp.isfinite(s.x))
        absurd = (xp.max(xp.abs(s.x[3:6])) > 50.0) | (xp.max(xp.abs(s.x[10:13])) > 200.0) | (xp.max(xp.abs(s.x[0:3])) > 1e3)
        return ~finite | absurd

    def truth(self, s: QuadState) -> Array:
        xp = namespace(s.x)
        return xp.concatenate([s.x, s.motor.output])

    def render_data(self, s: QuadState, params: QuadTaskParams) -> dict[str, Array]:
        target, _ = self._reference(s, params, s.time)
        return {"position": s.x[0:3], "attitude": s.x[6:10], "target": target}


_COMMON_ARGS = """
    Arguments (``gymnasium.make(id, **kwargs)`` or ``make_vec``):
        vehicle: "crazyflie" (default) or "iris" (3DR Iris), a name only (vehicle parameters go to ``params``).
        control: "rotor_speeds" (default; action i -> squared speed fraction of rotor i, Crazyflie order M1..M4)
            or "ctbr" (action 0 -> collective thrust 0..4 k_T w_max^2, actions 1..3 -> body rates
            +-max_rate_cmd rad/s, tracked by a proportional body-rate loop on the gyro).
        dt (0.01 s) and substeps (1): control period and RK4 substeps. The motor lag's exact output feeds
            every RK4 stage at its own time (``actuator_sampling="stages"``), so the env step is 4th order:
            its error at the defaults is 0.05 x the noise of one gyro sample (tests/test_step_convergence.py).
            actuator_sampling="end" holds the end-of-substep speed over the substep instead (1st order; with
            substeps=2 the trajectories of sixdof before the stage sampling, 80 x that noise).
        sensor_noise, motor_lag, wind (bool, default True): switch noise, the motor lag and wind off.
        wind_speed (0.5 m/s): maximum mean wind speed; turbulence_sigma (None: 0.15/0.15/0.08 m/s Dryden);
        gust_amplitude (0 m/s), gust_start (2 s), gust_duration (1 s): a 1-cosine gust along x.
        sensor_latency_steps (0): position-sensor latency in control steps.
        observe_rotors (False): append the 4 rotor speeds (the motor-lag state, tachometer-like) to the
            observation, in the action's units; the physics and every random draw stay the same.
        params: a full :class:`QuadTaskParams`, or vehicle parameters alone: a
            :class:`~sixdof.dynamics.quadcopter.QuadParams` (e.g. ``sixdof.identify.load("calibrated.json")``),
            which replaces the default vehicle (its motor model and battery are rebuilt from it). Its
            ``effects`` mapping (:data:`~sixdof.dynamics.quad_effects.QUAD_EFFECTS`: thrust_factor,
            battery_exponent, ground_effect_gain, com_offset, linear_drag, rotor_drag_moment, external_force,
            external_torque) acts in the dynamics; absent effects are neutral and cost nothing.
        Battery: the state carries the state of charge (``battery_soc0``, default 1.0); each substep draws the
            rotor shaft power sum k_Q w^3 / efficiency from ``QuadTaskParams.battery`` (Crazyflie 250 mAh 1S,
            Iris 5100 mAh 3S; linear open-circuit voltage, internal-resistance sag) and passes the terminal
            voltage to the dynamics, where it changes the thrust only through the ``battery_exponent`` effect.
        randomize: domain randomisation, {"vehicle.mass": 0.2, "vehicle.k_T": 0.1, "wind_speed_max": 0.5,
            "vehicle.effects.thrust_factor": 0.1, ...} (dotted parameter path -> relative half-range; each reset
            draws U(1-r, 1+r) factors, seeded).
        backend: "auto" (JAX if installed, else numpy), "jax", "numpy" or "native" (the JAX step and reset
            traced and compiled to C, :mod:`sixdof.envs.native`: the same model and noise to float rounding,
            ~10x the JAX single env's steps/s; needs a C compiler). ``gymnasium.make_vec(id, n,
            backend="native")`` runs it over the batch in C, 8 float32 sub-envs per SIMD call (a C++ compiler;
            ``native_lanes``: "vector", the default, with glibc's vector math, equal to the single native env
            to float rounding; "exact", bit for bit; "off", one sub-env per call; float64 has no lanes).
        render_mode: "rgb_array" or "human"; divergence_reward (-10): the reward of a diverged step.
        noise_stream (JAX and native backends): "counter" (default) or "split", the JAX noise stream
            (:mod:`sixdof.envs.noise`; "split", the stream before, hashes about twice per draw); the numpy
            backend draws from ``np_random``.
""" + RESET_OPTIONS_DOC

_COMMON_SPACES = """
    Action Space:
        ``Box(-1, 1, (4,), float32)``, rescaled inside the env (see ``control``). With "rotor_speeds",
        a_i = 2 (w_i / w_max)^2 - 1, so hover is a_i ~ -0.11 for the Crazyflie. Motor lag
        (tau = 25 ms), saturation [w_min, w_max] are always in the loop. Actions outside [-1, 1] are clipped
        to the box; non-finite actions raise a ValueError (a vector env's names the sub-envs).

    Observation Space: ``Box(-high, high, (25,), float32)`` (values are clipped to these finite bounds:
        2 x bound, 60 m/s, 1, 40 rad/s, 1, 10 m/s by block), built from the simulated sensors:

        | index | observation                                         | unit   |
        |-------|-----------------------------------------------------|--------|
        | 0-2   | measured position minus target (ENU)                | m      |
        | 3-5   | estimated velocity minus target velocity (ENU)      | m/s    |
        | 6-14  | estimated attitude, rotation matrix R (row major)   | -      |
        | 15-17 | gyro measurement (FLU), with bias and noise         | rad/s  |
        | 18-21 | previous action                                     | -      |
        | 22-24 | target velocity (ENU; zero except QuadTrack)        | m/s    |
        | 25-28 | rotor speeds as 2 (w_i / w_max)^2 - 1, only with    | -      |
        |       | ``observe_rotors=True`` (obs shape (29,))           |        |

        Position: motion capture (0.5 mm, 100 Hz); gyro: BMI088 (noise density, bias random walk, turn-on
        bias); velocity/attitude: estimator errors of 0.02 m/s and 0.01 rad. ``info["state"]`` holds the
        privileged ground truth: the 13-state [p, v, q, omega] and the 4 rotor speeds [rad/s].

    Rewards (per step, bounded in [-10.05, 11.1]):
        exp(-|p - p_ref|^2 / 0.3^2) + 0.1 exp(-|v - v_ref|^2) - 0.05 |a - a_prev|^2 / 16,
        minus ``crash_penalty`` (10) on a crash, flip or leaving the bounds, plus ``success_bonus`` (10)
        when the last waypoint is reached.
        ``info`` per step: position_error [m], velocity_error [m/s], in_tolerance (|e| < 0.1 m), power
        (rotor shaft power sum k_Q w^3, W), waypoint_index, crashed, out_of_bounds, flipped, success,
        battery_voltage (terminal voltage under load, V), diverged, state.

    Episode End:
        Termination: crash (z < 0, the ground), flip (body z pointing down), farther than ``bound``
        (3 m) from the target, or (QuadWaypoint) all 4 waypoints reached.
        Truncation: the time limit (``max_episode_steps``), or divergence (non-finite or absurd state:
        |v| > 50 m/s, |omega| > 200 rad/s) with ``info["diverged"] = True``.
"""


def _make(mode: str):
    return env_initializers(lambda **kw: QuadTask(mode=mode, **kw))


class QuadHoverEnv(SixDofEnv):
    __doc__ = """Crazyflie hover at a target position from a random initial state, in wind (``QuadHover-v0``).

    Description:
        A Crazyflie 2.x (27 g, Förster 2015 identification) starts up to 0.5 m away from a random target
        in a 2 x 2 x 1 m box around (0, 0, 1) m, tilted up to 0.3 rad, moving and spinning, and must reach and
        hold the target against a mean wind (up to 0.5 m/s) with Dryden turbulence.
""" + _COMMON_SPACES + """
    Starting State: position target + U(-0.5, 0.5) m per axis, velocity U(-0.3, 0.3) m/s, roll/pitch
        U(-0.3, 0.3) rad, yaw U(-pi, pi), body rates U(-1, 1) rad/s, rotors at hover speed.
""" + _COMMON_ARGS + """
    Version History:
        v0: initial release (sixdof 0.1.0); 500 steps (5 s) per episode. Before the release: the motor lag
            feeds the RK4 stages at their times and substeps 2 -> 1 (``actuator_sampling="end", substeps=2``
            gives the earlier trajectories); the JAX noise comes from the counter stream
            (``noise_stream="split"`` gives the earlier draws).
    """
    __init__ = _make("hover")[0]


class QuadHoverVectorEnv(SixDofVectorEnv):
    __doc__ = "Native JAX vector version of :class:`QuadHoverEnv` (``gymnasium.make_vec('QuadHover-v0', n)``).\n" + QuadHoverEnv.__doc__
    __init__ = _make("hover")[1]


class QuadWaypointEnv(SixDofEnv):
    __doc__ = """Crazyflie reaching a sequence of 4 waypoints in wind (``QuadWaypoint-v0``).

    Description:
        Four waypoints are drawn in a 2 x 2 x 1 m box around (0, 0, 1) m; a waypoint counts as reached within
        0.15 m (1.5 x tolerance), then the next becomes the target. The observation's position error always
        refers to the active waypoint.
""" + _COMMON_SPACES + """
    Starting State: as QuadHover, around the first waypoint.
""" + _COMMON_ARGS + """
    Version History:
        v0: initial release (sixdof 0.1.0); 1500 steps (15 s) per episode. Before the release: the motor
            lag feeds the RK4 stages at their times and substeps 2 -> 1 (``actuator_sampling="end",
            substeps=2`` gives the earlier trajectories); the JAX noise comes from the counter stream
            (``noise_stream="split"`` gives the earlier draws).
    """
    __init__ = _make("waypoint")[0]


class QuadWaypointVectorEnv(SixDofVectorEnv):
    __doc__ = "Native JAX vector version of :class:`QuadWaypointEnv`.\n" + QuadWaypointEnv.__doc__
    __init__ = _make("waypoint")[1]


class QuadTrackEnv(SixDofEnv):
    __doc__ = """Crazyflie tracking a moving figure-8 reference in wind (``QuadTrack-v0``).

    Description:
        The reference is a lemniscate x = A sin(w t + phi), y = (A/2) sin(2 (w t + phi)) around a random
        centre, A = 0.8 m, period 8 s (peak speed 0.63 m/s), random phase phi. The observation includes the
        reference velocity (indices 22-24), so the policy can feed it forward.
""" + _COMMON_SPACES + """
    Starting State: as QuadHover, around the reference's initial point.
""" + _COMMON_ARGS + """
    Version History:
        v0: initial release (sixdof 0.1.0); 1000 steps (10 s) per episode. Before the release: the motor
            lag feeds the RK4 stages at their times and substeps 2 -> 1 (``actuator_sampling="end",
            substeps=2`` gives the earlier trajectories); the JAX noise comes from the counter stream
            (``noise_stream="split"`` gives the earlier draws).
    """
    __init__ = _make("track")[0]


class QuadTrackVectorEnv(SixDofVectorEnv):
    __doc__ = "Native JAX vector version of :class:`QuadTrackEnv`.\n" + QuadTrackEnv.__doc__
    __init__ = _make("track")[1]

"""REMUS 100 AUV tasks: ``AUVDepth-v0``, ``AUVHeading-v0`` and ``AUVWaypoint-v0`` (NED world, FRD body).

One functional :class:`AUVTask` serves all three (``mode`` = "depth", "heading" or "waypoint"): the Fossen
REMUS 100 model of :mod:`sixdof.dynamics.auv` with rudder, stern planes and propeller behind saturation,
rate limits and first-order lags (:mod:`sixdof.dynamics.actuators`), a Gauss-Markov ocean current
(:mod:`sixdof.dynamics.disturbances.current`) and simulated navigation sensors (pressure depth, DVL, IMU gyro,
AHRS roll/pitch, magnetic compass and, for waypoints, an acoustic navigation fix). The env classes below are
thin shells whose docstrings are the user manual.

Actuator defaults (Fossen's Python Vehicle Simulator, ``remus100.py``: ``T_delta = 1.0`` s rudder/stern-plane
time constant, ``T_n = 1.0`` s propeller time constant; MSS ``remus100.m``: |delta| <= 20 deg, n <= 1525 rpm).
Neither Fossen nor Prestero (2001) gives a fin slew rate; the 20 deg/s default :data:`FIN_RATE_LIMIT` is an
assumption (a full 40 deg reversal then takes >= 2 s, the order of the 1 s lag). The propeller has no rate
limit by default (``propeller_rate_limit``).

Choice of the control period (documented defaults ``dt = 0.1 s``, ``substeps = 1``):

* One RK4 step h = dt = 0.1 s: the fastest modes at cruise (roll 6.4 1/s, fin-damped yaw/sway and heave/pitch
  <= 13 1/s, see :mod:`sixdof.dynamics.auv`) give |lambda| h <= 1.3, inside RK4's stability limit (2.78). The
  actuator lags are solved exactly and their outputs, and the current (linear in time over the step), feed every
  RK4 stage at its own time (``actuator_sampling="stages"``): the env step is 4th order, its error 0.11 x the
  noise of one gyro sample at 1 substep and 0.006 x at 2 (tests/test_step_convergence.py; the physics step
  alone, a harder manoeuvre with held controls, 0.43 x at 1). Holding the end-of-substep output and the midpoint
  current over the substep (``actuator_sampling="end"``, the scheme before) is first order: 1.9 x that noise at
  5 substeps.
* The fins and the propeller respond with tau = 1 s, so 10 Hz gives 10 commands per actuator time constant;
  faster commands would be filtered away by the actuators. The loops an agent closes are slow: Fossen's REMUS
  pitch autopilot is designed for w = 0.8 rad/s and the heading loop for 0.1 rad/s (MSS ``SIMremus100.m``,
  which runs them at 20 Hz); 10 Hz is > 70x the faster of these. 600 steps are 60 s, 1500 steps 150 s.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import numpy as np

from sixdof.dynamics import auv as av
from sixdof.dynamics import marine
from sixdof.dynamics.actuators import ActuatorParams, ActuatorState, actuator_init
from sixdof.dynamics.actuators import actuator_stage_outputs, check_actuator_sampling, stage_mean
from sixdof.dynamics.backend import namespace, stack
from sixdof.dynamics.disturbances.current import (
    CURRENT_NOISE_SIZE,
    CurrentParams,
    CurrentState,
)
from sixdof.dynamics.marine_effects import (
    init_history,
    measured_velocity,
    push_history,
    seen_measurements,
    with_current_offset,
)
from sixdof.dynamics.params import params_dataclass, require_nonnegative, require_positive, static_field
from sixdof.dynamics.rotations import euler_to_quat, quat_to_euler, quat_to_rotmat
from sixdof.dynamics.sensors.base import ChannelParams
from sixdof.dynamics.sensors.depth import DEPTH_INIT_NOISE_SIZE, DEPTH_NOISE_SIZE, DepthParams, DepthState, depth_init, depth_step
from sixdof.dynamics.sensors.dvl import DVL_NOISE_SIZE, DVLParams, DVLState, dvl_init, dvl_step
from sixdof.dynamics.sensors.imu import IMU_INIT_NOISE_SIZE, IMU_NOISE_SIZE, IMUParams, IMUState, adis16448_params, imu_init, imu_step
from sixdof.dynamics.sensors.magnetometer import MAG_NOISE_SIZE, MagnetometerParams, MagnetometerState, mag_init, mag_params_marine, mag_step
from sixdof.dynamics.sensors.position import (
    POSITION_INIT_NOISE_SIZE,
    POSITION_NOISE_SIZE,
    PositionParams,
    PositionState,
    position_init,
    position_step,
)
from sixdof.envs.common import Samples, check_vehicle_name, wrap_angle
from sixdof.envs.core import NoiseSizes, StepResult
from sixdof.envs.marine_current import episode_current_reset, episode_current_step
from sixdof.envs.shell import RESET_OPTIONS_DOC, SixDofEnv, env_initializers
from sixdof.envs.vector_shell import SixDofVectorEnv

Array = Any

__all__ = [
    "AUVTaskParams",
    "AUVState",
    "AUVTask",
    "rdi1200_dvl_params",
    "nav_fix_params",
    "cruise_rpm",
    "AUVDepthEnv",
    "AUVDepthVectorEnv",
    "AUVHeadingEnv",
    "AUVHeadingVectorEnv",
    "AUVWaypointEnv",
    "AUVWaypointVectorEnv",
    "INFO_KEYS",
    "TRUTH_SIZE",
    "ACTUATORS",
    "N_WAYPOINTS",
]

N_WAYPOINTS = 4
ACTUATORS = ("rudder", "stern", "propeller")  # command channels [rad, rad, rpm]
MODE_ACTUATORS = {"depth": ("stern",), "heading": ("rudder",), "waypoint": ACTUATORS}
INFO_KEYS = ("depth_error", "heading_error", "distance", "cross_track_error", "speed", "in_tolerance",
             "time_in_tolerance", "power", "energy", "current_speed", "target_changed", "waypoint_index",
             "broached", "too_deep", "success")
TRUTH_SIZE = av.STATE_SIZE + 3 + 3 + 3 + 1  # [x (13), actuators (3), v_c^n (3), target (3), psi_ref (1)]
N_MEAS = 13  # held: depth, dvl (3), gyro (3), compass heading, nav fix (3), AHRS roll, pitch
N_OBS_BASE = 16

# --- actuators: Fossen's Python Vehicle Simulator remus100.py (T_delta, T_n); rate limit assumed ------------
FIN_TAU = 1.0  # s, rudder/stern-plane time constant (Fossen PVS remus100.py: T_delta = 1.0)
PROPELLER_TAU = 1.0  # s, propeller time constant (Fossen PVS remus100.py: T_n = 1.0)
FIN_RATE_LIMIT = math.radians(20.0)  # rad/s, assumed (see the module docstring)
# --- AHRS roll/pitch error: assumed 0.3 deg 1-sigma white (MEMS AHRS class; no REMUS figure available) -----
ATTITUDE_NOISE_STD = 0.005  # rad
_DEG = math.pi / 180.0
_NEVER = 1e9  # s, "no target change"


def rdi1200_dvl_params(rate_hz: float = 5.0) -> DVLParams:
    """Teledyne RDI Workhorse Navigator 1200 kHz (the DVL of the REMUS 100), bottom track.

    Datasheet figures: bottom-track altitude 0.5-30 m, long-term accuracy +-0.2 % +-0.1 cm/s (used here as the
    proportional and constant noise terms, which is optimistic for single pings), velocity range +-10 m/s.
    ``rate_hz`` (5 Hz) is the ensemble rate (assumed; the Navigator pings at up to ~7 Hz at short range).
    """
    return DVLParams(scale_std=0.002, noise_std=0.001, min_altitude=0.5, max_altitude=30.0, max_speed=10.0,
                     channel=ChannelParams(rate_hz=rate_hz))


def nav_fix_params(white_std: float = 0.5, drift_std: float = 1.0, drift_tau: float = 120.0, rate_hz: float = 1.0,
                   latency_steps: int = 0) -> PositionParams:
    """Horizontal navigation fix of a survey AUV (DVL-aided dead reckoning with acoustic LBL/USBL updates).

    Assumed error model (no REMUS figure available): white 0.5 m and a Gauss-Markov drift of 1 m (120 s) per
    axis, 1 Hz. Only the north/east components are used (depth comes from the pressure sensor).
    """
    return PositionParams(white_std=np.full(3, float(white_std)), drift_std=np.full(3, float(drift_std)),
                          drift_tau=float(drift_tau),
                          channel=ChannelParams(rate_hz=float(rate_hz), latency_steps=int(latency_steps)))


def cruise_rpm(vehicle: av.AUVParams, speed: float) -> float:
    """Propeller speed [rpm] that holds a straight, level run at ``speed`` [m/s] in still water (bisection on
    the surge acceleration of :func:`sixdof.dynamics.auv.auv_forces`; numpy, called once at construction)."""
    x = np.zeros(av.STATE_SIZE)
    x[3], x[7] = 1.0, float(speed)
    lo, hi = 0.0, float(vehicle.n_max)
    if av.auv_forces(x, np.array([0.0, 0.0, hi]), vehicle)["nu_dot"][0] < 0:
        raise ValueError(f"cruise_speed {speed} m/s is above the vehicle's top speed at n_max = {hi:g} rpm")
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if av.auv_forces(x, np.array([0.0, 0.0, mid]), vehicle)["nu_dot"][0] < 0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@params_dataclass
class AUVTaskParams:
    """Everything an AUV episode depends on (a pytree; ``randomize`` paths start here).

    ``vehicle`` (:class:`~sixdof.dynamics.auv.AUVParams`), ``actuator`` (3 channels: rudder [rad], stern planes
    [rad], propeller [rpm]), ``current`` (Gauss-Markov variations about the episode's mean) and the sensors are
    nested parameter sets; the task fields are SI units (angles in rad).
    """

    vehicle: av.AUVParams = dataclasses.field(default_factory=av.remus100)
    actuator: ActuatorParams = None  # type: ignore[assignment]  # default: FIN_TAU/PROPELLER_TAU, FIN_RATE_LIMIT
    current: CurrentParams = None  # type: ignore[assignment]  # default: see AUVTask(current_*)
    imu: IMUParams = dataclasses.field(default_factory=adis16448_params)  # gyro used
    depth: DepthParams = dataclasses.field(default_factory=DepthParams)  # MS5837-30BA class, 25 Hz
    dvl: DVLParams = dataclasses.field(default_factory=rdi1200_dvl_params)
    mag: MagnetometerParams = dataclasses.field(default_factory=mag_params_marine)  # LIS3MDL, 20 Hz
    nav: PositionParams = dataclasses.field(default_factory=nav_fix_params)  # waypoint mode only
    attitude_noise_std: float = ATTITUDE_NOISE_STD  # rad, AHRS roll/pitch white error
    cruise_speed: float = 1.5  # m/s, water-relative start speed (Prestero 2001: REMUS ocean tests at ~1.5 m/s)
    cruise_rpm: float = None  # type: ignore[assignment]  # rpm holding cruise_speed (nominal vehicle); a = 0
    current_speed_min: float = 0.0  # m/s, episode mean current speed ~ U(min, max)
    current_speed_max: float = 0.5  # m/s (Fossen SIMremus100.m: V_c = 0.5 m/s)
    cross_current_spread: float = 0.3  # rad, heading mode: current direction = psi_0 +- pi/2 + U(-s, s)
    target_depth_range: Any = (3.0, 20.0)  # m, target / start depths U(lo, hi)
    start_depth_offset: float = 3.0  # m, depth mode: start depth = target + U(-s, s), clipped to
    min_start_depth: float = 2.0  # m, ... [min_start_depth, depth_limit - 1]
    start_pitch: float = 0.05  # rad, initial pitch U(-s, s)
    heading_change_range: Any = (0.5, 2.0)  # rad, heading steps +-U(lo, hi)
    target_change_time: Any = (20.0, 40.0)  # s, time of the mid-episode target change U(lo, hi)
    waypoint_distance: Any = (20.0, 40.0)  # m, horizontal leg length U(lo, hi)
    waypoint_turn: float = 1.0  # rad, course change between legs U(-s, s)
    waypoint_slope: float = 0.25  # -, depth change per leg U(-s, s) x leg length (then clipped to the range)
    acceptance_radius: float = 5.0  # m, waypoint reached (3-D; Fossen SIMremus100.m R_switch = 5 m)
    water_depth: float = 30.0  # m, seabed depth (DVL altitude = water_depth - z)
    depth_limit: float = 25.0  # m, terminated when deeper
    broach_depth: float = 0.1  # m, terminated (broach) when z < this: the hull top (D = 0.19 m) at the surface
    depth_tolerance: float = 0.5  # m, "in tolerance" (depth mode)
    heading_tolerance: float = 5.0 * _DEG  # rad, "in tolerance" (heading mode)
    path_tolerance: float = 2.0  # m, "in tolerance" cross-track error (waypoint mode)
    failure_penalty: float = 10.0  # subtracted once on broach / too deep
    waypoint_bonus: float = 2.0  # added per waypoint reached
    success_bonus: float = 10.0  # added when the last waypoint is reached
    smoothness_penalty: float = 0.05  # x |a - a_prev|^2 / (4 n_a)
    energy_penalty: float = 0.05  # x P / P_max
    dt: float = static_field(0.1)  # s, control period
    substeps: int = static_field(1)  # RK4 substeps per control period
    actuator_sampling: str = static_field("stages")  # lag outputs at the RK4 stage times ("end": held)
    mode: str = static_field("depth")
    actuators: tuple = static_field(("stern",))  # controlled channels, a subset of ACTUATORS in that order
    sensor_noise: bool = static_field(True)  # noise, biases, drifts on/off
    current_on: bool = static_field(True)  # ocean current on/off
    target_change: bool = static_field(True)  # depth/heading mode: one target change mid-episode

    def __post_init__(self) -> None:
        v = self.vehicle
        if self.actuator is None:
            dm = float(v.delta_max)
            object.__setattr__(self, "actuator", ActuatorParams(
                tau=np.array([FIN_TAU, FIN_TAU, PROPELLER_TAU]),
                rate_limit=np.array([FIN_RATE_LIMIT, FIN_RATE_LIMIT, np.inf]),
                u_min=np.array([-dm, -dm, 0.0]), u_max=np.array([dm, dm, float(v.n_max)])))
        if self.current is None:
            object.__setattr__(self, "current", CurrentParams())
        if self.cruise_rpm is None:
            object.__setattr__(self, "cruise_rpm", cruise_rpm(v, float(self.cruise_speed)))

    def validate(self) -> None:
        if self.mode not in MODE_ACTUATORS:
            raise ValueError(f"mode must be one of {tuple(MODE_ACTUATORS)}, got {self.mode!r}")
        acts = tuple(self.actuators)
        if not acts or any(a not in ACTUATORS for a in acts) or list(acts) != [a for a in ACTUATORS if a in acts]:
            raise ValueError(f"actuators must be a non-empty subset of {ACTUATORS} in that order, got {acts!r}")
        require_positive("dt", self.dt, "s")
        if isinstance(self.substeps, bool) or not isinstance(self.substeps, (int, np.integer)) or self.substeps < 1:
            raise ValueError(f"substeps must be an int >= 1, got {self.substeps!r}")
        check_actuator_sampling(self.actuator_sampling)
        if self.actuator.n_channels != 3:
            raise ValueError(f"parameter actuator must have 3 channels (rudder, stern, propeller), got "
                             f"{self.actuator.n_channels}")
        for n in ("attitude_noise_std", "current_speed_min", "current_speed_max", "cross_current_spread",
                  "start_depth_offset", "start_pitch", "waypoint_turn", "waypoint_slope", "failure_penalty",
                  "waypoint_bonus", "success_bonus", "smoothness_penalty", "energy_penalty"):
            require_nonnegative(n, getattr(self, n))
        for n in ("cruise_speed", "cruise_rpm", "min_start_depth", "acceptance_radius", "water_depth", "depth_limit",
                  "depth_tolerance", "heading_tolerance", "path_tolerance"):
            require_positive(n, getattr(self, n))
        if float(self.current_speed_min) > float(self.current_speed_max):
            raise ValueError(f"current_speed_min ({float(self.current_speed_min):g}) must be <= current_speed_max "
                             f"({float(self.current_speed_max):g}) [m/s]")
        for n in ("target_depth_range", "heading_change_range", "target_change_time", "waypoint_distance"):
            r = np.asarray(getattr(self, n), dtype=np.float64)
            if r.shape != (2,) or not np.all(np.isfinite(r)) or r[0] > r[1] or r[0] < 0:
                raise ValueError(f"parameter {n} must be a finite range (lo, hi) with 0 <= lo <= hi, got {r.tolist()}")
        lo, hi = np.asarray(self.target_depth_range, dtype=np.float64)
        if not float(self.broach_depth) < lo <= hi < float(self.depth_limit) < float(self.water_depth):
            raise ValueError(f"need broach_depth < target_depth_range < depth_limit < water_depth, got "
                             f"{float(self.broach_depth):g}, ({lo:g}, {hi:g}), {float(self.depth_limit):g}, "
                             f"{float(self.water_depth):g} m")
        if not float(self.broach_depth) < float(self.min_start_depth) <= float(self.depth_limit) - 1.0:
            raise ValueError(f"min_start_depth ({float(self.min_start_depth):g} m) must lie in (broach_depth, "
                             f"depth_limit - 1 m]")
        if float(self.cruise_rpm) > float(self.vehicle.n_max):
            raise ValueError(f"cruise_rpm ({float(self.cruise_rpm):g}) must be <= vehicle.n_max "
                             f"({float(self.vehicle.n_max):g} rpm)")


class AUVState(NamedTuple):
    x: Array  # (13,) [p (NED, m), q, nu (body, earth-relative: u, v, w m/s; p, q, r rad/s)]
    act: ActuatorState  # [rudder rad, stern rad, propeller rpm]
    current: CurrentState
    current_mean: Array  # (2,) episode mean [V_c (m/s), beta_c (rad)]
    v_c: Array  # (3,) current velocity now [m/s, NED]
    imu: IMUState
    depth: DepthState
    dvl: DVLState
    mag: MagnetometerState
    nav: PositionState
    meas_hist: Array  # (L, 13) held measurements (see N_MEAS), newest first: [0] now, [j] j steps ago
    #                   (L = 1 unless the vehicle has an identified sensor delay)
    refs: Array  # (2, 2) [[z_ref, psi_ref] before, [z_ref, psi_ref] after the target change] (depth/heading)
    t_change: Array  # s, time of the target change (1e9: none)
    waypoints: Array  # (N_WAYPOINTS + 1, 3): start position, then the waypoints [m, NED] (waypoint mode)
    wp_index: Array  # index of the active waypoint (0..N_WAYPOINTS; N = all reached)
    target: Array  # (3,) active target [m, NED]: waypoint, or (x_n, y_n, z_ref) in depth/heading mode
    psi_ref: Array  # rad, active heading reference (waypoint mode: bearing to the waypoint from the true position)
    prev_action: Array  # (action_size,)
    time: Array  # s since reset
    energy: Array  # J since reset (propeller shaft)
    time_in_tolerance: Array  # s since reset
    consts: av.AUVConstants  # M, M^-1 and hull coefficients of the episode's vehicle (effects applied), computed
    #                          once at reset: parameter-derived terms are not recomputed per step (no LAPACK call)


def _zero_noise(n: Array, on: bool) -> Array:
    return n if on else n * 0.0


def _norm(v: Array) -> Array:
    xp = namespace(v)
    return xp.sqrt(xp.sum(v * v))


def _gauss(e: Array, s: float) -> Array:
    xp = namespace(e)
    return xp.exp(-(e / s) ** 2)


def _laplace(e: Array, s: float) -> Array:
    xp = namespace(e)
    return xp.exp(-xp.abs(e) / s)


class AUVTask:
    """Functional core of the REMUS 100 tasks (see the env docstrings for the manual).

    ``mode``: "depth", "heading" or "waypoint"; ``actuators``: the controlled channels (default per mode:
    depth ("stern",), heading ("rudder",), waypoint all three); the others are held at their neutral command
    (fins 0 rad, propeller at ``cruise_rpm``).
    """

    info_keys = INFO_KEYS
    constants_field = "consts"  # the state field that :meth:`constants` rebuilds from the params (see Task)

    def __init__(self, mode: str = "depth", actuators: tuple[str, ...] | None = None, dt: float = 0.1,
                 substeps: int = 1, sensor_noise: bool = True, sensor_timing: bool = True, actuator_lag: bool = True,
                 current: bool = True, current_speed: float = 0.5, current_speed_min: float = 0.0,
                 current_speed_std: float = 0.05, current_direction_std: float = 0.2, current_tau: float = 60.0,
                 fin_tau: float = FIN_TAU, fin_rate_limit: float = FIN_RATE_LIMIT, propeller_tau: float = PROPELLER_TAU,
                 propeller_rate_limit: float = math.inf, cruise_speed: float = 1.5, target_change: bool = True,
                 sensor_noise_scale: float = 1.0, sensor_latency_steps: int = 0, **overrides: Any):
        check_vehicle_name(overrides, "AUVParams", ("remus100", "auv"))
        if mode not in MODE_ACTUATORS:
            raise ValueError(f"mode must be one of {tuple(MODE_ACTUATORS)}, got {mode!r}")
        acts = MODE_ACTUATORS[mode] if actuators is None else tuple(actuators)
        self.config = dict(mode=mode, actuators=acts, dt=dt, substeps=substeps, sensor_noise=sensor_noise,
                           sensor_timing=sensor_timing, actuator_lag=actuator_lag, current=current,
                           current_speed=current_speed, current_speed_min=current_speed_min,
                           current_speed_std=current_speed_std, current_direction_std=current_direction_std,
                           current_tau=current_tau, fin_tau=fin_tau, fin_rate_limit=fin_rate_limit,
                           propeller_tau=propeller_tau, propeller_rate_limit=propeller_rate_limit,
                           cruise_speed=cruise_speed, target_change=target_change,
                           sensor_noise_scale=sensor_noise_scale, sensor_latency_steps=sensor_latency_steps,
                           **{k: repr(v) for k, v in overrides.items()})
        for name, v in (("dt", dt), ("current_tau", current_tau), ("fin_tau", fin_tau),
                        ("propeller_tau", propeller_tau), ("fin_rate_limit", fin_rate_limit),
                        ("propeller_rate_limit", propeller_rate_limit), ("cruise_speed", cruise_speed)):
            finite_ok = math.isfinite(v) or "rate" in name if isinstance(v, (int, float)) else False
            if not (isinstance(v, (int, float)) and not math.isnan(v) and v > 0 and finite_ok):
                raise ValueError(f"{name} must be a positive number (rate limits may be inf), got {v!r}")
        for name, v in (("current_speed", current_speed), ("current_speed_min", current_speed_min),
                        ("current_speed_std", current_speed_std), ("current_direction_std", current_direction_std),
                        ("sensor_noise_scale", sensor_noise_scale)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a non-negative finite number, got {v!r}")
        if isinstance(sensor_latency_steps, bool) or not isinstance(sensor_latency_steps, (int, np.integer)) \
                or sensor_latency_steps < 0:
            raise ValueError(f"sensor_latency_steps must be an int >= 0, got {sensor_latency_steps!r}")
        vehicle = av.remus100()
        dm = float(vehicle.delta_max)
        act = ActuatorParams(tau=np.array([fin_tau, fin_tau, propeller_tau], dtype=float),
                             rate_limit=np.array([fin_rate_limit, fin_rate_limit, propeller_rate_limit], dtype=float),
                             u_min=np.array([-dm, -dm, 0.0]), u_max=np.array([dm, dm, float(vehicle.n_max)]),
                             lag=bool(actuator_lag))
        mu = 1.0 / current_tau
        cur = CurrentParams(speed_max=math.inf, speed_mu=mu, speed_sigma=current_speed_std * math.sqrt(2 * mu),
                            beta_mu=mu, beta_sigma=current_direction_std * math.sqrt(2 * mu))
        s = float(sensor_noise_scale)
        imu = adis16448_params()
        scaled: dict[str, Any] = {k: np.asarray(getattr(imu, k)) * s for k in (
            "gyro_noise_density", "gyro_random_walk", "gyro_bias_std", "accel_noise_density", "accel_random_walk",
            "accel_bias_std")}
        imu = dataclasses.replace(imu, **scaled)
        depth = DepthParams(noise_std=DepthParams().noise_std * s)
        dvl0 = rdi1200_dvl_params()
        dvl = dataclasses.replace(dvl0, scale_std=dvl0.scale_std * s, noise_std=dvl0.noise_std * s)
        mag = mag_params_marine(noise_std=float(mag_params_marine().noise_std) * s)
        nav = nav_fix_params(white_std=0.5 * s, drift_std=1.0 * s)
        sensors: list[Any] = [imu, depth, dvl, mag, nav]
        if not sensor_timing:  # ideal timing: a fresh sample every step, no latency, no dropout
            sensors = [dataclasses.replace(p, channel=ChannelParams()) for p in sensors]
        elif sensor_latency_steps:
            k = int(sensor_latency_steps)
            sensors = [dataclasses.replace(p, channel=dataclasses.replace(p.channel, latency_steps=k)) for p in sensors]
        imu, depth, dvl, mag, nav = sensors
        base = AUVTaskParams(vehicle=vehicle, actuator=act, current=cur, imu=imu, depth=depth, dvl=dvl, mag=mag,
                             nav=nav, attitude_noise_std=ATTITUDE_NOISE_STD * s, cruise_speed=float(cruise_speed),
                             cruise_rpm=cruise_rpm(vehicle, float(cruise_speed)),
                             current_speed_min=float(current_speed_min), current_speed_max=float(current_speed),
                             dt=float(dt), substeps=int(substeps), mode=mode, actuators=acts,
                             sensor_noise=bool(sensor_noise), current_on=bool(current),
                             target_change=bool(target_change))
        self._params = dataclasses.replace(base, **overrides) if overrides else base
        self.mode = mode
        self.dt = float(dt)
        self.actuators = acts
        self.action_size = len(acts)
        self.obs_size = N_OBS_BASE + self.action_size
        # finite bounds (the shells clip observations to them): depths, unit circle, distance, attitude, DVL
        # and gyro at the divergence limits (10 m/s, 10 rad/s), normalised actuator feedback and actions
        high = np.concatenate([[50.0, 50.0, 1.0, 1.0, 1000.0, math.pi, math.pi], np.full(3, 10.0), np.full(3, 10.0),
                               np.ones(3 + self.action_size)])
        low = -high
        low[1], low[4], low[15] = -1.0, 0.0, 0.0
        self.obs_low, self.obs_high = low, high
        p = self._params
        self._n_max = float(p.vehicle.n_max)
        self._p_max = self._bollard_power(p.vehicle, self._n_max)
        extent = 25.0 if mode != "waypoint" else 60.0
        self.render_spec = {"frame": "NED", "extent": extent, "title": f"AUV{mode.capitalize()} (REMUS 100)",
                            "length": float(p.vehicle.length)}

    def default_params(self) -> AUVTaskParams:
        return self._params

    # ---- noise bookkeeping --------------------------------------------------------------------
    def reset_noise(self, params: AUVTaskParams) -> NoiseSizes:
        return NoiseSizes(IMU_INIT_NOISE_SIZE + DEPTH_INIT_NOISE_SIZE + POSITION_INIT_NOISE_SIZE + CURRENT_NOISE_SIZE,
                          12 + 3 * N_WAYPOINTS)

    def step_noise(self, params: AUVTaskParams) -> NoiseSizes:
        nav = params.mode == "waypoint"
        return NoiseSizes(IMU_NOISE_SIZE + DEPTH_NOISE_SIZE + DVL_NOISE_SIZE + MAG_NOISE_SIZE + 2 + CURRENT_NOISE_SIZE
                          + (POSITION_NOISE_SIZE if nav else 0), 4 + (1 if nav else 0))

    # ---- helpers ------------------------------------------------------------------------------
    def command(self, action: Array, params: AUVTaskParams) -> Array:
        """Normalised action -> commanded [rudder rad, stern plane rad, propeller rpm].

        Fins: ``delta = a * delta_max`` (a = 0: 0 rad, a = +1: +20 deg). Propeller: ``n = n_c + a (n_max - n_c)``
        for a >= 0 and ``n = n_c (1 + a)`` for a < 0 (a = 0: cruise rpm n_c, +1: n_max, -1: stopped).
        Channels not in ``params.actuators`` get their neutral command (a = 0).
        """
        xp = namespace(action, params)
        a = {name: action[i] for i, name in enumerate(params.actuators)}
        zero = action[0] * 0.0
        dm = params.vehicle.delta_max
        n_c, n_max = params.cruise_rpm, params.vehicle.n_max
        ap = a.get("propeller", zero)
        n = xp.where(ap >= 0.0, n_c + ap * (n_max - n_c), n_c * (1.0 + ap))
        return stack(xp, [dm * a.get("rudder", zero), dm * a.get("stern", zero), n])

    @staticmethod
    def _bollard_power(v: av.AUVParams, n_rpm: float) -> float:
        """Shaft power at J = 0 [W]: 2 pi n Q, Q = rho D^5 K_Q0 n^2 (the normaliser P_max at n_max)."""
        n = n_rpm / 60.0
        return float(2.0 * math.pi * n * v.rho * v.prop_diameter**5 * v.KQ_0 * n * n)

    @staticmethod
    def _shaft_power(n_rpm: Array, u_r: Array, v: av.AUVParams) -> Array:
        """Propeller shaft power [W] = 2 pi n Q with Fossen's K_Q(J_a) line (forward), K_Q0 (braking)."""
        xp = namespace(n_rpm, u_r)
        n = n_rpm / 60.0
        an = xp.abs(n)
        Va = (1.0 - v.wake_fraction) * u_r
        kq_slope = (v.KQ_max - v.KQ_0) / v.Ja_max
        D = v.prop_diameter
        Q = v.rho * D**5 * (v.KQ_0 * an * n + xp.where(n > 0, kq_slope * (Va / D) * an, 0.0))
        return xp.abs(2.0 * math.pi * n * Q)

    def _observe(self, s: AUVState, params: AUVTaskParams) -> Array:
        xp = namespace(s.meas_hist)
        m = seen_measurements(s.meas_hist, params.vehicle, params.dt)
        z_m, psi_m = m[0], m[7]
        if params.mode == "waypoint":
            d_n, d_e = s.target[0] - m[8], s.target[1] - m[9]
            psi_ref = xp.arctan2(d_e, d_n)
            dist = xp.sqrt(d_n * d_n + d_e * d_e)
        else:
            psi_ref, dist = s.psi_ref, 0.0 * z_m
        dpsi = psi_m - psi_ref
        act = s.act.output / xp.asarray(params.actuator.u_max)  # fin / shaft position encoders
        return xp.concatenate([
            stack(xp, [z_m - s.target[2], z_m, xp.sin(dpsi), xp.cos(dpsi), dist]),
            m[11:13], m[1:4], m[4:7], act, s.prev_action,
        ])

    @staticmethod
    def _waypoint_refs(p: Array, waypoints: Array, wp_index: Array) -> tuple[Array, Array, Array]:
        """(previous point, active waypoint, bearing from p to it [rad]) for the active index."""
        xp = namespace(p, waypoints)
        idx = xp.clip(wp_index, 0, N_WAYPOINTS - 1)
        onehot = (xp.arange(N_WAYPOINTS) == idx).astype(p.dtype)
        prev = onehot @ waypoints[:-1]
        active = onehot @ waypoints[1:]
        return prev, active, xp.arctan2(active[1] - p[1], active[0] - p[0])

    # ---- Task API -----------------------------------------------------------------------------
    def reset(self, params: AUVTaskParams, normal: Array, uniform: Array) -> tuple[AUVState, Array]:
        xp = namespace(normal, uniform)
        smp = Samples(normal, uniform)
        on = params.sensor_noise
        mode = params.mode
        imu_s = imu_init(params.imu, _zero_noise(smp.normal(IMU_INIT_NOISE_SIZE), on))
        depth_s = depth_init(params.depth, _zero_noise(smp.normal(DEPTH_INIT_NOISE_SIZE), on))
        nav_s = position_init(params.nav, _zero_noise(smp.normal(POSITION_INIT_NOISE_SIZE), on))
        n_cur = smp.normal(CURRENT_NOISE_SIZE)
        u = smp.uniform(12)
        u_wp = xp.reshape(smp.uniform(3 * N_WAYPOINTS), (N_WAYPOINTS, 3))
        smp.check_consumed()
        sym = 2.0 * u - 1.0
        sign = xp.where(u[4:6] < 0.5, -1.0, 1.0)
        zr = xp.asarray(params.target_depth_range)
        hr = xp.asarray(params.heading_change_range)
        tr = xp.asarray(params.target_change_time)
        z1 = zr[0] + (zr[1] - zr[0]) * u[0]
        psi0 = math.pi * sym[2]
        if mode == "depth":
            z2 = zr[0] + (zr[1] - zr[0]) * u[1]
            refs = stack(xp, [stack(xp, [z1, psi0]), stack(xp, [z2, psi0])])
            z0 = xp.clip(z1 + params.start_depth_offset * sym[7], params.min_start_depth, params.depth_limit - 1.0)
        else:
            psi1 = wrap_angle(psi0 + sign[0] * (hr[0] + (hr[1] - hr[0]) * u[3]))
            psi2 = wrap_angle(psi1 + sign[1] * (hr[0] + (hr[1] - hr[0]) * u[1]))
            refs = stack(xp, [stack(xp, [z1, psi1]), stack(xp, [z1, psi2])])
            z0 = z1
        change = params.target_change and mode != "waypoint"
        t_change = (tr[0] + (tr[1] - tr[0]) * u[6]) if change else _NEVER + 0.0 * u[6]
        # waypoints: legs of U(d) m, course changes U(-turn, turn), depth steps U(-slope, slope) x leg
        start = stack(xp, [0.0 * z0, 0.0 * z0, z0])
        wd = xp.asarray(params.waypoint_distance)
        pts, p, chi = [start], start, psi0
        for k in range(N_WAYPOINTS):
            d = wd[0] + (wd[1] - wd[0]) * u_wp[k, 0]
            chi = chi + params.waypoint_turn * (2.0 * u_wp[k, 1] - 1.0) * (1.0 if k > 0 else 0.5)
            z = xp.clip(p[2] + params.waypoint_slope * d * (2.0 * u_wp[k, 2] - 1.0), zr[0], zr[1])
            p = stack(xp, [p[0] + d * xp.cos(chi), p[1] + d * xp.sin(chi), z])
            pts.append(p)
        waypoints = stack(xp, pts)
        # attitude, velocity (water-relative cruise), current
        q0 = euler_to_quat(0.0 * psi0, params.start_pitch * sym[8], psi0)
        V_mean = params.current_speed_min + (params.current_speed_max - params.current_speed_min) * u[9]
        if mode == "heading":
            side = xp.where(u[11] < 0.5, -1.0, 1.0)
            beta_mean = psi0 + side * 0.5 * math.pi + params.cross_current_spread * sym[10]
        else:
            beta_mean = math.pi * sym[10]
        cur_s, v_c = episode_current_reset(params, V_mean, beta_mean, n_cur)
        v_c = with_current_offset(v_c, params.vehicle)  # the total current (truth), incl. the current_ned effect
        R = quat_to_rotmat(q0)
        nu0 = xp.concatenate([stack(xp, [params.cruise_speed + 0.0 * z0, 0.0 * z0, 0.0 * z0]) + R.T @ v_c, xp.zeros(3)])
        x0 = xp.concatenate([start, q0, nu0])
        act = actuator_init(params.actuator, stack(xp, [0.0 * z0, 0.0 * z0, params.cruise_rpm + 0.0 * z0]))
        eul = quat_to_euler(q0)
        meas = xp.concatenate([z0[None], nu0[0:3], nu0[3:6], eul[2:3], start, eul[0:2]])
        if mode == "waypoint":
            _, target, psi_ref = self._waypoint_refs(start, waypoints, xp.asarray(0))
        else:
            target, psi_ref = stack(xp, [start[0], start[1], refs[0, 0]]), refs[0, 1]
        zero = xp.zeros(())
        s = AUVState(x=x0, act=act, current=cur_s, current_mean=stack(xp, [V_mean, beta_mean]), v_c=v_c, imu=imu_s,
                     depth=depth_s, dvl=dvl_init(params.dvl), mag=mag_init(params.mag), nav=nav_s,
                     meas_hist=init_history(meas, params.vehicle, params.dt),
                     refs=refs, t_change=t_change, waypoints=waypoints, wp_index=xp.asarray(0, dtype=xp.int32),
                     target=target, psi_ref=psi_ref, prev_action=xp.zeros(self.action_size), time=zero, energy=zero,
                     time_in_tolerance=zero, consts=self.constants(params, xp))
        return s, self._observe(s, params)

    def constants(self, params: AUVTaskParams, xp: Any) -> av.AUVConstants:
        """M, M^-1 and the hull coefficients of the episode's vehicle (effects applied): ``AUVState.consts``."""
        return av.auv_constants(params.vehicle, xp)

    def step(self, s: AUVState, action: Array, params: AUVTaskParams, normal: Array, uniform: Array) -> StepResult:
        xp = namespace(action, normal, s.x)
        smp = Samples(normal, uniform)
        on = params.sensor_noise
        mode = params.mode
        n_imu = _zero_noise(smp.normal(IMU_NOISE_SIZE), on)
        n_depth = _zero_noise(smp.normal(DEPTH_NOISE_SIZE), on)
        n_dvl = _zero_noise(smp.normal(DVL_NOISE_SIZE), on)
        n_mag = _zero_noise(smp.normal(MAG_NOISE_SIZE), on)
        n_att = _zero_noise(smp.normal(2), on)
        n_cur = smp.normal(CURRENT_NOISE_SIZE)
        n_nav = _zero_noise(smp.normal(POSITION_NOISE_SIZE), on) if mode == "waypoint" else None
        u_imu, u_depth, u_dvl, u_mag = (smp.uniform(1) for _ in range(4))
        u_nav = smp.uniform(1) if mode == "waypoint" else None
        smp.check_consumed()
        dt = params.dt
        n_sub = params.substeps
        h = dt / n_sub
        veh = params.vehicle
        cmd = self.command(action, params)
        # current over this step: Gauss-Markov about the episode mean, linear in time between samples
        cur, v_c0, v_c1, a_c = episode_current_step(s.current, s.current_mean, params, n_cur)
        v_now = with_current_offset(v_c1, veh)  # the total current at the end of the step (truth, info)
        consts = s.consts  # M, M^-1, hull coefficients of the episode (computed at reset, effects applied)

        stages = params.actuator_sampling == "stages"

        def substep(j, carry):
            x, act, energy = carry
            # fin and propeller lag outputs at the RK4 stage times (exact), or the end value held
            act, u_act, u_mid, u_end = actuator_stage_outputs(act, cmd, params.actuator, h, params.actuator_sampling)
            v_c = v_c0 + a_c * ((j + 0.5) * h)  # current at the substep midpoint (the model adds current_ned)
            u_r = x[7] - quat_to_rotmat(x[3:7])[:, 0] @ with_current_offset(v_c, veh)  # surge through the water
            # stages: the current from the substep's start, linear in time over it (at the RK4 stage times);
            # the scheme before: the midpoint current held
            x = av.auv_step(x, u_act, veh, h, v_c0 + a_c * (j * h) if stages else v_c, a_c, consts=consts,
                            check=False, finite_guard=True, u_mid=u_mid, u_end=u_end, current_linear=stages)
            p_shaft = stage_mean(lambda ut: self._shaft_power(ut[2], u_r, veh), u_act, u_mid, u_end)
            return x, act, energy + p_shaft * h

        x, act, e_step = marine.fori(n_sub, substep, (s.x, s.act, xp.zeros((), dtype=s.x.dtype)), xp)
        power = e_step / dt
        # sensors
        R0, R1 = quat_to_rotmat(s.x[3:7]), quat_to_rotmat(x[3:7])
        accel_n = (R1 @ x[7:10] - R0 @ s.x[7:10]) / dt
        f_body = R1.T @ (accel_n - xp.asarray([0.0, 0.0, marine.GRAVITY]))
        eul = quat_to_euler(x[3:7])
        att_m = eul[0:2] + params.attitude_noise_std * n_att
        imu_s, imu_m, imu_v = imu_step(s.imu, x[10:13], f_body, params.imu, dt, n_imu, u_imu)
        depth_s, z_m, z_v = depth_step(s.depth, x[2], params.depth, dt, n_depth, u_depth)
        dvl_s, v_m, v_v = dvl_step(s.dvl, x[7:10], params.water_depth - x[2], params.dvl, dt, n_dvl, u_dvl)
        v_m = measured_velocity(v_m, veh)  # DVL bias effect (identity without it)
        q_tilt = euler_to_quat(att_m[0], att_m[1], eul[2])
        mag_s, m_m, m_v = mag_step(s.mag, x[3:7], params.mag, dt, n_mag, u_mag, q_tilt=q_tilt)
        m = s.meas_hist[0]  # the held measurements of the previous step
        if mode == "waypoint":
            nav_s, p_m, p_v = position_step(s.nav, x[0:3], params.nav, dt, n_nav, u_nav)
            fix = xp.where(p_v > 0.5, p_m, m[8:11])
        else:
            nav_s, fix = s.nav, x[0:3]
        meas = xp.concatenate([
            xp.where(z_v > 0.5, z_m, m[0])[None], xp.where(v_v > 0.5, v_m, m[1:4]),
            xp.where(imu_v > 0.5, imu_m[0:3], m[4:7]), xp.where(m_v > 0.5, m_m[3], m[7])[None], fix, att_m,
        ])
        time = s.time + dt
        # references and metrics (from the truth)
        p = x[0:3]
        n_a = float(self.action_size)
        zero = 0.0 * time
        if mode == "waypoint":
            prev, active, _ = self._waypoint_refs(s.x[0:3], s.waypoints, s.wp_index)
            d_before, d_after = _norm(s.x[0:3] - active), _norm(p - active)
            reached = (d_after < params.acceptance_radius) & (s.wp_index < N_WAYPOINTS)
            wp_index = s.wp_index + reached.astype(s.wp_index.dtype)
            success = wp_index >= N_WAYPOINTS
            seg = active - prev
            tseg = xp.clip(xp.sum((p - prev) * seg) / xp.maximum(xp.sum(seg * seg), 1e-9), 0.0, 1.0)
            cte = _norm(p - prev - tseg * seg)
            _, target, psi_ref = self._waypoint_refs(p, s.waypoints, wp_index)
            progress = xp.clip((d_before - d_after) / (params.cruise_speed * dt), -1.0, 1.0)
            track = 0.5 * progress + 0.5 * _laplace(cte, 5.0)
            in_tol = cte < params.path_tolerance
            changed = zero
            distance = _norm(p - target)
        else:
            changed = (time >= s.t_change).astype(x.dtype)
            ref = s.refs[0] + changed * (s.refs[1] - s.refs[0])
            target, psi_ref = stack(xp, [p[0], p[1], ref[0]]), ref[1]
            wp_index, success, cte, distance = s.wp_index, xp.asarray(False), zero, zero
        e_z = p[2] - target[2]
        e_psi = wrap_angle(eul[2] - psi_ref)
        if mode == "depth":
            track = 0.5 * _gauss(e_z, 1.0) + 0.5 * _laplace(e_z, 5.0)
            in_tol = xp.abs(e_z) < params.depth_tolerance
        elif mode == "heading":
            track = 0.5 * _gauss(e_psi, 0.1) + 0.5 * _laplace(e_psi, 0.5)
            in_tol = xp.abs(e_psi) < params.heading_tolerance
        broached = p[2] < params.broach_depth
        too_deep = p[2] > params.depth_limit
        fail = broached | too_deep
        reward = (track
                  - params.smoothness_penalty * xp.sum((action - s.prev_action) ** 2) / (4.0 * n_a)
                  - params.energy_penalty * xp.minimum(power / self._p_max, 1.0)
                  - params.failure_penalty * fail)
        if mode == "waypoint":
            reward = reward + params.waypoint_bonus * reached + params.success_bonus * success
        new = AUVState(x=x, act=act, current=cur, current_mean=s.current_mean, v_c=v_now, imu=imu_s, depth=depth_s,
                       dvl=dvl_s, mag=mag_s, nav=nav_s, meas_hist=push_history(s.meas_hist, meas),
                       refs=s.refs, t_change=s.t_change,
                       waypoints=s.waypoints, wp_index=wp_index, target=target, psi_ref=psi_ref,
                       prev_action=action * 1.0, time=time, energy=s.energy + e_step,
                       time_in_tolerance=s.time_in_tolerance + dt * in_tol.astype(x.dtype), consts=s.consts)
        obs = self._observe(new, params)
        dtype = x.dtype
        info = {
            "depth_error": xp.abs(e_z),
            "heading_error": xp.abs(e_psi),
            "distance": distance,
            "cross_track_error": cte,
            "speed": _norm(x[7:10]),
            "in_tolerance": in_tol.astype(dtype),
            "time_in_tolerance": new.time_in_tolerance,
            "power": power,
            "energy": new.energy,
            "current_speed": _norm(v_now),
            "target_changed": changed,
            "waypoint_index": wp_index.astype(dtype),
            "broached": broached.astype(dtype),
            "too_deep": too_deep.astype(dtype),
            "success": success.astype(dtype),
        }
        return StepResult(new, obs, reward, fail | success, info)

    def diverged(self, s: AUVState, params: AUVTaskParams) -> Array:
        xp = namespace(s.x)
        finite = xp.all(xp.isfinite(s.x)) & xp.all(xp.isfinite(s.act.output))
        speed2 = xp.sum(s.x[7:10] * s.x[7:10])
        absurd = (speed2 > 100.0) | (xp.max(xp.abs(s.x[10:13])) > 10.0) | (xp.max(xp.abs(s.x[0:3])) > 1e5)
        return ~finite | absurd

    def truth(self, s: AUVState) -> Array:
        xp = namespace(s.x)
        return xp.concatenate([s.x, s.act.output, s.v_c, s.target, s.psi_ref[None]])

    def render_data(self, s: AUVState, params: AUVTaskParams) -> dict[str, Array]:
        return {"position": s.x[0:3], "attitude": s.x[3:7], "target": s.target}


# --------------------------------------------------------------------------------------------------
# Gymnasium shells (the docstrings are the manual)
# --------------------------------------------------------------------------------------------------

_ACTION = """
    Action Space:
        ``Box(-1, 1, ({n},), float32)``: {names}. Mapping inside the env: fins ``delta = a * 20 deg``
        (a = 0 -> 0 rad, a = +1 -> +20 deg = +0.349 rad); propeller ``n = n_c + a (1525 - n_c)`` rpm for a >= 0
        and ``n = n_c (1 + a)`` for a < 0 (a = 0 -> the cruise rpm n_c = 901 rpm, which holds 1.5 m/s in still
        water; a = +1 -> 1525 rpm; a = -1 -> stopped). Channels the agent does not command stay neutral (fins at
        0 rad, propeller at n_c). Signs (Fossen's MSS remus100.m): positive rudder (trailing edge to starboard)
        turns the vehicle to starboard (heading increases); positive stern planes (trailing edge down) pitch the
        nose down (the vehicle dives). Actions outside [-1, 1] are clipped to the box; non-finite actions
        raise. Always in the loop: saturation (|delta| <= 20 deg, 0 <= n <= 1525 rpm), a fin slew-rate limit
        (20 deg/s) and first-order lags (tau = 1 s for fins and propeller, Fossen's remus100.py T_delta, T_n),
        integrated exactly on every physics substep; the actuator outputs then drive
        :func:`sixdof.dynamics.auv.auv_step` (one RK4 substep, constants precomputed once per control step,
        effects of ``params.effects`` applied there). ``actuators=(...)`` selects
        other channels (a subset of ("rudder", "stern", "propeller"), in that order).
"""

_SPACES = """
    Observation Space: ``Box(low, high, (16 + n_a,), float32)`` (n_a = number of actions), built from the
        simulated sensors and clipped to the bounds in the last column:

        | index | observation                                                         | unit  | bounds     |
        |-------|---------------------------------------------------------------------|-------|------------|
        | 0     | pressure depth minus target depth (positive = too deep)             | m     | +-50       |
        | 1     | pressure depth (distance below the surface)                         | m     | [-1, 50]   |
        | 2-3   | sin, cos of (compass heading - reference heading)                   | -     | +-1        |
        | 4     | horizontal distance from the navigation fix to the active waypoint  | m     | [0, 1000]  |
        |       | (AUVWaypoint; 0 otherwise)                                          |       |            |
        | 5-6   | AHRS roll, pitch                                                    | rad   | +-pi       |
        | 7-9   | DVL velocity over ground, body FRD (u, v, w)                        | m/s   | +-10       |
        | 10-12 | gyro, body FRD (p, q, r)                                            | rad/s | +-10       |
        | 13-15 | actuator feedback: rudder / 20 deg, stern planes / 20 deg,          | -     | +-1, +-1,  |
        |       | propeller / 1525 rpm                                                |       | [0, 1]     |
        | 16-   | previous action                                                     | -     | +-1        |

        The reference heading is the target heading (AUVHeading; AUVDepth: the initial heading) or the bearing
        from the navigation fix to the active waypoint (AUVWaypoint); the target depth is the waypoint's depth
        there. Sensors (each holds its last good sample between its own samples, on dropout or without DVL
        bottom lock; the first observation holds the noise-free values): depth from a 30-bar pressure sensor
        (MS5837-30BA class: 20 Pa = 2 mm noise, 25 Hz); DVL Teledyne RDI Workhorse Navigator 1200 kHz
        (0.2 % + 1 mm/s, 5 Hz, bottom lock at 0.5-30 m altitude; the seabed is at 30 m); gyro ADIS16448 (noise
        density, turn-on bias, bias random walk); AHRS roll/pitch: true angles plus 0.005 rad white noise;
        compass: LIS3MDL magnetometer (0.32 uT in the 48 uT Zurich field, 20 Hz), tilt-compensated with the
        AHRS roll/pitch; navigation fix (AUVWaypoint only; DVL dead reckoning with acoustic updates, assumed):
        0.5 m white + 1 m Gauss-Markov drift (120 s) per axis, 1 Hz. Actuator feedback (servo / motor
        encoders) is exact. ``info["state"]`` holds the privileged ground truth (23 floats): the 13-state
        [x, y, z (m, NED), q_w, q_x, q_y, q_z, u, v, w (m/s, body, earth-relative), p, q, r (rad/s, body)], the
        actuator outputs [rudder rad, stern rad, propeller rpm], the current velocity [m/s, NED], the active
        target [m, NED] (waypoint, or (x, y, target depth)) and the reference heading [rad].
"""

_INFO = """
        ``info`` at each step (scalar floats, true state): depth_error [m], heading_error [rad], distance [m, 3-D
        to the active waypoint; 0 outside AUVWaypoint], cross_track_error [m, to the current leg; AUVWaypoint],
        speed [m/s, over ground], in_tolerance (0/1), time_in_tolerance [s since reset], power [W, propeller
        shaft], energy [J since reset], current_speed [m/s], target_changed (0/1), waypoint_index, broached,
        too_deep, success; plus state and diverged. The penalties are -0.05 |a - a_prev|^2 / (4 n_a) (action
        smoothness) and -0.05 P / P_max (P_max = 398 W, the bollard shaft power at 1525 rpm).
"""

_END = """
    Episode End:
        Termination: broaching (the vehicle's origin shallower than ``broach_depth`` = 0.1 m: the hull top at the
        surface), deeper than ``depth_limit`` (25 m; the seabed is at 30 m){success}. A terminal
        ``failure_penalty`` (10) is subtracted on a broach or too-deep step.
        Truncation: the time limit ({steps} steps = {secs} s), or divergence (non-finite state, speed > 10 m/s,
        a body rate > 10 rad/s) with ``info["diverged"] = True`` and ``divergence_reward`` (-10); the last
        valid observation is returned.
"""

_ARGS = """
    Arguments (``gymnasium.make(id, **kwargs)`` or ``make_vec``):
        actuators: the commanded channels (default {acts}).
        dt (0.1 s) and substeps (1): control period and RK4 substeps. h = 0.1 s keeps |lambda| h <= 1.3 for
            the fastest (13 1/s) modes (RK4's limit: 2.78); 10 Hz gives 10 commands per actuator time constant (1 s) and is > 70x
            the 0.8 rad/s pitch loop of Fossen's REMUS autopilot (see :mod:`sixdof.envs.auv`).
            actuator_sampling ("stages": the lags' exact outputs and the current at the RK4 stage times; "end":
            the end-of-substep output and the midpoint current held, 1st order; with substeps=5 the trajectories
            before the stage sampling).
        sensor_noise (True): sensor noise, biases, drifts; sensor_timing (True): sensor rates, latency, dropout
            (False: a fresh sample every step); with both False the observation is computed exactly from the
            true state. sensor_noise_scale (1): multiplies every sensor noise level; sensor_latency_steps (0):
            latency of every sensor channel in control steps.
        actuator_lag (True): the first-order lags (saturation and the slew-rate limit stay); fin_tau (1 s),
            fin_rate_limit (0.349 rad/s), propeller_tau (1 s), propeller_rate_limit (inf rpm/s).
        current (True): the ocean current; current_speed (0.5 m/s) and current_speed_min (0): range of the
            episode's mean current speed; current_speed_std (0.05 m/s), current_direction_std (0.2 rad),
            current_tau (60 s): its Gauss-Markov variations (Fossen 2021, sec. 8.3).
        cruise_speed (1.5 m/s): start speed through the water; sets the neutral propeller rpm.
        target_change (True): one mid-episode target change (AUVDepth, AUVHeading).
        Any :class:`AUVTaskParams` field as a keyword (target_depth_range, depth_limit, acceptance_radius,
            tolerances, reward weights, ...).
        params: a full :class:`AUVTaskParams` overriding the above, or just the vehicle, an
            :class:`~sixdof.dynamics.auv.AUVParams` (with or without identifiable effects, e.g.
            ``params=sixdof.identify.load("calibrated.json")``), which replaces the default vehicle.
            ``params.effects`` (name -> array, :data:`sixdof.dynamics.marine_effects.AUV_EFFECTS`; absent =
            neutral) act in the env exactly as in :func:`sixdof.dynamics.auv.auv_step`: ``current_ned`` [m/s,
            NED] added to the env's current (also with current=False), ``buoyancy_offset`` [N], ``cg_offset`` /
            ``cb_offset`` [m, FRD], ``added_mass_scale``, ``damping_linear_scale``, ``damping_quadratic_scale``
            (D_quad, cross-flow and hull drag), ``hull_lift_scale``, ``munk_moment_scale`` (the Munk part of
            C_A, :func:`sixdof.dynamics.auv.munk_coupling`), ``fin_effectiveness`` (2: rudder, stern-plane lift),
            ``dead_band`` [rad] on the fins and ``propeller_factor`` (thrust factor k, as
            shaft speed sqrt(k) n); on the sensors ``velocity_bias`` [m/s, FRD] on the DVL channels and
            ``sensor_delay`` [s] (every measurement-derived observation delayed, interpolated between steps).
        randomize: domain randomisation {{dotted path: relative half-range r}}; each reset scales the value by
            U(1 - r, 1 + r) (per element for arrays), seeded. Useful paths: "vehicle.mass" (weight W = m g),
            "vehicle.volume" (buoyancy B = rho g V; W = B nominally), "vehicle.M_A" (added mass; the default is
            diagonal, so per-element factors keep it symmetric), "vehicle.I_g" (diagonal), "vehicle.D_lin"
            (linear damping, 6), "vehicle.D_quad", "vehicle.hull_cd0", "vehicle.crossflow_cd",
            "vehicle.fin_cl_alpha", "vehicle.r_g" (CG; only z_g is non-zero), "vehicle.KT_0", "vehicle.KT_max"
            (propeller), "actuator.tau" (3), "actuator.rate_limit", "cruise_rpm" (neutral propeller speed),
            "current_speed_max", "current.speed_sigma", "current.beta_sigma", "target_depth_range".
        backend: "auto" (JAX if installed, else numpy), "jax", "numpy" or "native" (the JAX step and reset
            traced and compiled to C, :mod:`sixdof.envs.native`: the same model and noise to float rounding,
            ~10x the JAX single env's steps/s; needs a C compiler). ``gymnasium.make_vec(id, n,
            backend="native")`` runs it over the batch in C, 8 float32 sub-envs per SIMD call (a C++ compiler;
            ``native_lanes``: "vector", the default, with glibc's vector math, equal to the single native env
            to float rounding; "exact", bit for bit; "off", one sub-env per call; float64 has no lanes).
        render_mode: "rgb_array" or "human"; divergence_reward (-10).
        noise_stream (JAX and native backends): "counter" (default) or "split", the JAX noise stream
            (:mod:`sixdof.envs.noise`; "split", the stream before, hashes about twice per draw); the numpy
            backend draws from ``np_random``.
""" + RESET_OPTIONS_DOC


def _make(mode: str):
    return env_initializers(lambda **kw: AUVTask(mode=mode, **kw))


class AUVDepthEnv(SixDofEnv):
    __doc__ = """REMUS 100 holds a commanded depth at cruise speed in an ocean current (``AUVDepth-v0``).

    Description:
        A REMUS 100 (1.6 m, 31.9 kg torpedo AUV; Fossen's MSS/Python Vehicle Simulator model with Prestero's
        fins) cruises at 1.5 m/s and must reach and hold a target depth, drawn per episode U(3, 20) m, with its
        stern planes; the propeller holds the cruise rpm and the rudder stays at 0 (heading is free). Once per
        episode, at t ~ U(20, 40) s, the target jumps to a new U(3, 20) m depth (``target_change``). An ocean
        current (mean speed U(0, 0.5) m/s towards a random direction, Gauss-Markov variations) acts
        throughout. Frames: NED world (z down = depth), FRD body.
""" + _ACTION.format(n=1, names="the stern-plane command") + _SPACES + """
    Rewards (per step, bounded in [-10.1, 1]; from the true state):
        0.5 exp(-(e_z / 1 m)^2) + 0.5 exp(-|e_z| / 5 m) minus the penalties below, e_z = z - z_target.
""" + _INFO + """        in_tolerance: |e_z| < 0.5 m.

    Starting State: target depth z_t ~ U(3, 20) m; position (0, 0, z_t + U(-3, 3) m) (clipped to [2, 24] m),
        heading U(-pi, pi), pitch U(-0.05, 0.05) rad, roll 0; velocity 1.5 m/s forward through the water (the
        vehicle drifts with the current), rates 0; fins at 0 rad, propeller at the cruise rpm; current at its
        episode mean plus a draw from the stationary Gauss-Markov law.
""" + _END.format(success="", steps=600, secs=60) + _ARGS.format(acts='("stern",)') + """
    Version History:
        v0: initial release (sixdof 0.1.0); 600 steps (60 s) per episode. Before the release: the actuator
            lags and the current feed the RK4 stages at their times and substeps 5 -> 1 (``actuator_sampling="end",
            substeps=5`` gives the earlier trajectories); the JAX noise comes from the counter stream
            (``noise_stream="split"`` gives the earlier draws).
    """
    __init__ = _make("depth")[0]


class AUVDepthVectorEnv(SixDofVectorEnv):
    __doc__ = ("Native JAX vector version of :class:`AUVDepthEnv` (``gymnasium.make_vec('AUVDepth-v0', n)``).\n"
               + (AUVDepthEnv.__doc__ or ""))
    __init__ = _make("depth")[1]


class AUVHeadingEnv(SixDofEnv):
    __doc__ = """REMUS 100 heading changes at cruise speed in a cross current (``AUVHeading-v0``).

    Description:
        A REMUS 100 cruising at 1.5 m/s at a depth U(3, 20) m must turn to and hold a target heading with its
        rudder: the target is the initial heading +- U(0.5, 2.0) rad (29-115 deg), and once per episode, at
        t ~ U(20, 40) s, it steps again by +- U(0.5, 2.0) rad (``target_change``). The current (mean speed
        U(0, 0.5) m/s) flows across the initial course (towards psi_0 +- pi/2 + U(-0.3, 0.3) rad), so the
        vehicle must hold its heading while being set sideways. Stern planes stay at 0 and the propeller at
        the cruise rpm; the depth is free but broaching or passing 25 m ends the episode.
""" + _ACTION.format(n=1, names="the rudder command") + _SPACES + """
    Rewards (per step, bounded in [-10.1, 1]; from the true state):
        0.5 exp(-(e_psi / 0.1 rad)^2) + 0.5 exp(-|e_psi| / 0.5 rad) minus the penalties below, e_psi the
        heading error wrapped to (-pi, pi].
""" + _INFO + """        in_tolerance: |e_psi| < 5 deg.

    Starting State: depth U(3, 20) m (the depth reference), heading psi_0 ~ U(-pi, pi), pitch
        U(-0.05, 0.05) rad, roll 0; 1.5 m/s forward through the water, rates 0; fins 0, propeller at the cruise
        rpm; current as in AUVDepth but across the course.
""" + _END.format(success="", steps=600, secs=60) + _ARGS.format(acts='("rudder",)') + """
    Version History:
        v0: initial release (sixdof 0.1.0); 600 steps (60 s) per episode. Before the release: the actuator
            lags and the current feed the RK4 stages at their times and substeps 5 -> 1 (``actuator_sampling="end",
            substeps=5`` gives the earlier trajectories); the JAX noise comes from the counter stream
            (``noise_stream="split"`` gives the earlier draws).
    """
    __init__ = _make("heading")[0]


class AUVHeadingVectorEnv(SixDofVectorEnv):
    __doc__ = ("Native JAX vector version of :class:`AUVHeadingEnv` (``gymnasium.make_vec('AUVHeading-v0', n)``).\n"
               + (AUVHeadingEnv.__doc__ or ""))
    __init__ = _make("heading")[1]


class AUVWaypointEnv(SixDofEnv):
    __doc__ = """REMUS 100 follows a 3-D sequence of 4 waypoints in an ocean current (``AUVWaypoint-v0``).

    Description:
        Four waypoints are laid out from the start: legs of U(20, 40) m, course changes U(-1, 1) rad between
        legs (U(-0.5, 0.5) rad for the first, from the initial heading), depth steps U(-0.25, 0.25) x the leg
        length (within U(3, 20) m). The agent commands rudder, stern planes and propeller; a waypoint counts
        as reached within 5 m (3-D; Fossen's SIMremus100 switching radius), then the next becomes active. The
        observation refers to the active waypoint through the navigation fix (bearing, horizontal distance)
        and the pressure depth. Current as in AUVDepth.
""" + _ACTION.format(n=3, names="[rudder, stern planes, propeller]") + _SPACES + """
    Rewards (per step, bounded in [-10.6, 13]; from the true state):
        0.5 clip((d_prev - d) / (1.5 m/s x dt), -1, 1) + 0.5 exp(-e_ct / 5 m) minus the penalties below, with d
        the 3-D distance to the active waypoint (progress at cruise speed scores 0.5) and e_ct the cross-track
        error to the leg from the previous waypoint (or the start); + ``waypoint_bonus`` (2) per waypoint
        reached and + ``success_bonus`` (10) when the last is reached.
""" + _INFO + """        in_tolerance: cross-track error < 2 m.

    Starting State: position (0, 0, U(3, 20) m), heading U(-pi, pi), pitch U(-0.05, 0.05) rad; 1.5 m/s through
        the water; fins 0, propeller at the cruise rpm.
""" + _END.format(success=", or (success) all 4 waypoints reached", steps=1500, secs=150) \
        + _ARGS.format(acts='("rudder", "stern", "propeller")') + """
    Version History:
        v0: initial release (sixdof 0.1.0); 1500 steps (150 s) per episode. Before the release: the actuator
            lags and the current feed the RK4 stages at their times and substeps 5 -> 1 (``actuator_sampling="end",
            substeps=5`` gives the earlier trajectories); the JAX noise comes from the counter stream
            (``noise_stream="split"`` gives the earlier draws).
    """
    __init__ = _make("waypoint")[0]


class AUVWaypointVectorEnv(SixDofVectorEnv):
    __doc__ = ("Native JAX vector version of :class:`AUVWaypointEnv` "
               "(``gymnasium.make_vec('AUVWaypoint-v0', n)``).\n" + (AUVWaypointEnv.__doc__ or ""))
    __init__ = _make("waypoint")[1]

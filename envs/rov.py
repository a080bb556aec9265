"""BlueROV2 Heavy station keeping: ``ROVStationKeep-v0`` (NED world, FRD body).

The functional :class:`ROVTask` runs the 8-thruster Fossen model of :mod:`sixdof.dynamics.rov` with T200
thruster dynamics (saturation, slew-rate limit, first-order lag), a Gauss-Markov ocean current
(:mod:`sixdof.dynamics.disturbances.current`) and simulated navigation sensors (USBL position fix, Bar30
depth, DVL A50, IMU, magnetometer compass). :class:`ROVStationKeepEnv` / :class:`ROVStationKeepVectorEnv`
are the Gymnasium shells; the env docstring is the user manual.

Choice of the control period (documented defaults ``dt = 0.1 s``, ``substeps = 3``):

* RK4 substep h = dt / substeps = 33 ms. The fastest mode of the vehicle is the damping-dominated roll rate at
  full actuation, lambda = 29 1/s (see :mod:`sixdof.dynamics.rov`), so lambda h = 0.97, inside RK4's stability
  limit 2.785.
* The thrusters respond in ~0.1 s (time constant ``thruster_tau``, below); the thruster lag is solved exactly
  and its output feeds every RK4 stage at its own time (``actuator_sampling="stages"``), so the thrust varies
  continuously inside a control period; the current is held at each substep's midpoint. The env step's error
  is then 0.10 x the noise of one gyro sample at 3 substeps (order 2.3; tests/test_step_convergence.py; the
  physics step alone, with held thrusts, 0.37 x at 3 and 2.3 x at 2, which sets 3); holding the end-of-substep
  thrust over the substep (``actuator_sampling="end"``, the scheme before) is first order: 147 x that noise at
  5 substeps.
* The modes that need feedback are slow: the roll/pitch restoring oscillations are 1.7 / 1.9 rad/s, the
  position/heading loops of a station keeper have bandwidths below ~1 rad/s, and the position fix arrives at
  1 Hz. A 10 Hz control rate is >30x the fastest of these and equals the thruster time constant (commands
  faster than the thrusters can follow buy nothing); 1000 steps give a 100 s episode, long compared with the
  current's variations.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import numpy as np

from sixdof.dynamics import marine
from sixdof.dynamics import rov as rv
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
from sixdof.dynamics.sensors.depth import (
    DEPTH_INIT_NOISE_SIZE,
    DEPTH_NOISE_SIZE,
    DepthParams,
    DepthState,
    depth_init,
    depth_step,
)
from sixdof.dynamics.sensors.dvl import DVL_NOISE_SIZE, DVLParams, DVLState, dvl_init, dvl_step
from sixdof.dynamics.sensors.imu import (
    IMU_INIT_NOISE_SIZE,
    IMU_NOISE_SIZE,
    IMUParams,
    IMUState,
    adis16448_params,
    imu_init,
    imu_step,
)
from sixdof.dynamics.sensors.magnetometer import (
    MAG_NOISE_SIZE,
    MagnetometerParams,
    MagnetometerState,
    mag_init,
    mag_params_marine,
    mag_step,
)
from sixdof.dynamics.sensors.position import (
    POSITION_INIT_NOISE_SIZE,
    POSITION_NOISE_SIZE,
    PositionParams,
    PositionState,
    position_init,
    position_step,
)
from sixdof.envs.common import Samples, check_vehicle_name, tracking_reward, wrap_angle
from sixdof.envs.core import NoiseSizes, StepResult
from sixdof.envs.marine_current import episode_current_reset, episode_current_step
from sixdof.envs.shell import RESET_OPTIONS_DOC, SixDofEnv, env_initializers
from sixdof.envs.vector_shell import SixDofVectorEnv

Array = Any

__all__ = [
    "ROVTaskParams",
    "ROVState",
    "ROVTask",
    "usbl_params",
    "ROVStationKeepEnv",
    "ROVStationKeepVectorEnv",
    "INFO_KEYS",
    "TRUTH_SIZE",
]

N_THR = rv.N_THRUSTERS
INFO_KEYS = ("position_error", "horizontal_error", "depth_error", "heading_error", "speed", "in_tolerance",
             "time_in_tolerance", "power", "energy", "current_speed", "out_of_bounds", "broached")
TRUTH_SIZE = rv.STATE_SIZE + N_THR + 3  # [x (13), thrust (8) N, current v_c^n (3) m/s]

# --- T200 thruster (Blue Robotics) ----------------------------------------------------------------------
# Response time: a T200 + Basic ESC starts to follow a command step after ~110 ms (+-10 ms) (measurement
# reported in the Blue Robotics forum thread "Response time and minimum rotation speed for T200 with Basic
# ESC", discuss.bluerobotics.com/t/11112); modelled as a first-order thrust lag with tau = 0.1 s.
T200_TAU = 0.1  # s
# Slew-rate limit of the thrust [N/s]. Not specified by Blue Robotics; assumed so that a full reversal
# (-40.2 -> +51.5 N) takes >= 0.18 s (the ESC's 30 A current limit bounds the propeller spin-up).
T200_RATE_LIMIT = 500.0  # N/s
# Electrical power at full throttle, T200 technical details at 16 V: 24 A -> 390 W. Power vs thrust from
# actuator-disc (Rankine-Froude momentum) theory, ideal power P = |T|^1.5 / sqrt(2 rho A_disc), scaled so
# that full forward and full reverse thrust draw P_max (a convention: the reverse efficiency is lower).
T200_POWER_MAX_16V = 390.0  # W

# --- USBL position fix (Cerulean ROV Locator, an acoustic positioning option for the BlueROV2) ----------
# Cerulean ROV Locator specification and "Accuracy Expectations" (docs.ceruleansonar.com): 1 Hz update,
# relative-bearing (angular) resolution ~2 deg, error ~ sin(angle) * slant range (probable = CEP), topside
# compass error 3-5 deg, slant-range error negligible. The station is set in the USBL's own frame, so the
# topside GNSS error and the constant part of the compass error cancel; what remains is the white angular
# error and a slowly wandering heading error (assumed 1 deg, correlation time 60 s). CEP -> per-axis sigma:
# CEP = sqrt(2 ln 2) sigma for a circular Gaussian. Latency (acoustic travel, processing, MAVLink over the
# tether): 0.2 s assumed (not specified by the manufacturer).
USBL_RATE_HZ = 1.0
USBL_ANGLE_DEG = 2.0
USBL_WANDER_DEG = 1.0
USBL_WANDER_TAU = 60.0  # s
USBL_LATENCY = 0.2  # s
_CEP_TO_SIGMA = 1.0 / math.sqrt(2.0 * math.log(2.0))


def usbl_params(slant_range: float = 5.0, dt: float = 0.1, rate_hz: float = USBL_RATE_HZ,
                latency: float = USBL_LATENCY, scale: float = 1.0) -> PositionParams:
    """USBL (Cerulean ROV Locator) fix model at a nominal slant range [m] for a control period dt [s].

    White noise sigma = sin(2 deg) R / 1.1774 per axis (0.15 m at R = 5 m), Gauss-Markov wander
    sin(1 deg) R / 1.1774 (0.074 m) with tau = 60 s, ``rate_hz`` (1 Hz) fixes, ``latency`` (0.2 s) rounded
    to whole control steps; ``scale`` multiplies both noise levels. Sources: see the module constants.
    """
    white = scale * math.sin(math.radians(USBL_ANGLE_DEG)) * slant_range * _CEP_TO_SIGMA
    wander = scale * math.sin(math.radians(USBL_WANDER_DEG)) * slant_range * _CEP_TO_SIGMA
    return PositionParams(white_std=np.full(3, white), drift_std=np.full(3, wander), drift_tau=USBL_WANDER_TAU,
                          channel=ChannelParams(rate_hz=rate_hz, latency_steps=int(round(latency / dt))))


@params_dataclass
class ROVTaskParams:
    """Everything a station-keeping episode depends on (a pytree; ``randomize`` paths start here).

    ``vehicle`` (:class:`~sixdof.dynamics.rov.ROVParams`), ``thruster`` (T200 lag/slew limit), ``current``
    (Gauss-Markov variations about the episode's mean) and the sensors are nested parameter sets. The
    allocation pseudo-inverse ``alloc_pinv`` and ``wrench_max`` (wrench control) are computed once from
    the *nominal* vehicle: the onboard mixer knows the nominal geometry, so randomised thruster geometry or
    limits act as model error, as on the real vehicle.
    """

    vehicle: rv.ROVParams = dataclasses.field(default_factory=rv.bluerov2_heavy)
    thruster: ActuatorParams = None  # type: ignore[assignment]  # default: T200_TAU / T200_RATE_LIMIT
    current: CurrentParams = None  # type: ignore[assignment]  # default: see ROVTask(current_*)
    imu: IMUParams = dataclasses.field(default_factory=adis16448_params)
    usbl: PositionParams = dataclasses.field(default_factory=usbl_params)
    depth: DepthParams = dataclasses.field(default_factory=DepthParams)  # Bar30 (MS5837-30BA), 25 Hz
    dvl: DVLParams = dataclasses.field(default_factory=DVLParams)  # Water Linked DVL A50, 5 Hz
    mag: MagnetometerParams = dataclasses.field(default_factory=mag_params_marine)  # LIS3MDL, 20 Hz
    alloc_pinv: Any = None  # (8, 6) pinv(B_T) of the nominal vehicle [N per N, N per N m]
    wrench_max: Any = None  # (6,) wrench at |a| = 1 (wrench control) [N, N m]
    current_speed_min: float = 0.0  # m/s, episode mean current speed ~ U(min, max), direction U(-pi, pi)
    current_speed_max: float = 0.3  # m/s
    station_depth: float = 2.0  # m, depth of the station (NED z)
    water_depth: float = 10.0  # m, seabed depth (DVL altitude = water_depth - z)
    start_offset: float = 1.0  # m, initial horizontal offset per axis U(-s, s)
    start_depth_offset: float = 0.3  # m, initial depth offset U(-s, s)
    start_heading: float = 0.5  # rad, initial heading error U(-s, s)
    start_tilt: float = 0.05  # rad, initial roll/pitch U(-s, s)
    start_speed: float = 0.1  # m/s, initial body velocity per axis U(-s, s)
    start_rate: float = 0.05  # rad/s, initial body rate per axis U(-s, s)
    bound: float = 3.0  # m, terminated when farther than this from the station
    broach_depth: float = 0.13  # m, terminated (broach) when z < this: the frame top (254 mm tall) at the surface
    tolerance: float = 0.25  # m, "in tolerance" position radius
    heading_tolerance: float = 0.1  # rad, "in tolerance" heading error
    thruster_power_max: float = T200_POWER_MAX_16V  # W per thruster at full thrust
    terminal_penalty: float = 10.0  # subtracted once when the episode terminates
    dt: float = static_field(0.1)  # s, control period
    substeps: int = static_field(3)  # RK4 substeps per control period
    actuator_sampling: str = static_field("stages")  # thruster lag outputs at the RK4 stage times ("end": held)
    control: str = static_field("thrusters")  # "thrusters" (8) or "wrench" (6)
    sensor_noise: bool = static_field(True)  # noise, biases, drifts on/off
    current_on: bool = static_field(True)  # ocean current on/off

    def __post_init__(self) -> None:
        if self.thruster is None:
            object.__setattr__(self, "thruster", ActuatorParams(tau=np.full(N_THR, T200_TAU),
                                                                rate_limit=np.full(N_THR, T200_RATE_LIMIT)))
        if self.current is None:
            object.__setattr__(self, "current", CurrentParams())
        if self.alloc_pinv is None or self.wrench_max is None:
            P, w = rv.wrench_allocation(self.vehicle)
            object.__setattr__(self, "alloc_pinv", P)
            object.__setattr__(self, "wrench_max", w)

    def validate(self) -> None:
        if self.control not in ("thrusters", "wrench"):
            raise ValueError(f"control must be 'thrusters' or 'wrench', got {self.control!r}")
        require_positive("dt", self.dt, "s")
        if isinstance(self.substeps, bool) or not isinstance(self.substeps, (int, np.integer)) or self.substeps < 1:
            raise ValueError(f"substeps must be an int >= 1, got {self.substeps!r}")
        check_actuator_sampling(self.actuator_sampling)
        if self.thruster.n_channels != N_THR:
            raise ValueError(f"parameter thruster must have {N_THR} channels, got {self.thruster.n_channels}")
        if np.shape(self.alloc_pinv) != (N_THR, 6) or np.shape(self.wrench_max) != (6,):
            raise ValueError(f"alloc_pinv must be (8, 6) and wrench_max (6,), got {np.shape(self.alloc_pinv)}, "
                             f"{np.shape(self.wrench_max)}")
        for n in ("current_speed_min", "current_speed_max", "start_offset", "start_depth_offset", "start_heading",
                  "start_tilt", "start_speed", "start_rate", "terminal_penalty"):
            require_nonnegative(n, getattr(self, n))
        if float(self.current_speed_min) > float(self.current_speed_max):
            raise ValueError(f"current_speed_min ({float(self.current_speed_min):g}) must be <= current_speed_max "
                             f"({float(self.current_speed_max):g}) [m/s]")
        for n in ("station_depth", "water_depth", "bound", "tolerance", "heading_tolerance", "thruster_power_max"):
            require_positive(n, getattr(self, n))
        if not float(self.station_depth) < float(self.water_depth):
            raise ValueError(f"station_depth ({float(self.station_depth):g} m) must be above the seabed "
                             f"(water_depth {float(self.water_depth):g} m)")


class ROVState(NamedTuple):
    x: Array  # (13,) [p (NED, m), q, nu (body, earth-relative)]
    thruster: ActuatorState  # thrust [N] of the 8 T200s
    current: CurrentState
    current_mean: Array  # (2,) episode mean [V_c (m/s), beta_c (rad)]
    v_c: Array  # (3,) current velocity now [m/s, NED]
    imu: IMUState
    usbl: PositionState
    depth: DepthState
    dvl: DVLState
    mag: MagnetometerState
    meas_hist: Array  # (L, 14) held measurements [p_fix (3) m, depth m, dvl (3) m/s, gyro (3) rad/s, accel (3)
    #                   m/s^2, psi rad], newest first: [0] now, [j] j steps ago (L = 1 unless the vehicle has an
    #                   identified sensor delay)
    station: Array  # (3,) station position [m, NED]
    psi_ref: Array  # station heading [rad]
    prev_action: Array  # (action_size,)
    time: Array  # s since reset
    energy: Array  # J since reset
    time_in_tolerance: Array  # s since reset
    consts: rv.ROVConstants  # M, M^-1, B_T, damping, W, B of the episode's vehicle (effects applied), computed
    #                          once at reset: parameter-derived terms are not recomputed per step (no LAPACK call)


def _zero_noise(n: Array, on: bool) -> Array:
    return n if on else n * 0.0


class ROVTask:
    """Functional core of ``ROVStationKeep-v0`` (see :class:`ROVStationKeepEnv` for the manual)."""

    info_keys = INFO_KEYS
    constants_field = "consts"  # the state field that :meth:`constants` rebuilds from the params (see Task)

    def __init__(self, control: str = "thrusters", dt: float = 0.1, substeps: int = 3, sensor_noise: bool = True,
                 sensor_timing: bool = True, thruster_lag: bool = True, current: bool = True,
                 current_speed: float = 0.3, current_speed_min: float = 0.0, current_speed_std: float = 0.05,
                 current_direction_std: float = 0.2, current_tau: float = 60.0, thruster_tau: float = T200_TAU,
                 thrust_rate_limit: float = T200_RATE_LIMIT, usbl_slant_range: float = 5.0,
                 usbl_rate_hz: float = USBL_RATE_HZ, usbl_latency: float = USBL_LATENCY,
                 sensor_noise_scale: float = 1.0, water_density: float = marine.RHO_SEAWATER, **overrides: Any):
        check_vehicle_name(overrides, "ROVParams", ("bluerov2_heavy", "rov"))
        self.config = dict(control=control, dt=dt, substeps=substeps, sensor_noise=sensor_noise,
                           sensor_timing=sensor_timing, thruster_lag=thruster_lag, current=current,
                           current_speed=current_speed, current_speed_min=current_speed_min,
                           current_speed_std=current_speed_std, current_direction_std=current_direction_std,
                           current_tau=current_tau, thruster_tau=thruster_tau, thrust_rate_limit=thrust_rate_limit,
                           usbl_slant_range=usbl_slant_range, usbl_rate_hz=usbl_rate_hz, usbl_latency=usbl_latency,
                           sensor_noise_scale=sensor_noise_scale, water_density=water_density,
                           **{k: repr(v) for k, v in overrides.items()})
        if control not in ("thrusters", "wrench"):
            raise ValueError(f"control must be 'thrusters' or 'wrench', got {control!r}")
        for name, v in (("dt", dt), ("current_tau", current_tau), ("thruster_tau", thruster_tau),
                        ("thrust_rate_limit", thrust_rate_limit), ("usbl_slant_range", usbl_slant_range)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive finite number, got {v!r}")
        for name, v in (("current_speed_std", current_speed_std), ("current_direction_std", current_direction_std),
                        ("sensor_noise_scale", sensor_noise_scale)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a non-negative finite number, got {v!r}")
        vehicle = rv.bluerov2_heavy(water_density)
        mu = 1.0 / current_tau
        cur = CurrentParams(speed_max=math.inf, speed_mu=mu, speed_sigma=current_speed_std * math.sqrt(2 * mu),
                            beta_mu=mu, beta_sigma=current_direction_std * math.sqrt(2 * mu))
        thr = ActuatorParams(tau=np.full(N_THR, float(thruster_tau)),
                             rate_limit=np.full(N_THR, float(thrust_rate_limit)), lag=bool(thruster_lag))
        s = float(sensor_noise_scale)
        imu = adis16448_params()
        scaled: dict[str, Any] = {k: np.asarray(getattr(imu, k)) * s for k in (
            "gyro_noise_density", "gyro_random_walk", "gyro_bias_std", "accel_noise_density", "accel_random_walk",
            "accel_bias_std")}
        imu = dataclasses.replace(imu, **scaled)
        usbl = usbl_params(usbl_slant_range, dt, usbl_rate_hz, usbl_latency, s)
        depth = DepthParams(rho=water_density, noise_std=DepthParams().noise_std * s)
        dvl = DVLParams(scale_std=DVLParams().scale_std * s, noise_std=DVLParams().noise_std * s)
        mag = mag_params_marine(noise_std=float(mag_params_marine().noise_std) * s)
        if not sensor_timing:  # ideal timing: a fresh sample every step, no latency, no dropout
            ideal = ChannelParams()
            imu, usbl, depth, dvl, mag = (dataclasses.replace(p, channel=ideal)  # type: ignore[assignment]
                                          for p in (imu, usbl, depth, dvl, mag))  # each keeps its own type
        base = ROVTaskParams(vehicle=vehicle, thruster=thr, current=cur, imu=imu, usbl=usbl, depth=depth, dvl=dvl,
                             mag=mag, current_speed_min=float(current_speed_min),
                             current_speed_max=float(current_speed),
                             dt=float(dt), substeps=int(substeps), control=control, sensor_noise=bool(sensor_noise),
                             current_on=bool(current))
        p = dataclasses.replace(base, **overrides) if overrides else base
        if "vehicle" in overrides and "alloc_pinv" not in overrides and "wrench_max" not in overrides:
            P, w = rv.wrench_allocation(p.vehicle)  # the mixer of the vehicle that was passed
            p = dataclasses.replace(p, alloc_pinv=P, wrench_max=w)
        self._params = p
        self.dt = float(dt)
        self.action_size = N_THR if control == "thrusters" else 6
        self.obs_size = 16 + self.action_size
        p = self._params
        pos_lim = max(2.0 * float(p.bound), float(p.bound) + 5.0)  # m, far outside the termination bound
        gyro_lim = np.asarray(p.imu.gyro_range, dtype=np.float64) * np.ones(3)  # the IMU's saturation
        acc_lim = np.asarray(p.imu.accel_range, dtype=np.float64) * np.ones(3) / marine.GRAVITY
        high = np.concatenate([np.full(5, pos_lim), np.ones(2), np.full(3, 5.0), gyro_lim, acc_lim,
                               np.ones(self.action_size)])
        self.obs_low, self.obs_high = -high, high
        self.render_spec = {"frame": "NED", "extent": float(self._params.bound) + 1.0,
                            "title": "ROVStationKeep (BlueROV2 Heavy)", "length": 0.457}

    def default_params(self) -> ROVTaskParams:
        return self._params

    # ---- noise bookkeeping --------------------------------------------------------------------
    def reset_noise(self, params: ROVTaskParams) -> NoiseSizes:
        # normal: IMU turn-on biases, USBL drift, depth offset, current; uniform: 13 start state + 2 current
        return NoiseSizes(IMU_INIT_NOISE_SIZE + POSITION_INIT_NOISE_SIZE + DEPTH_INIT_NOISE_SIZE
                          + CURRENT_NOISE_SIZE, 15)

    def step_noise(self, params: ROVTaskParams) -> NoiseSizes:
        return NoiseSizes(IMU_NOISE_SIZE + POSITION_NOISE_SIZE + DEPTH_NOISE_SIZE + DVL_NOISE_SIZE + MAG_NOISE_SIZE
                          + CURRENT_NOISE_SIZE, 5)

    # ---- helpers ------------------------------------------------------------------------------
    def thrust_command(self, action: Array, params: ROVTaskParams) -> Array:
        """Normalised action -> commanded thruster forces [N] (8), within the vehicle's T200 limits."""
        xp = namespace(action, params)
        v = params.vehicle
        t_max, t_min = xp.asarray(v.thrust_max), xp.asarray(v.thrust_min)
        if params.control == "thrusters":
            return rv.command_to_thrust(action, v)
        f = xp.asarray(params.alloc_pinv) @ (action * xp.asarray(params.wrench_max))
        safe = xp.where(f == 0, 1.0, f)
        ratio = xp.where(f > 0, t_max / safe, xp.where(f < 0, t_min / safe, xp.inf))
        return f * xp.minimum(1.0, xp.min(ratio))

    def _power(self, f: Array, params: ROVTaskParams) -> Array:
        """Electrical power of the 8 thrusters [W]: P_max (|f| / f_limit)^1.5 each."""
        xp = namespace(f, params)
        v = params.vehicle
        lim = xp.where(f >= 0, xp.asarray(v.thrust_max), -xp.asarray(v.thrust_min))
        frac = xp.clip(xp.abs(f) / lim, 0.0, 1.0)
        return params.thruster_power_max * xp.sum(frac * xp.sqrt(frac))

    def _observe(self, s: ROVState, params: ROVTaskParams) -> Array:
        xp = namespace(s.meas_hist)
        m = seen_measurements(s.meas_hist, params.vehicle, params.dt)
        e_n, e_e = m[0] - s.station[0], m[1] - s.station[1]
        e_d = m[3] - s.station[2]
        psi = m[13]
        c, sn = xp.cos(psi), xp.sin(psi)
        dpsi = psi - s.psi_ref
        return xp.concatenate([
            stack(xp, [e_n, e_e, e_d, c * e_n + sn * e_e, -sn * e_n + c * e_e, xp.sin(dpsi), xp.cos(dpsi)]),
            m[4:10], m[10:13] / marine.GRAVITY, s.prev_action,
        ])

    # ---- Task API -----------------------------------------------------------------------------
    def reset(self, params: ROVTaskParams, normal: Array, uniform: Array) -> tuple[ROVState, Array]:
        xp = namespace(normal, uniform)
        smp = Samples(normal, uniform)
        on = params.sensor_noise
        imu_s = imu_init(params.imu, _zero_noise(smp.normal(IMU_INIT_NOISE_SIZE), on))
        usbl_s = position_init(params.usbl, _zero_noise(smp.normal(POSITION_INIT_NOISE_SIZE), on))
        depth_s = depth_init(params.depth, _zero_noise(smp.normal(DEPTH_INIT_NOISE_SIZE), on))
        n_cur = smp.normal(CURRENT_NOISE_SIZE)
        sym = 2.0 * smp.uniform(13) - 1.0
        u_cur = smp.uniform(2)
        smp.check_consumed()
        # station and initial state
        z0 = params.station_depth + 0.0 * sym[0]
        station = stack(xp, [0.0 * z0, 0.0 * z0, z0])
        psi_ref = math.pi * sym[0]
        p0 = station + stack(xp, [params.start_offset * sym[1], params.start_offset * sym[2],
                                 params.start_depth_offset * sym[3]])
        q0 = euler_to_quat(params.start_tilt * sym[4], params.start_tilt * sym[5],
                           wrap_angle(psi_ref + params.start_heading * sym[6]))
        nu0 = xp.concatenate([params.start_speed * sym[7:10], params.start_rate * sym[10:13]])
        x0 = xp.concatenate([p0, q0, nu0])
        # current: episode mean, initial value from the stationary law of the Gauss-Markov variations
        V_mean = params.current_speed_min + (params.current_speed_max - params.current_speed_min) * u_cur[0]
        beta_mean = math.pi * (2.0 * u_cur[1] - 1.0)
        cur_s, v_c = episode_current_reset(params, V_mean, beta_mean, n_cur)
        v_c = with_current_offset(v_c, params.vehicle)  # the total current (truth), incl. the current_ned effect
        # first measurements: the sensors' steady values at rest (noise-free), held until the first samples
        R = quat_to_rotmat(q0)
        f0 = -R.T @ xp.asarray([0.0, 0.0, marine.GRAVITY])
        psi0 = quat_to_euler(q0)[2]
        meas = xp.concatenate([p0, p0[2:3], nu0[0:3], nu0[3:6], f0, psi0[None]])
        thr = actuator_init(params.thruster, xp.zeros(N_THR))
        z = xp.zeros(())
        s = ROVState(x=x0, thruster=thr, current=cur_s, current_mean=stack(xp, [V_mean, beta_mean]), v_c=v_c,
                     imu=imu_s, usbl=usbl_s, depth=depth_s, dvl=dvl_init(params.dvl), mag=mag_init(params.mag),
                     meas_hist=init_history(meas, params.vehicle, params.dt), station=station,
                     psi_ref=psi_ref, prev_action=xp.zeros(self.action_size), time=z, energy=z, time_in_tolerance=z,
                     consts=self.constants(params, xp))
        return s, self._observe(s, params)

    def constants(self, params: ROVTaskParams, xp: Any) -> rv.ROVConstants:
        """M, M^-1, B_T, damping, W, B of the episode's vehicle (effects applied): ``ROVState.consts``."""
        return rv.rov_constants(params.vehicle, xp)

    def step(self, s: ROVState, action: Array, params: ROVTaskParams, normal: Array, uniform: Array) -> StepResult:
        # a diverging state overflows in numpy; the shell detects it (diverged) and keeps the last valid state
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            return self._step(s, action, params, normal, uniform)

    def _step(self, s: ROVState, action: Array, params: ROVTaskParams, normal: Array, uniform: Array) -> StepResult:
        xp = namespace(action, normal, s.x)
        smp = Samples(normal, uniform)
        on = params.sensor_noise
        n_imu = _zero_noise(smp.normal(IMU_NOISE_SIZE), on)
        n_usbl = _zero_noise(smp.normal(POSITION_NOISE_SIZE), on)
        n_depth = _zero_noise(smp.normal(DEPTH_NOISE_SIZE), on)
        n_dvl = _zero_noise(smp.normal(DVL_NOISE_SIZE), on)
        n_mag = _zero_noise(smp.normal(MAG_NOISE_SIZE), on)
        n_cur = smp.normal(CURRENT_NOISE_SIZE)
        u_imu, u_usbl, u_depth, u_dvl, u_mag = (smp.uniform(1) for _ in range(5))
        smp.check_consumed()
        dt = params.dt
        n_sub = params.substeps
        h = dt / n_sub
        veh = params.vehicle
        f_cmd = self.thrust_command(action, params)
        # current over this step: Gauss-Markov about the episode mean, linear in time between samples
        cur, v_c0, v_c1, a_c = episode_current_step(s.current, s.current_mean, params, n_cur)
        consts = s.consts  # M, M^-1, B_T, ... of the episode (computed at reset, effects applied)

        def substep(j, carry):
            x, thr, power = carry
            # thruster lag outputs at the RK4 stage times (exact), or the end value held over the substep
            thr, f, f_mid, f_end = actuator_stage_outputs(thr, f_cmd, params.thruster, h, params.actuator_sampling)
            # the current at the substep midpoint (the model adds current_ned), held over the substep: feeding it
            # at the stage times (as the AUV does) changed the error at 3 substeps by 1 % (0.096 ->
            # 0.097 x a gyro sample's noise; the C^1 |nu_r| nu_r damping dominates) and cost ~20 % at N = 4096
            v_c = v_c0 + a_c * ((j + 0.5) * h)
            x = rv.rov_step(x, f, veh, h, v_c, a_c, consts=consts, check=False, u_mid=f_mid, u_end=f_end)
            return x, thr, power + stage_mean(lambda ft: self._power(ft, params), f, f_mid, f_end) / n_sub

        x, thr, power = marine.fori(n_sub, substep, (s.x, s.thruster, xp.zeros((), dtype=s.x.dtype)), xp)
        # sensors (fed a finite copy of the truth: a diverged step is discarded by the shell anyway)
        xs = xp.where(xp.isfinite(x), x, 0.0)
        qs = xp.where(xp.sum(xs[3:7] * xs[3:7]) > 0.5, xs[3:7], xp.asarray([1.0, 0.0, 0.0, 0.0], dtype=x.dtype))
        R0, R1 = quat_to_rotmat(s.x[3:7]), quat_to_rotmat(qs)
        accel_n = (R1 @ xs[7:10] - R0 @ s.x[7:10]) / dt
        f_body = R1.T @ (accel_n - xp.asarray([0.0, 0.0, marine.GRAVITY]))
        f_body = xp.where(xp.isfinite(f_body), f_body, 0.0)
        imu_s, imu_m, imu_v = imu_step(s.imu, xs[10:13], f_body, params.imu, dt, n_imu, u_imu)
        usbl_s, p_m, p_v = position_step(s.usbl, xs[0:3], params.usbl, dt, n_usbl, u_usbl)
        depth_s, z_m, z_v = depth_step(s.depth, xs[2], params.depth, dt, n_depth, u_depth)
        dvl_s, v_m, v_v = dvl_step(s.dvl, xs[7:10], params.water_depth - xs[2], params.dvl, dt, n_dvl, u_dvl)
        v_m = measured_velocity(v_m, veh)  # DVL bias effect (identity without it)
        mag_s, m_m, m_v = mag_step(s.mag, qs, params.mag, dt, n_mag, u_mag)
        m = s.meas_hist[0]  # the held measurements of the previous step
        meas = xp.concatenate([
            xp.where(p_v > 0.5, p_m, m[0:3]), xp.where(z_v > 0.5, z_m, m[3])[None],
            xp.where(v_v > 0.5, v_m, m[4:7]), xp.where(imu_v > 0.5, imu_m, m[7:13]),
            xp.where(m_v > 0.5, m_m[3], m[13])[None],
        ])
        # metrics, reward, episode end (from the truth)
        err = x[0:3] - s.station
        dist = xp.sqrt(xp.sum(err * err))
        horiz = xp.sqrt(err[0] ** 2 + err[1] ** 2)
        psi = quat_to_euler(x[3:7])[2]
        e_psi = wrap_angle(psi - s.psi_ref)
        vel = x[7:10]
        speed = xp.sqrt(xp.sum(vel * vel))
        in_tol = (dist < params.tolerance) & (xp.abs(e_psi) < params.heading_tolerance)
        out = dist > params.bound
        broached = x[2] < params.broach_depth
        fail = out | broached
        n_a = float(self.action_size)
        reward = (0.5 * tracking_reward(err, 0.5) + 0.3 * tracking_reward(e_psi, 0.25)
                  + 0.2 * tracking_reward(vel, 0.2)
                  - 0.1 * power / (N_THR * params.thruster_power_max)
                  - 0.05 * xp.sum((action - s.prev_action) ** 2) / (4.0 * n_a)
                  - params.terminal_penalty * fail)
        new = ROVState(x=x, thruster=thr, current=cur, current_mean=s.current_mean,
                       v_c=with_current_offset(v_c1, veh), imu=imu_s, usbl=usbl_s, depth=depth_s,
                       dvl=dvl_s, mag=mag_s, meas_hist=push_history(s.meas_hist, meas),
                       station=s.station, psi_ref=s.psi_ref, prev_action=action * 1.0, time=s.time + dt,
                       energy=s.energy + power * dt,
                       time_in_tolerance=s.time_in_tolerance + dt * in_tol.astype(x.dtype), consts=s.consts)
        obs = self._observe(new, params)
        v_c_now = new.v_c
        dtype = x.dtype
        info = {
            "position_error": dist,
            "horizontal_error": horiz,
            "depth_error": xp.abs(err[2]),
            "heading_error": xp.abs(e_psi),
            "speed": speed,
            "in_tolerance": in_tol.astype(dtype),
            "time_in_tolerance": new.time_in_tolerance,
            "power": power,
            "energy": new.energy,
            "current_speed": xp.sqrt(xp.sum(v_c_now * v_c_now)),
            "out_of_bounds": out.astype(dtype),
            "broached": broached.astype(dtype),
        }
        return StepResult(new, obs, reward, fail, info)

    def diverged(self, s: ROVState, params: ROVTaskParams) -> Array:
        xp = namespace(s.x)
        finite = xp.all(xp.isfinite(s.x)) & xp.all(xp.isfinite(s.thruster.output))
        speed2 = xp.sum(s.x[7:10] * s.x[7:10])
        absurd = (speed2 > 25.0) | (xp.max(xp.abs(s.x[10:13])) > 10.0) | (xp.max(xp.abs(s.x[0:3])) > 1e4)
        return ~finite | absurd

    def truth(self, s: ROVState) -> Array:
        xp = namespace(s.x)
        return xp.concatenate([s.x, s.thruster.output, s.v_c])

    def render_data(self, s: ROVState, params: ROVTaskParams) -> dict[str, Array]:
        return {"position": s.x[0:3], "attitude": s.x[3:7], "target": s.station}


def _make():
    return env_initializers(lambda **kw: ROVTask(**kw))


class ROVStationKeepEnv(SixDofEnv):
    __doc__ = """BlueROV2 Heavy holds position and heading in a varying ocean current (``ROVStationKeep-v0``).

    Description:
        A BlueROV2 Heavy (8 T200 thrusters, vectored-6DOF frame; von Benzon et al. 2022 model, sea water,
        2.4 N positively buoyant) starts up to 1 m away from a station at 2 m depth, turned up to 0.5 rad from
        the station heading (random, U(-pi, pi)), and must hold position and heading against an ocean
        current. The current's mean speed is drawn per episode, U(0, 0.3) m/s, towards a random direction;
        speed and direction then wander as first-order Gauss-Markov processes (Fossen 2021, sec. 8.3; std
        0.05 m/s and 0.2 rad, time constant 60 s). The agent sees only the simulated navigation sensors.
        Frames: NED world (z down), FRD body; depth = z.

    Action Space:
        ``Box(-1, 1, (8,), float32)``: one normalised command per thruster (ArduSub vectored-6DOF order:
        1-4 horizontal front-right, front-left, rear-right, rear-left, vectored at 45 deg (positive thrust of
        1-2 points aft and outwards, of 3-4 forward and outwards); 5-8 vertical, same order). Command c
        maps to the T200's asymmetric thrust, ``f = 51.5 N * c`` for c >= 0 (forward, the stronger
        direction) and ``f = 40.2 N * c`` for c < 0 (T200 at 16 V), so a = 0 is zero thrust, a = +1 full
        forward and a = -1 full reverse thrust. Positive thrust of the vertical thrusters pushes down.
        With ``control="wrench"``: ``Box(-1, 1, (6,))`` body wrench [X, Y, Z, K, M, N] (FRD) scaled by
        ``wrench_max`` = (113.7 N, 113.7 N, 160.8 N, 35.1 N m, 19.3 N m, 30.4 N m) (the largest wrench the
        thrusters can produce along each axis in both directions) and allocated with the nominal
        pseudo-inverse of the allocation matrix; if a thruster would saturate, the whole thrust vector is
        scaled down (the wrench direction is kept).
        Actions outside [-1, 1] are clipped to the box; non-finite actions raise.
        Always in the loop: saturation at the T200 limits, a thrust slew-rate limit (500 N/s) and a
        first-order thruster lag (tau = 0.1 s: the T200 + ESC step response), integrated on every physics
        substep; the thruster outputs then drive :func:`sixdof.dynamics.rov.rov_step` (one RK4 substep,
        constants precomputed once per control step).

    Observation Space: ``Box(low, high, (24,), float32)`` (22 with ``control="wrench"``), from the sensors:

        | index | observation                                                    | unit  | bound      |
        |-------|----------------------------------------------------------------|-------|------------|
        | 0-1   | USBL fix minus station, north / east (NED)                     | m     | +-8        |
        | 2     | pressure depth minus station depth (positive = too deep)       | m     | +-8        |
        | 3-4   | horizontal error of 0-1 rotated into the compass heading frame | m     | +-8        |
        |       | (forward, right)                                               |       |            |
        | 5-6   | sin, cos of (compass heading - station heading)                | -     | +-1        |
        | 7-9   | DVL velocity over ground, body FRD (u, v, w)                   | m/s   | +-5        |
        | 10-12 | gyro, body FRD (p, q, r)                                       | rad/s | +-17.45    |
        | 13-15 | accelerometer specific force, body FRD (-1 g on z at rest)     | g     | +-18       |
        | 16-23 | previous action (16-21 with ``control="wrench"``)              | -     | +-1        |

        Position bounds are max(2 bound, bound + 5 m) (far outside the episode's bound), gyro and
        accelerometer bounds are the IMU's measurement ranges; values are clipped to the bounds.

        Sensors (each keeps its last good sample between its own samples, on dropout, or without DVL
        bottom lock; the first observation holds the noise-free values at the start; dropout probabilities
        are 0 by default, ``<sensor>.channel.dropout_prob`` in :class:`ROVTaskParams`):
        USBL (Cerulean ROV Locator): 1 Hz, 0.2 s latency, white noise sin(2 deg) x slant range (0.15 m per
        axis at the nominal 5 m) and a slow 1 deg wander (0.074 m, 60 s); depth: Bar30 (MS5837-30BA),
        20 Pa (2 mm) noise, 25 Hz; DVL: Water Linked A50, 1 % + 1 mm/s, 5 Hz, bottom lock 0.05-50 m altitude,
        < 2 m/s (seabed at 10 m); IMU: ADIS16448 noise densities and bias random walks; compass: LIS3MDL
        tilt-compensated heading (0.32 uT noise in the 48 uT Zurich field), 20 Hz.
        ``info["state"]`` holds the privileged ground truth (24): the 13-state [x, y, z (m, NED),
        q_w, q_x, q_y, q_z, u, v, w (m/s, body, earth-relative), p, q, r (rad/s)], the 8 thruster
        forces [N] and the current velocity [m/s, NED].

    Rewards (per step, bounded in [-0.15, 1]; from the true state):
        0.5 exp(-|p - p_s|^2 / 0.5^2) + 0.3 exp(-e_psi^2 / 0.25^2) + 0.2 exp(-|v|^2 / 0.2^2)
        - 0.1 P / (8 x 390 W) - 0.05 |a - a_prev|^2 / (4 n_a),
        where P is the thrusters' electrical power (T200 at 16 V: 390 W at full thrust, P ~ |f|^1.5). A
        terminal penalty ``terminal_penalty`` (10) is subtracted on the step that terminates the episode;
        a diverged step gives ``divergence_reward`` (-10).
        ``info`` at each step (scalar floats): position_error [m] (3-D, to the station), horizontal_error
        [m], depth_error [m], heading_error [rad], speed [m/s], in_tolerance (1 when position error < 0.25 m
        and heading error < 0.1 rad), time_in_tolerance [s, since reset], power [W], energy [J, since
        reset], current_speed [m/s], out_of_bounds, broached; plus state and diverged.

    Starting State: station (0, 0, 2) m NED with heading U(-pi, pi); position station + U(-1, 1) m
        (north, east) and U(-0.3, 0.3) m (depth); heading station heading + U(-0.5, 0.5) rad; roll, pitch
        U(-0.05, 0.05) rad; body velocity U(-0.1, 0.1) m/s and rates U(-0.05, 0.05) rad/s per axis; thrust
        zero; current at its episode mean plus a draw from the stationary Gauss-Markov law.

    Episode End:
        Termination: farther than ``bound`` (3 m) from the station, or broaching: the vehicle's origin
        shallower than ``broach_depth`` (0.13 m, the frame top at the surface).
        Truncation: the time limit (1000 steps = 100 s), or divergence (non-finite state, speed > 5 m/s,
        a body rate > 10 rad/s) with ``info["diverged"] = True``; the last valid observation is returned.

    Arguments (``gymnasium.make("ROVStationKeep-v0", **kwargs)`` or ``make_vec``):
        control: "thrusters" (default, 8 commands) or "wrench" (6-D body wrench through the allocation).
        dt (0.1 s) and substeps (3): control period and RK4 substeps (h = 33 ms keeps lambda h <= 0.97 for
            the fastest, 29 1/s, mode; 10 Hz is the thruster time constant and >30x the slow modes that
            need feedback; see :mod:`sixdof.envs.rov`). actuator_sampling ("stages": the thruster lag's exact
            output at the RK4 stage times; "end": the end-of-substep thrust held, 1st order; with substeps=5
            the trajectories before the stage sampling).
        sensor_noise (True): noise, biases, drifts; sensor_timing (True): sensor rates, latency, dropout
            (False: a fresh sample every step); thruster_lag (True): the first-order lag (the slew-rate limit
            and saturation stay); current (True): the ocean current.
        current_speed (0.3 m/s) and current_speed_min (0): range of the episode's mean current speed;
        current_speed_std (0.05 m/s), current_direction_std (0.2 rad), current_tau (60 s): its variations.
        thruster_tau (0.1 s), thrust_rate_limit (500 N/s): T200 dynamics.
        usbl_slant_range (5 m), usbl_rate_hz (1 Hz), usbl_latency (0.2 s): USBL fix; sensor_noise_scale (1):
            multiplies every sensor noise level. water_density (1026 kg/m^3; 1000 for fresh water).
        Any other :class:`ROVTaskParams` field as a keyword (station_depth, bound, tolerance, ...).
        params: a full :class:`ROVTaskParams` overriding the above, or just the vehicle, a
            :class:`~sixdof.dynamics.rov.ROVParams` (with or without identifiable effects, e.g.
            ``params=sixdof.identify.load("calibrated.json")``), which replaces the default vehicle.
            ``params.effects`` (name -> array, :data:`sixdof.dynamics.marine_effects.ROV_EFFECTS`; absent =
            neutral) act in the env exactly as in :func:`sixdof.dynamics.rov.rov_step`: ``current_ned`` [m/s,
            NED] added to the env's current (also with current=False), ``buoyancy_offset`` [N], ``cg_offset`` /
            ``cb_offset`` [m, FRD], ``added_mass_scale``, ``damping_linear_scale``, ``damping_quadratic_scale``,
            ``dead_band`` [N] and ``thrust_factor`` (8) on the thrusters after saturation; on the sensors
            ``velocity_bias`` [m/s, FRD] on the DVL channels and ``sensor_delay`` [s] (every
            measurement-derived observation delayed, interpolated between steps). Effect paths can be
            randomised (``"vehicle.effects.thrust_factor"`` once the effect is present).
        randomize: domain randomisation {dotted path: relative half-range r}, each reset scales the value by
            U(1 - r, 1 + r) (per element for arrays), seeded. Useful paths: "vehicle.mass" (rigid-body mass;
            weight is "vehicle.W"), "vehicle.B" (buoyancy), "vehicle.added_mass", "vehicle.damping_linear",
            "vehicle.damping_quadratic", "vehicle.r_b" (centre of buoyancy: scales the metacentric height),
            "vehicle.thrust_max", "vehicle.thrust_min", "thruster.tau", "thruster.rate_limit",
            "current_speed_max", "current.speed_sigma", "current.beta_sigma", "station_depth". (Do not randomise
            "vehicle.inertia" elementwise: it must stay symmetric.) The wrench allocation keeps the nominal
            geometry, so randomised thrusters act as model error.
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
""" + RESET_OPTIONS_DOC + """
    Version History:
        v0: initial release (sixdof 0.1.0); 1000 steps (100 s) per episode. Before the release: the
            thruster lag feeds the RK4 stages at their times and substeps 5 -> 3 (``actuator_sampling="end",
            substeps=5`` gives the earlier trajectories); the JAX noise comes from the counter stream
            (``noise_stream="split"`` gives the earlier draws).
    """

    __init__ = _make()[0]


class ROVStationKeepVectorEnv(SixDofVectorEnv):
    __doc__ = ("Native JAX vector version of :class:`ROVStationKeepEnv` "
               "(``gymnasium.make_vec('ROVStationKeep-v0', n)``).\n" + (ROVStationKeepEnv.__doc__ or ""))
    __init__ = _make()[1]

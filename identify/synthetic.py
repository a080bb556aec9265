"""Synthetic "measured" logs: closed-loop simulations with sensor noise and one undeclared effect.

* :func:`simulate_crazyflie` -- a Crazyflie 2.x (:func:`sixdof.dynamics.quadcopter.crazyflie`) flown by a
  cascaded PID (position PID -> thrust and attitude, attitude PID with integrators -> torque, nominal mixer,
  inverse Förster PWM map) along a CrazyPAD-like routine, with the true plant altered by one effect. It
  returns a :class:`~sixdof.identify.logs.FlightLog` with the CrazyPAD motor-log signal names (motor.m1..4,
  pwm.mN_pwm, pm.vbatMV, stateEstimate.x/y/z/vx/vy/vz/ax/ay/az/roll/yaw; pitch not logged), so the real-data
  path is exercised end to end.
* :func:`simulate_marine` -- REMUS 100 AUV or BlueROV2 Heavy ROV under exciting controls, with one effect,
  returning a :class:`~sixdof.identify.model_data.ModelData` ready for the loop (measured state with noise).

Effects are given as ``{parameter name: true value}`` in the layout of the matching model
(:class:`~sixdof.identify.quad_model.QuadModel` / :class:`~sixdof.identify.marine_model.MarineModel`), e.g.
``{"thrust_factor_3": 0.8}``, ``{"com_offset_x": 0.004, "com_offset_y": -0.003}``. The plant implements
them in the plant through the dynamics' one quad model: the parameter names are mapped through the QuadModel
specs' paths into a :class:`~sixdof.dynamics.quadcopter.QuadParams` (``mass``, ``motor_tau``, ``body_drag``,
``effects``), stepped by :func:`~sixdof.dynamics.quadcopter.quad_step` with the battery voltage as ``vbat``
and the library's rotor-speed lag.
``{"pendulum_mass": m}`` (kg; with ``pendulum_length`` [m, default 0.63] and ``pendulum_theta0`` [rad,
default 0.15]) hangs a swinging load near M3: an effect outside the library, which the loop must report as an
unexplained periodic residual near f = sqrt(g/L) / 2 pi.
Noise comes from ``numpy.random.default_rng(seed)`` drawn before the JAX scan.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any

import numpy as np

from sixdof.dynamics import quadcopter as qd
from sixdof.identify.model_data import ModelData
from sixdof.identify.logs import FlightLog, Signal

__all__ = [
    "simulate_crazyflie",
    "crazyflie_reference",
    "simulate_marine",
    "QUAD_CASES",
    "MARINE_CASES",
    "effect_of_params",
]

#: one synthetic case per quad library effect: (effect key, {param: value}) at two magnitudes each
QUAD_CASES: dict[str, list[dict[str, float]]] = {
    "battery_thrust": [{"battery_exponent": 1.5}, {"battery_exponent": 3.0}],
    "rotor_thrust_loss@3": [{"thrust_factor_3": 0.85}, {"thrust_factor_3": 0.7}],
    "rotor_thrust_loss@1": [{"thrust_factor_1": 0.9}, {"thrust_factor_1": 0.75}],
    "com_offset": [{"com_offset_x": -0.003, "com_offset_y": 0.003}, {"com_offset_x": 0.006, "com_offset_y": 0.0}],
    "mass_change": [{"mass_change": 0.003}, {"mass_change": 0.006}],
    "linear_drag": [{"drag_linear": 0.02}, {"drag_linear": 0.04}],
    "quadratic_drag": [{"drag_quadratic": 0.05}, {"drag_quadratic": 0.1}],
    "motor_time_constant": [{"motor_tau": 0.06}, {"motor_tau": 0.1}],
    "external_force": [{"external_force_z": -0.015}, {"external_force_z": 0.03}],
    "external_torque@z": [{"external_torque_z": 2e-4}, {"external_torque_z": -4e-4}],
    "ground_effect": [{"ground_effect_gain": 4.0}, {"ground_effect_gain": 8.0}],
    "rotor_drag_moment": [{"rotor_drag_moment": 1.5e-3}, {"rotor_drag_moment": 3e-3}],
}

#: marine cases per vehicle: effect key -> list of {param: value}
MARINE_CASES: dict[str, dict[str, list[dict[str, float]]]] = {
    "rov": {
        "ocean_current": [{"current_n": 0.2, "current_e": -0.1}, {"current_n": -0.1, "current_e": 0.3}],
        "buoyancy_offset": [{"buoyancy_offset": 3.0}, {"buoyancy_offset": -5.0}],
        "added_mass_mismatch": [{"added_mass_scale": 1.6}, {"added_mass_scale": 0.5}],
        "linear_damping_mismatch": [{"damping_linear_scale": 2.0}, {"damping_linear_scale": 0.4}],
        "quadratic_damping_mismatch": [{"damping_quadratic_scale": 1.5}, {"damping_quadratic_scale": 0.6}],
        "actuator_dead_zone": [{"dead_zone": 2.0}, {"dead_zone": 4.0}],
        "velocity_sensor_bias": [{"velocity_bias_u": 0.05, "velocity_bias_v": -0.04, "velocity_bias_w": 0.03},
                                 {"velocity_bias_u": -0.08, "velocity_bias_v": 0.0, "velocity_bias_w": 0.05}],
        "sensor_delay": [{"sensor_delay": 0.1}, {"sensor_delay": 0.2}],
        "thruster_loss@5": [{"thrust_factor_5": 0.7}, {"thrust_factor_5": 0.5}],
    },
    "auv": {
        "ocean_current": [{"current_n": 0.3, "current_e": -0.2}, {"current_n": -0.2, "current_e": 0.4}],
        "buoyancy_offset": [{"buoyancy_offset": 2.0}, {"buoyancy_offset": -3.0}],
        "added_mass_mismatch": [{"added_mass_scale": 1.6}, {"added_mass_scale": 0.5}],
        "linear_damping_mismatch": [{"damping_linear_scale": 3.0}, {"damping_linear_scale": 0.2}],
        "quadratic_damping_mismatch": [{"damping_quadratic_scale": 1.5}, {"damping_quadratic_scale": 0.6}],
        "actuator_dead_zone": [{"dead_zone": 0.03}, {"dead_zone": 0.06}],
        "velocity_sensor_bias": [{"velocity_bias_u": 0.05, "velocity_bias_v": -0.05, "velocity_bias_w": 0.03},
                                 {"velocity_bias_u": -0.1, "velocity_bias_v": 0.0, "velocity_bias_w": 0.05}],
        "sensor_delay": [{"sensor_delay": 0.1}, {"sensor_delay": 0.2}],
        "thruster_loss": [{"thrust_factor_1": 0.7}, {"thrust_factor_1": 0.5}],
    },
}


def effect_of_params(values: dict[str, float], model: Any) -> str | None:
    """The effect key of ``model`` whose parameters are exactly the keys of ``values`` (None if empty)."""
    if not values:
        return None
    keys = set(values)
    for e in model.effects.values():
        if set(e.params) == keys or (e.name in ("com_offset", "velocity_sensor_bias", "ocean_current", "cg_offset", "cb_offset")
                                     and keys <= set(e.params)):
            return e.key
    raise ValueError(f"no effect of {type(model).__name__} has the parameters {sorted(keys)}")


# ------------------------------------------------------------------------------------------ references
def _minjerk(a: float, b: float, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    s = np.clip(s, 0.0, 1.0)
    p = a + (b - a) * (10 * s**3 - 15 * s**4 + 6 * s**5)
    v = (b - a) * (30 * s**2 - 60 * s**3 + 30 * s**4)
    acc = (b - a) * (60 * s - 180 * s**2 + 120 * s**3)
    return p, v, acc


def crazyflie_reference(profile: str = "rich", dt: float = 0.005) -> dict[str, Any]:
    """Reference position/velocity/acceleration [m, m/s, m/s^2, ENU] at step ``dt`` [s].

    ``"crazypad"``: hover at 0.5 m, 2 m along x at ~0.3 m/s, back (the CrazyPAD routine without landings).
    ``"rich"`` (default): also a low hover at 5 cm (ground effect), climbs and descents at ~0.5 m/s
    (drag, mass vs. force) and altitude steps.
    """
    legs: list[tuple[tuple[float, float, float], float]]
    if profile == "crazypad":
        legs = [((0, 0, 0.06), 0.5), ((0, 0, 0.5), 2.5), ((0, 0, 0.5), 2.0), ((2, 0, 0.5), 7.0), ((2, 0, 0.5), 2.0),
                ((0, 0, 0.5), 7.0), ((0, 0, 0.5), 2.0), ((0, 0, 0.06), 2.5), ((0, 0, 0.06), 1.0)]
    elif profile == "rich":
        legs = [((0, 0, 0.08), 3.0), ((0, 0, 0.8), 2.5), ((0, 0, 0.8), 1.5), ((1.5, 0, 0.8), 4.0),
                ((1.5, 0, 0.3), 1.5), ((1.5, 0, 0.3), 1.0), ((1.5, 0, 1.0), 2.0), ((1.5, 0, 1.0), 1.0),
                ((0, 0, 1.0), 4.0), ((0, 0, 0.4), 1.5), ((0, 0, 0.9), 1.5), ((0, 0, 0.08), 3.0), ((0, 0, 0.08), 3.0)]
    else:
        raise ValueError(f"profile must be 'rich' or 'crazypad', got {profile!r}")
    start = np.array(legs[0][0], dtype=float)
    P, V, A = [], [], []
    cur = start
    for leg_target, dur in legs:
        target = np.array(leg_target, dtype=float)
        n = int(round(dur / dt))
        s = (np.arange(n) + 1) / n
        comp = [_minjerk(cur[j], target[j], s) for j in range(3)]
        P.append(np.stack([c[0] for c in comp], 1))
        V.append(np.stack([c[1] for c in comp], 1) / dur)
        A.append(np.stack([c[2] for c in comp], 1) / dur**2)
        cur = target
    return {"p": np.concatenate(P), "v": np.concatenate(V), "a": np.concatenate(A), "dt": dt}


# ----------------------------------------------------------------------------------------- crazyflie
#: effect parameters of the synthetic plant that are outside the library (a hanging load), with defaults
_PENDULUM_KEYS = {"pendulum_mass": 0.0, "pendulum_length": 0.63, "pendulum_theta0": 0.15}


def _quad_truth(effects: dict[str, float] | None, base: qd.QuadParams) -> tuple[dict[str, float], qd.QuadParams]:
    """(truth dict, true plant QuadParams): the QuadModel parameters named in ``effects`` mapped through their
    spec paths by :func:`sixdof.identify.mapping.params_from_theta` (the same mapping as the fit), plus the
    pendulum-load values."""
    from sixdof.identify.quad_model import QuadModel

    model = QuadModel(base)
    pend = dict(_PENDULUM_KEYS)
    vals = {}
    for k, v in (effects or {}).items():
        if k in pend:
            pend[k] = float(v)
        elif k in model.names:
            vals[k] = float(v)
        else:
            raise ValueError(f"unknown quad effect parameter {k!r}; known: {sorted(model.names + list(pend))}")
    theta = model.theta_from(vals)
    truth = model.theta_dict(theta)
    truth.update(pend)
    return truth, model.vehicle_params(theta)


@lru_cache(maxsize=4)
def _quad_sim_fn(dt: float, n_sub: int):
    import jax
    import jax.numpy as jnp

    from sixdof.dynamics.actuators import ActuatorParams, actuator_init, actuator_step
    from sixdof.dynamics.mixer import mixer_matrix
    from sixdof.dynamics.rotations import quat_to_euler, quat_to_rotmat

    def run(x0, ref_p, ref_v, ref_a, noise, vbat_oc, pend_p, plant_p, ctrl_p):
        J = jnp.asarray(ctrl_p.inertia)
        m_c = ctrl_p.mass
        g = ctrl_p.gravity
        Minv = mixer_matrix(ctrl_p)
        Kp = jnp.array([4.0, 4.0, 7.0])
        Kd = jnp.array([3.5, 3.5, 5.0])
        Ki = jnp.array([1.0, 1.0, 3.0])
        Kpa = jnp.array([260.0, 260.0, 90.0])
        Kda = jnp.array([24.0, 24.0, 14.0])
        Kia = jnp.array([250.0, 250.0, 60.0])
        # plant motors: the library's first-order rotor-speed lag with the true time constant
        motor_p = ActuatorParams(tau=plant_p.motor_tau * jnp.ones(4), u_min=0.0, u_max=plant_p.w_max)

        r_att = jnp.array([-0.03, 0.03, -0.01])  # m, FLU: string attachment near M3 (rear left), below the CG
        mp, Lp = pend_p[0], pend_p[1]

        def step(carry, inp):
            x, ip, ia, mot, Tsum_prev, pend, v_prev = carry
            pr, vr, ar, nz, voc = inp
            p, v, q, om = x[0:3], x[3:6], x[6:10], x[10:13]
            eul = quat_to_euler(q)
            p_e = p + 0.002 * nz[0:3]
            v_e = v + 0.005 * nz[3:6]
            eul_e = eul + jnp.deg2rad(0.2) * nz[6:9]
            om_e = om + 0.03 * nz[9:12]
            ep = pr - p_e
            ip = jnp.clip(ip + ep * dt, -0.5, 0.5)
            acmd = ar + Kp * ep + Kd * (vr - v_e) + Ki * ip
            acmd = jnp.concatenate([jnp.clip(acmd[:2], -4.0, 4.0), jnp.clip(acmd[2:], -5.0, 8.0)])
            cphi, cth = jnp.cos(eul_e[0]), jnp.cos(eul_e[1])
            T = m_c * (g + acmd[2]) / jnp.clip(cphi * cth, 0.7, 1.0)
            psi = eul_e[2]
            axb = jnp.cos(psi) * acmd[0] + jnp.sin(psi) * acmd[1]
            ayb = -jnp.sin(psi) * acmd[0] + jnp.cos(psi) * acmd[1]
            th_des = jnp.clip(axb / g, -0.35, 0.35)
            ph_des = jnp.clip(-ayb / g, -0.35, 0.35)
            e_att = jnp.stack([ph_des - eul_e[0], th_des - eul_e[1],
                               jnp.arctan2(jnp.sin(-psi), jnp.cos(-psi))])
            ia = jnp.clip(ia + e_att * dt, -0.5, 0.5)
            alpha = Kpa * e_att - Kda * om_e + Kia * ia
            tau = J @ alpha
            w2 = Minv @ jnp.concatenate([jnp.reshape(T, (1,)), tau])
            w2 = jnp.clip(w2, 0.0, ctrl_p.w_max**2)
            pwm = jnp.round(jnp.clip(qd.crazyflie_speed_to_pwm(jnp.sqrt(w2)), 0.0, 65535.0))
            # plant: Förster map, rotor-speed lag, then the one quad model with the true effects and battery
            w_nom = qd.crazyflie_pwm_to_speed(pwm)
            V = voc - 0.30 * Tsum_prev / (m_c * g)
            # hanging load: small-angle spherical pendulum driven by the suspension-point acceleration
            a_s = (v - v_prev) / dt
            th_p, om_p = pend[0:2], pend[2:4]
            om_p = om_p + dt * (-(g / Lp) * th_p - a_s[0:2] / Lp - 0.05 * om_p)
            th_p = th_p + dt * om_p
            pend = jnp.concatenate([th_p, om_p])
            F_str = mp * (g + a_s[2]) * jnp.stack([jnp.sin(th_p[0]), jnp.sin(th_p[1]), -jnp.cos(th_p[0]) * jnp.cos(th_p[1])])
            tau_str = jnp.cross(r_att, quat_to_rotmat(q).T @ F_str)
            x_new = x
            h_sub = dt / n_sub
            Tsum = 0.0 * V
            for _ in range(n_sub):  # commands held over the control period; lag and rigid body per substep
                w_prev = mot.output
                mot, w_next = actuator_step(mot, w_nom, motor_p, h_sub)
                w = 0.5 * (w_prev + w_next)
                x_new = qd.quad_step(x_new, w, plant_p, h_sub, f_ext_world=F_str, tau_ext_body=tau_str, vbat=V)
                Tsum = Tsum + jnp.sum(qd.rotor_thrusts(w, x_new, plant_p, V)) / n_sub
            acc = (x_new[3:6] - v) / dt
            out = jnp.concatenate([pwm, jnp.reshape(V, (1,)), p, v, acc, eul])
            return (x_new, ip, ia, mot, Tsum, pend, v), out

        w_h = jnp.sqrt(m_c * g / (4.0 * ctrl_p.k_T)) * jnp.ones(4)
        th0 = pend_p[2]
        init = (x0, jnp.zeros(3), jnp.zeros(3), actuator_init(motor_p, w_h), m_c * g,
                jnp.stack([th0, 0.6 * th0, 0.0, 0.0]), x0[3:6])
        _, outs = jax.lax.scan(step, init, (ref_p, ref_v, ref_a, noise, vbat_oc))
        return outs

    return jax.jit(run)


def simulate_crazyflie(
    effects: dict[str, float] | None = None,
    seed: int = 0,
    *,
    profile: str = "rich",
    params: qd.QuadParams | None = None,
    log_rate: float = 100.0,
    sim_dt: float = 0.01,
    substeps: int = 4,
    noise_scale: float = 1.0,
    v_start: float = 4.15,
    v_drop: float = 0.3,
    source: str | None = None,
) -> FlightLog:
    """Simulate one closed-loop Crazyflie flight with the true effects ``effects`` and return its log.

    The controller runs at 1 / ``sim_dt`` (commands held, zero-order), the plant (motor lag and rigid body)
    in ``substeps`` RK4 steps per control period. Sensor noise (std, times ``noise_scale``): position 2 mm, velocity 5 mm/s (z) / 2 mm/s (x, y), roll 0.07 deg,
    yaw 0.01 deg, battery 6 mV (levels of the CrazyPAD logs); the controller sees position 2 mm, velocity
    5 mm/s, attitude 0.2 deg, gyro 0.03 rad/s noise. Battery: open-circuit ``v_start`` falling by ``v_drop``
    over the flight, 0.3 V sag at hover load. Logged at ``log_rate`` Hz (PWM = motor command, no firmware
    battery compensation), with one second on the ground (motors off) before and after.
    ``metadata["truth"]`` holds the true parameter values; the battery effect's reference voltage is
    ``params.v_ref`` (:data:`~sixdof.dynamics.quadcopter.CF_V_REF`, 3.7 V).
    """
    import jax.numpy as jnp

    base = params if params is not None else qd.crazyflie()
    truth, plant = _quad_truth(effects, base)
    ctrl = base
    ref = crazyflie_reference(profile, sim_dt)
    n = ref["p"].shape[0]
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal((n, 12))
    tt = np.arange(n) * sim_dt
    voc = v_start - v_drop * tt / tt[-1]
    x0 = qd.make_state(ref["p"][0])
    fn = _quad_sim_fn(float(sim_dt), int(substeps))
    pend = jnp.asarray([truth["pendulum_mass"], truth["pendulum_length"], truth["pendulum_theta0"]])
    outs = np.asarray(fn(jnp.asarray(x0), jnp.asarray(ref["p"]), jnp.asarray(ref["v"]), jnp.asarray(ref["a"]),
                         jnp.asarray(noise), jnp.asarray(voc), pend, plant, ctrl))
    if not np.all(np.isfinite(outs)):
        raise RuntimeError("synthetic Crazyflie simulation diverged")
    every = max(1, int(round(1.0 / (log_rate * sim_dt))))
    o = outs[::every]
    # one second on the ground (motors off, z = 0) before and after the flight, as in a real log
    ng = int(round(log_rate))
    ground = np.zeros((ng, o.shape[1]))
    ground[:, 4] = v_start + 0.3  # no load: no sag
    g_pre = ground.copy()
    g_pre[:, 5:8] = [o[0, 5], o[0, 6], 0.0]
    g_post = ground.copy()
    g_post[:, 5:8] = [o[-1, 5], o[-1, 6], 0.0]
    g_post[:, 4] = v_start - v_drop + 0.3
    o = np.concatenate([g_pre, o, g_post])
    t = 1.0 + np.arange(o.shape[0]) / log_rate
    lnoise = rng.standard_normal((o.shape[0], 12)) * noise_scale
    pwm = o[:, 0:4]
    V = o[:, 4] + 0.006 * lnoise[:, 0]
    pos = o[:, 5:8] + 0.002 * lnoise[:, 1:4]
    vel = o[:, 8:11] + np.array([0.002, 0.002, 0.005]) * lnoise[:, 4:7]
    acc = o[:, 11:14] / 9.81 + 0.02 * lnoise[:, 7:10]
    eul = np.degrees(o[:, 14:17])
    roll = eul[:, 0] + 0.07 * lnoise[:, 10]
    yaw = eul[:, 2] + 0.01 * lnoise[:, 11]
    log = FlightLog(source=source or f"synthetic:crazyflie:seed{seed}", vehicle="crazyflie:synthetic")
    for i in range(4):
        log.add(Signal(f"motor.m{i + 1}", t, pwm[:, i], "1"))
        log.add(Signal(f"motor.m{i + 1}_norm", t, pwm[:, i] / 65535.0, "1"))
        log.add(Signal(f"pwm.m{i + 1}_pwm", t, pwm[:, i], "1"))
    log.add(Signal("pm.vbatMV", t, V * 1000.0, "mV"))
    log.add(Signal("pm.vbat", t, V, "V"))
    for j, ax in enumerate("xyz"):
        log.add(Signal(f"stateEstimate.{ax}", t, pos[:, j], "m"))
        log.add(Signal(f"stateEstimate.v{ax}", t, vel[:, j], "m/s"))
        log.add(Signal(f"stateEstimate.a{ax}", t, acc[:, j], "g0"))
    log.add(Signal("stateEstimate.roll", t, roll, "deg"))
    log.add(Signal("stateEstimate.yaw", t, yaw, "deg"))
    log.metadata.update({"format": "synthetic", "kind": "motor", "truth": truth, "effects": dict(effects or {}),
                         "seed": seed, "profile": profile, "drone": "synthetic", "condition": "synthetic"})
    return log


# -------------------------------------------------------------------------------------------- marine
@lru_cache(maxsize=4)
def _marine_sim_fn(vehicle: str, dt: float):
    import jax
    import jax.numpy as jnp

    from sixdof.dynamics import auv as _auv
    from sixdof.dynamics import rov as _rov

    plant = _rov.rov_step if vehicle == "rov" else _auv.auv_step

    def run(x0, U, p):
        # the vehicle's one model: its effects (current, buoyancy, actuators, ...) act inside the step
        def step(x, u):
            xn = plant(x, u, p, dt)
            return xn, xn

        _, xs = jax.lax.scan(step, x0, U)
        return jnp.concatenate([x0[None, :], xs[:-1]], axis=0)

    return jax.jit(run)


def _multisine(rng: np.random.Generator, n: int, dt: float, f_lo: float, f_hi: float, k: int = 8) -> np.ndarray:
    t = np.arange(n) * dt
    f = np.exp(rng.uniform(np.log(f_lo), np.log(f_hi), k))
    ph = rng.uniform(0, 2 * np.pi, k)
    s = np.sum(np.sin(2 * np.pi * f[None, :] * t[:, None] + ph[None, :]), axis=1)
    return s / np.max(np.abs(s))


def simulate_marine(
    vehicle: str,
    effects: dict[str, float] | None = None,
    seed: int = 0,
    *,
    duration: float = 60.0,
    dt: float = 0.02,
    noise_scale: float = 1.0,
    fc: float = 2.0,
) -> ModelData:
    """Simulate an open-loop excitation run of the AUV ("auv") or ROV ("rov") with the true ``effects`` and
    return the :class:`ModelData` of :class:`~sixdof.identify.marine_model.MarineModel` (measured state + noise).

    ROV: eight thruster forces, multisines (0.03-0.5 Hz) of +-25 N on the horizontal and +-20 N on the vertical
    thrusters around a heave/surge bias, plus a slow yaw; AUV: propeller 1000-1500 rpm, rudder and stern
    planes +-15 deg multisines. Noise: position 2 cm, attitude 0.3 deg, body velocity 5 mm/s (DVL), rates
    0.005 rad/s; ``metadata["truth"]`` holds the true values. The effects (``{parameter name: value}`` of
    :class:`~sixdof.identify.marine_model.MarineModel`) go into the vehicle params by the one mapping
    (``MarineModel.vehicle_params``); the plant is ``rov_step`` / ``auv_step`` on them (every physical and
    actuator effect inside the vehicle model), the DVL bias and the delay act through the dynamics' sensor
    functions (:func:`~sixdof.dynamics.marine_effects.measured_velocity`, ``seen_measurements``).
    """
    import jax.numpy as jnp

    from sixdof.dynamics import marine
    from sixdof.dynamics.marine_effects import delay_history_length, measured_velocity, seen_measurements
    from sixdof.dynamics.rotations import euler_to_quat, quat_multiply, quat_normalize
    from sixdof.identify.marine_model import MarineModel

    model = MarineModel(vehicle)
    tv = model.theta_dict(model.theta_from(effects or {}))
    p = model.vehicle_params(tv)  # the true plant: vehicle params with the true effects (identify.mapping)
    rng = np.random.default_rng(seed)
    n = int(round(duration / dt))
    if vehicle == "rov":
        U = np.zeros((n, 8))
        for i in range(4):
            U[:, i] = 25.0 * _multisine(rng, n, dt, 0.03, 0.5)
        for i in range(4, 8):
            U[:, i] = 4.0 + 20.0 * _multisine(rng, n, dt, 0.03, 0.5)
        x0 = marine.make_state((0, 0, 5.0), (0, 0, 0), (0.1, 0, 0, 0, 0, 0))
    else:
        U = np.zeros((n, 3))
        U[:, 0] = np.deg2rad(15.0) * _multisine(rng, n, dt, 0.02, 0.3)
        U[:, 1] = np.deg2rad(12.0) * _multisine(rng, n, dt, 0.02, 0.3)
        U[:, 2] = 1250.0 + 250.0 * _multisine(rng, n, dt, 0.01, 0.1, 4)
        x0 = marine.make_state((0, 0, 10.0), (0, 0, 0), (2.0, 0, 0, 0, 0, 0))
    fn = _marine_sim_fn(vehicle, float(dt))
    X = np.asarray(fn(jnp.asarray(x0), jnp.asarray(U), p))
    if not np.all(np.isfinite(X)):
        raise RuntimeError(f"synthetic {vehicle} simulation diverged")
    # sensors of the dynamics: the delay (measurement at t_k = state of t_k - d, interpolated on the
    # newest-first history, as the env sees it) and the DVL bias (measured = true + bias)
    L = delay_history_length(dt)
    hist = np.stack([X[np.clip(np.arange(n) - j, 0, n - 1)] for j in range(L)])  # (L, n, 13), newest first
    Xd = np.asarray(seen_measurements(hist.reshape(L, -1), p, dt)).reshape(n, 13)
    Xd[:, 3:7] /= np.linalg.norm(Xd[:, 3:7], axis=1, keepdims=True)
    ns = noise_scale
    z = rng.standard_normal((n, 12)) * ns
    Xm = Xd.copy()
    Xm[:, 0:3] += 0.02 * z[:, 0:3]
    dq = np.stack([np.asarray(euler_to_quat(*(np.deg2rad(0.3) * z[k, 3:6]))) for k in range(n)])
    Xm[:, 3:7] = np.stack([np.asarray(quat_normalize(quat_multiply(Xm[k, 3:7], dq[k]))) for k in range(n)])
    Xm[:, 7:13] = np.asarray(measured_velocity(Xd[:, 7:13], p))
    Xm[:, 7:10] += 0.005 * z[:, 6:9]
    Xm[:, 10:13] += 0.005 * z[:, 9:12]
    from sixdof.identify.marine_logs import marine_data

    md = marine_data(Xm, U, dt, vehicle, fc=fc, source=f"synthetic:{vehicle}:seed{seed}")
    md.meta["truth"] = tv
    md.meta["effects"] = dict(effects or {})
    return md


# ---------------------------------------------------------------------------------------------- studies
def confusion_study(vehicle: str = "quad", seeds: tuple[int, ...] = (0, 1, 2), *, magnitudes: tuple[int, ...] = (0, 1),
                    out: str | None = None, progress: Any = None, profile: str = "rich",
                    noise_scale: float = 1.0, tag: str = "") -> dict[str, Any]:
    """Run the loop on synthetic logs with each library effect (every magnitude of :data:`QUAD_CASES` /
    :data:`MARINE_CASES`, every seed) plus effect-free runs; return (and with ``out`` write as JSON and
    Markdown) the confusion table true effect -> first effect selected, parameter recovery errors and the
    held-out errors before / after. ``vehicle``: "quad", "auv" or "rov"."""
    import json
    import time
    from pathlib import Path

    from sixdof.identify.marine_model import MarineModel
    from sixdof.identify.quad_model import QuadModel
    from sixdof.identify.quad_logs import crazyflie_data
    from sixdof.identify.loop import run_loop

    model = QuadModel() if vehicle == "quad" else MarineModel(vehicle)
    cases = QUAD_CASES if vehicle == "quad" else MARINE_CASES[vehicle]
    todo: list[tuple[str | None, int, dict[str, float]]] = [(None, -1, {})] + [(k, i, v[i]) for k, v in cases.items() for i in magnitudes if i < len(v)]
    rows = []
    for key, mag, eff in todo:
        for seed in seeds:
            t0 = time.perf_counter()
            if vehicle == "quad":
                data = crazyflie_data(simulate_crazyflie(eff, seed=seed, profile=profile, noise_scale=noise_scale))
            else:
                data = simulate_marine(vehicle, eff, seed=seed, noise_scale=noise_scale)
            res = run_loop(model, data)
            dt = time.perf_counter() - t0
            est = {p: res.final_fit.values.get(p, float(model.theta_dict(res.theta)[p])) for p in eff}
            se = {p: res.final_fit.stderr.get(p) for p in eff}
            num = math.sqrt(sum((est[p] - v) ** 2 for p, v in eff.items()))
            den = math.sqrt(sum((v - model.spec(p).neutral) ** 2 for p, v in eff.items()))
            rel = {"effect": num / den} if eff else {}  # |estimate - truth| / |truth - nominal| over the effect
            row = {"true": key or "none", "magnitude": mag, "seed": seed, "effects": dict(eff),
                   "selected": res.effect_keys, "first": res.effect_keys[0] if res.effect_keys else "none",
                   "estimates": est, "stderr": se, "rel_error": rel,
                   "nrmse_before": res.error_before["overall"]["nrmse_mean"],
                   "nrmse_after": res.error_after["overall"]["nrmse_mean"], "runtime_s": dt}
            rows.append(row)
            if progress:
                progress(f"{vehicle} {row['true']:28s} mag {mag} seed {seed}: {res.effect_keys} "
                         f"rel.err {max(rel.values()) if rel else 0:.3g} ({dt:.1f} s)")
    labels = ["none"] + list(cases)
    table: dict[str, dict[str, Any]] = {t: {} for t in labels}
    for r in rows:
        table[r["true"]][r["first"]] = table[r["true"]].get(r["first"], 0) + 1
    from sixdof.identify.model_data import EQUIVALENT

    correct = sum(1 for r in rows if r["first"] == r["true"])
    equiv = sum(1 for r in rows if r["first"] == r["true"] or EQUIVALENT.get(r["true"]) == r["first"])
    exact = sum(1 for r in rows if r["selected"] == ([] if r["true"] == "none" else [r["true"]]))
    rec = {}
    for k in cases:
        errs = [max(r["rel_error"].values()) for r in rows if r["true"] == k and r["first"] == k]
        rec[k] = {"n": len(errs), "max_rel_error": max(errs) if errs else None,
                  "median_rel_error": float(np.median(errs)) if errs else None}
    result = {"vehicle": vehicle, "seeds": list(seeds), "magnitudes": list(magnitudes), "rows": rows,
              "profile": profile if vehicle == "quad" else None, "noise_scale": noise_scale,
              "confusion": table, "first_correct": correct, "first_correct_or_equivalent": equiv,
              "exactly_correct": exact, "n": len(rows),
              "recovery": rec}
    if out:
        p = Path(out)
        p.mkdir(parents=True, exist_ok=True)
        (p / f"confusion_{vehicle}{tag}.json").write_text(json.dumps(result, indent=1, default=float))
        (p / f"confusion_{vehicle}{tag}.md").write_text(confusion_markdown(result))
    return result


def _equiv_pairs():
    from sixdof.identify.model_data import EQUIVALENT

    return EQUIVALENT.items()


def confusion_markdown(result: dict[str, Any]) -> str:
    """Markdown of a :func:`confusion_study` result: confusion table, recovery errors, errors before/after."""
    tab = result["confusion"]
    cols = sorted({c for row in tab.values() for c in row} | set(tab), key=lambda c: (c != "none", c))
    L = [f"# Synthetic confusion table: {result['vehicle']} (profile {result.get('profile')}, noise x "
         f"{result.get('noise_scale', 1.0):g})", "",
         f"{result['n']} runs (seeds {result['seeds']}, magnitudes {result['magnitudes']}); first effect correct "
         f"{result['first_correct']}/{result['n']} (or an effect equivalent under this excitation, "
         f"{'; '.join(f'{a} ~ {b}' for a, b in _equiv_pairs())}: {result.get('first_correct_or_equivalent', '-')}"
         f"/{result['n']}); exactly the true effect and nothing else {result['exactly_correct']}/{result['n']}.", "",
         "| true \\ first selected | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
    for t, row in tab.items():
        L.append(f"| {t} | " + " | ".join(str(row.get(c, "")) for c in cols) + " |")
    L += ["", "Relative error = |estimate - truth| / |truth - nominal| over the effect's parameters "
          "(runs where the effect was named).", "",
          "| true effect | runs named | max rel. error | median rel. error | NRMSE before | NRMSE after |",
          "|---|---|---|---|---|---|"]
    for k, r in result["recovery"].items():
        rr = [x for x in result["rows"] if x["true"] == k]
        nb = float(np.mean([x["nrmse_before"] for x in rr])) if rr else float("nan")
        na = float(np.mean([x["nrmse_after"] for x in rr])) if rr else float("nan")
        mx = "-" if r["max_rel_error"] is None else f"{r['max_rel_error']:.3g}"
        md = "-" if r["median_rel_error"] is None else f"{r['median_rel_error']:.3g}"
        L.append(f"| {k} | {r['n']}/{len(rr)} | {mx} | {md} | {nb:.3g} | {na:.3g} |")
    extra = [x for x in result["rows"] if len(x["selected"]) > (0 if x["true"] == "none" else 1)]
    if extra:
        L += ["", "Runs with extra effects:", ""]
        for x in extra:
            L.append(f"- {x['true']} (mag {x['magnitude']}, seed {x['seed']}): {x['selected']}")
    return "\n".join(L) + "\n"

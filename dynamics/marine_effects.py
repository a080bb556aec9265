"""Identifiable marine effects: the ``"auv"`` and ``"rov"`` registries and the terms the marine models apply.

Frames: NED world, FRD body. Each effect is one entry of ``AUVParams.effects`` / ``ROVParams.effects``
(name -> parameter array, see :mod:`sixdof.dynamics.effects`); an absent entry is the neutral effect and costs
nothing (the models test the dict keys, which are static). One definition serves every caller: the env
step, the grey-box identification and the synthetic data generator all call the same vehicle functions.

Where each effect acts:

* **inside the equations of motion** (:func:`sixdof.dynamics.rov.rov_derivative` / ``rov_step``,
  :func:`sixdof.dynamics.auv.auv_derivative` / ``auv_step``; applied once per call in
  ``rov_constants`` / ``auv_constants``): ``current_ned`` (added to the ``v_c_n`` argument: callers pass
  only their *own* current), ``buoyancy_offset``, ``cg_offset``, ``cb_offset``, ``added_mass_scale``,
  ``damping_linear_scale``, ``damping_quadratic_scale`` and the actuator effects ``dead_band``,
  ``thrust_factor`` (ROV), ``fin_effectiveness``, ``propeller_factor`` (AUV), ``hull_lift_scale`` (AUV),
  ``munk_moment_scale`` (AUV; scales the Munk part of C_A(nu_r), :func:`sixdof.dynamics.auv.munk_coupling`).
  The actuator effects are folded into the derivative: callers pass the raw actuator outputs (ROV thruster
  forces [N], AUV [rudder rad, stern planes rad, propeller rpm]); the model saturates them and then applies
  :func:`apply_actuator_effects` (never call it before the derivative as well).
* **on the sensors** (called by the env, and by the identification on its data): ``velocity_bias``
  (:func:`measured_velocity`) and ``sensor_delay`` (:func:`init_history`, :func:`seen_measurements`).
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from sixdof.dynamics.backend import is_tracer, namespace
from sixdof.dynamics.effects import EffectRegistry, EffectSpec

Array = Any

__all__ = [
    "SENSOR_DELAY_MAX",
    "AUV_EFFECTS",
    "ROV_EFFECTS",
    "check_marine_effects",
    "effects_of",
    "dead_band",
    "apply_actuator_effects",
    "current_offset",
    "with_current_offset",
    "measured_velocity",
    "sensor_delay",
    "delay_history_length",
    "push_history",
    "delayed_sample",
    "init_history",
    "seen_measurements",
]

SENSOR_DELAY_MAX = 0.5  # s, largest sensor delay the identification fits and the envs simulate


# ------------------------------------------------------------------------------------------- term functions
def dead_band(u: Array, width: Array) -> Array:
    """Symmetric dead band of ``width``: 0 for |u| <= width, else u - width sign(u) (continuous)."""
    xp = namespace(u, width)
    return xp.where(xp.abs(u) > width, u - width * xp.sign(u), 0.0 * u)


def _offset(base: Array, value: Array) -> Array:
    """base + value (an additive effect on a model constant: Delta B [N], CG/CB shift [m, FRD])."""
    return base + value


def _scale(base: Array, value: Array) -> Array:
    """base * value (a multiplicative effect on a model constant or actuator output)."""
    return base * value


def effects_of(params: Any) -> Mapping[str, Any]:
    """``params.effects`` as a mapping ({} when the params carry none)."""
    eff = getattr(params, "effects", None)
    return eff if isinstance(eff, Mapping) else {}


def apply_actuator_effects(u: Array, params: Any) -> Array:
    """Actuator outputs after the actuator effects of ``params.effects`` (``u`` already saturated).

    ROV (``u`` (..., 8) thruster forces [N]): ``thrust_factor * dead_band(u, dead_band)``.
    AUV (``u`` (..., 3) = [delta_r, delta_s (rad), n (rpm)]): fins ``fin_effectiveness`` is a *lift* scale
    and is applied by the fin force model, not here; here the fin dead band [rad] and the propeller factor
    k as the shaft-speed factor sqrt(k) (propeller thrust ~ n^2, Fossen 2021 eq. 9.2).
    The vehicle models call this inside their derivative; it is exported for diagnostics and tests.
    """
    eff = effects_of(params)
    xp = namespace(u, params)
    if u.shape[-1] == 8:  # ROV thrusters
        if "dead_band" in eff:
            u = dead_band(u, eff["dead_band"])
        if "thrust_factor" in eff:
            u = u * xp.asarray(eff["thrust_factor"])
        return u
    if "dead_band" not in eff and "propeller_factor" not in eff:
        return u
    fins = u[..., :2]
    n = u[..., 2:3]
    if "dead_band" in eff:
        fins = dead_band(fins, eff["dead_band"])
    if "propeller_factor" in eff:
        n = n * xp.sqrt(xp.maximum(xp.asarray(eff["propeller_factor"]), 1e-12))
    return xp.concatenate([fins, n], axis=-1)


def current_offset(params: Any) -> Array:
    """The constant current ``effects["current_ned"]`` [m/s, NED] (zeros when absent). The vehicle models
    add it themselves (:func:`with_current_offset`); use this for reporting (e.g. the env's truth)."""
    eff = effects_of(params)
    xp = namespace(params)
    return xp.asarray(eff["current_ned"]) * 1.0 if "current_ned" in eff else xp.zeros(3)


def with_current_offset(v_c_n: Array, params: Any) -> Array:
    """``v_c_n + effects["current_ned"]`` [m/s, NED]; ``v_c_n`` itself when the effect is absent."""
    eff = effects_of(params)
    return v_c_n + eff["current_ned"] if "current_ned" in eff else v_c_n


def measured_velocity(nu: Array, params: Any) -> Array:
    """Body velocity as the DVL reports it: true + ``effects["velocity_bias"]`` [m/s, FRD].

    ``nu`` (..., 3) linear velocity, or (..., 6) [linear; angular] (the bias acts on the linear part)."""
    eff = effects_of(params)
    if "velocity_bias" not in eff:
        return nu
    xp = namespace(nu, params)
    b = xp.asarray(eff["velocity_bias"])
    if nu.shape[-1] == 6:
        b = xp.concatenate([b, xp.zeros(3, dtype=b.dtype)])
    return nu + b


def sensor_delay(params: Any) -> Array:
    """``effects["sensor_delay"]`` [s] (0.0 when absent)."""
    return effects_of(params).get("sensor_delay", 0.0)


# ------------------------------------------------------------------------------------------- registries
_COMMON = (
    EffectSpec("current_ned", (3,), "m/s", 0.0,
               "constant ocean current, NED, added to the caller's current v_c_n (Fossen 2021 eq. 10.11)",
               with_current_offset),
    EffectSpec("buoyancy_offset", (), "N", 0.0, "buoyancy change Delta B: B -> B + Delta B (ballast, trapped "
               "air, water density)", _offset),
    EffectSpec("cg_offset", (3,), "m", 0.0, "CG shift, body FRD: r_g -> r_g + c (M_RB and the weight moment "
               "r_g x f_g)", _offset),
    EffectSpec("cb_offset", (3,), "m", 0.0, "CB shift, body FRD: r_b -> r_b + c (buoyancy moment r_b x f_b)",
               _offset),
    EffectSpec("added_mass_scale", (), "1", 1.0, "added-mass matrix M_A -> s M_A (also C_A(nu_r), Munk moment)",
               _scale),
    EffectSpec("damping_linear_scale", (), "1", 1.0, "linear hull damping scale (ROV damping_linear, AUV D_lin)",
               _scale),
    EffectSpec("velocity_bias", (3,), "m/s", 0.0, "DVL bias, body FRD: measured = true + bias",
               measured_velocity),
    EffectSpec("sensor_delay", (), "s", 0.0,
               f"state measurements lag the controls by d in [0, {SENSOR_DELAY_MAX}] s (linear interpolation "
               "between control steps)", None),
)

ROV_EFFECTS = EffectRegistry("rov", _COMMON + (
    EffectSpec("damping_quadratic_scale", (), "1", 1.0, "quadratic damping scale (damping_quadratic)", _scale),
    EffectSpec("dead_band", (), "N", 0.0, "thruster force dead band after saturation: f -> dead_band(f)",
               apply_actuator_effects),
    EffectSpec("thrust_factor", (8,), "1", 1.0, "per-thruster thrust factor k_i (ArduSub order), after the "
               "dead band: f_i -> k_i f_i (a weak or fouled thruster)", apply_actuator_effects),
))

AUV_EFFECTS = EffectRegistry("auv", _COMMON + (
    EffectSpec("damping_quadratic_scale", (), "1", 1.0, "quadratic hull damping scale: D_quad, crossflow_cd and "
               "hull_cd0 alike", _scale),
    EffectSpec("dead_band", (), "rad", 0.0, "fin deflection dead band (rudder and stern planes) after saturation",
               apply_actuator_effects),
    EffectSpec("fin_effectiveness", (2,), "1", 1.0, "lift scale of the rudder pair and the stern-plane pair "
               "(C_L -> k C_L; drag unchanged)", _scale),
    EffectSpec("propeller_factor", (), "1", 1.0, "propeller thrust factor k, applied as the shaft-speed factor "
               "sqrt(k) (thrust ~ n^2, Fossen 2021 eq. 9.2)", apply_actuator_effects),
    EffectSpec("hull_lift_scale", (), "1", 1.0, "hull lift scale: hull_cl_alpha -> s hull_cl_alpha (lift and "
               "induced drag at r_cp; the term that opposes the Munk moment)", _scale),
    EffectSpec("munk_moment_scale", (), "1", 1.0, "Munk moment scale: the pitch/yaw rows of the lower-left block "
               "-S(a) of C_A(nu_r) (Munk moments (A33-A11) u w, (A11-A22) u v) and their skew partners in the "
               "upper-right block (the forces from q, r) times s; C_A stays skew-symmetric (work-free); s = 0 is "
               "Fossen's remus100 C_A (sixdof.dynamics.auv.munk_coupling)", _scale),
))

_NONNEGATIVE = ("added_mass_scale", "damping_linear_scale", "damping_quadratic_scale", "dead_band",
                "thrust_factor", "fin_effectiveness", "propeller_factor", "hull_lift_scale", "munk_moment_scale")


def check_marine_effects(registry: EffectRegistry, effects: Mapping[str, Any]) -> None:
    """Raise ValueError naming an unknown effect, a bad shape, a non-finite or an out-of-range value."""
    registry.check(effects)
    for name, value in effects.items():
        if value is None or type(value) is object or is_tracer(value):
            continue
        a = np.asarray(value, dtype=np.float64)
        unit = registry[name].unit
        if name in _NONNEGATIVE and np.any(a < 0):
            raise ValueError(f"effect {name} must be non-negative [{unit}], got {a.tolist()}")
        if name == "sensor_delay" and not 0.0 <= float(a) <= SENSOR_DELAY_MAX:
            raise ValueError(f"effect sensor_delay must be in [0, {SENSOR_DELAY_MAX}] s, got {float(a)!r}")


# ------------------------------------------------------------------------------------------- sensor delay
def delay_history_length(dt: float) -> int:
    """Number of past measurement vectors an env keeps to delay them by up to SENSOR_DELAY_MAX at step dt."""
    return int(math.ceil(SENSOR_DELAY_MAX / float(dt) - 1e-9)) + 2


def push_history(history: Array, sample: Array) -> Array:
    """(L, n) history, newest first, with ``sample`` (n,) pushed in front and the oldest dropped."""
    xp = namespace(history, sample)
    return xp.concatenate([sample[None, :], history[:-1]], axis=0)


def delayed_sample(history: Array, delay: Array, dt: float) -> Array:
    """The sample of ``delay`` [s] ago from a newest-first ``history`` (L, n) taken every ``dt`` [s]:
    linear interpolation between neighbouring entries; delays beyond the history are clipped to its end."""
    xp = namespace(history, delay)
    L = history.shape[0]
    s = xp.clip(delay / dt, 0.0, float(L - 1))
    i = xp.floor(s)
    f = s - i
    idx = xp.arange(L)
    w = (1.0 - f) * (idx == i) + f * (idx == i + 1)  # one-hot weights: works traced, no dynamic indexing
    return w.astype(history.dtype) @ history


def init_history(meas: Array, params: Any, dt: float) -> Array:
    """Initial newest-first measurement history: ``meas`` repeated; a single entry unless the vehicle
    ``params`` has a ``sensor_delay`` effect."""
    xp = namespace(meas)
    L = delay_history_length(dt) if "sensor_delay" in effects_of(params) else 1
    return xp.tile(meas[None, :], (L, 1))


def seen_measurements(history: Array, params: Any, dt: float) -> Array:
    """The measurements an observer sees now: the newest, or those ``effects["sensor_delay"]`` [s] ago."""
    eff = effects_of(params)
    if history.shape[0] == 1 or "sensor_delay" not in eff:
        return history[0]
    return delayed_sample(history, eff["sensor_delay"], dt)

"""Identifiable quadcopter effects: the ``"quad"`` registry and the terms :mod:`.quadcopter` applies.

Frames: ENU world (z up), FLU body. Each effect is one entry of ``QuadParams.effects`` (name -> array) and one
small term function below; absent entries cost nothing (the model only loops over the keys present). Two
stages, tagged on the spec:

* ``"thrust"``: a multiplicative factor on each rotor's thrust *and* rotor drag torque, ``term(value, x,
  params, vbat, xp) -> () or (4,)``. The factors multiply: :func:`rotor_thrust_scale`.
* ``"wrench"``: an extra force/torque, ``term(value, x, thrusts, v_air_body, params, xp) -> (f_world,
  f_body, tau_body)`` with ``None`` for a part it does not touch. The parts add: :func:`effect_wrench`.

Adding an effect = one term function + one :class:`QuadEffectSpec` in :data:`QUAD_EFFECTS`.

Mass, motor time constant and quadratic body drag are not effects: they are the ``QuadParams`` fields
``mass``, ``motor_tau`` / ``motor_tau_up`` and ``body_drag``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from sixdof.dynamics.atmosphere import density_ratio
from sixdof.dynamics.backend import Array, namespace, stack
from sixdof.dynamics.effects import EffectRegistry, EffectSpec

__all__ = [
    "QuadEffectSpec",
    "QUAD_EFFECTS",
    "THRUST_STAGE",
    "WRENCH_STAGE",
    "rotor_thrust_scale",
    "rotor_thrusts",
    "effect_wrench",
    "has_stage",
]

THRUST_STAGE = "thrust"
WRENCH_STAGE = "wrench"


@dataclass(frozen=True)
class QuadEffectSpec(EffectSpec):
    """An :class:`~sixdof.dynamics.effects.EffectSpec` with the model ``stage`` ("thrust" or "wrench")."""

    stage: str = WRENCH_STAGE


# ------------------------------------------------------------------------------------ thrust-stage terms
def thrust_factor_term(k: Array, x: Array, params: Any, vbat: Array | None, xp: Any) -> Array:
    """Per-rotor factor k_i (4,) on thrust and rotor drag torque (motor order)."""
    return xp.asarray(k)


def battery_term(beta: Array, x: Array, params: Any, vbat: Array | None, xp: Any) -> Array:
    """(V / v_ref)^beta; V = ``vbat`` [V] (None: v_ref, i.e. factor 1)."""
    if vbat is None:
        return xp.ones(())
    return (vbat / params.v_ref) ** beta


def ground_effect_term(K: Array, x: Array, params: Any, vbat: Array | None, xp: Any) -> Array:
    """G(h) = 1 / max(1 - K (R / 4h)^2, 0.05), h = max(z_world, 2R), R = params.rotor_radius [m]."""
    R = params.rotor_radius
    h = xp.maximum(x[2], 2.0 * R)
    return 1.0 / xp.maximum(1.0 - K * (R / (4.0 * h)) ** 2, 0.05)


# ------------------------------------------------------------------------------------ wrench-stage terms
def com_offset_term(c: Array, x: Array, thrusts: Array, v_air_body: Array, params: Any, xp: Any):
    """Torque -c x [0, 0, T] [N m, FLU] of the total thrust T acting at -c from the shifted CoM."""
    c = xp.asarray(c)
    T = xp.sum(thrusts)
    return None, None, stack(xp, [-c[1] * T, c[0] * T, 0.0 * T])


def linear_drag_term(c: Array, x: Array, thrusts: Array, v_air_body: Array, params: Any, xp: Any):
    """Body force -c ⊙ v_air_body [N, FLU]."""
    return None, -xp.asarray(c) * v_air_body, None


def rotor_drag_moment_term(k: Array, x: Array, thrusts: Array, v_air_body: Array, params: Any, xp: Any):
    """Body torque k (v_y, -v_x, 0) [N m, FLU] of the body air velocity (rotor drag above the CoM)."""
    return None, None, k * stack(xp, [v_air_body[1], -v_air_body[0], 0.0 * v_air_body[0]])


def external_force_term(f: Array, x: Array, thrusts: Array, v_air_body: Array, params: Any, xp: Any):
    """Constant force [N, world ENU]."""
    return xp.asarray(f), None, None


def external_torque_term(t: Array, x: Array, thrusts: Array, v_air_body: Array, params: Any, xp: Any):
    """Constant torque [N m, body FLU]."""
    return None, None, xp.asarray(t)


QUAD_EFFECTS = EffectRegistry("quad", (
    QuadEffectSpec("thrust_factor", (4,), "1", 1.0,
                   "per-rotor thrust and rotor-drag-torque factor k_i, motor order (weak or damaged rotor)",
                   thrust_factor_term, THRUST_STAGE),
    QuadEffectSpec("battery_exponent", (), "1", 0.0,
                   "thrust ~ (V / v_ref)^beta, V the battery voltage input [V] (voltage-dependent motor speed "
                   "at a fixed command)", battery_term, THRUST_STAGE),
    QuadEffectSpec("ground_effect_gain", (), "1", 0.0,
                   "thrust x 1 / max(1 - K (R / 4h)^2, 0.05), h = max(z_world, 2R) [m], R = rotor_radius "
                   "(Cheeseman & Bennett, ARC R&M 3021, 1955; Sanchez-Cuevas et al., ICUAS 2017)",
                   ground_effect_term, THRUST_STAGE),
    QuadEffectSpec("com_offset", (3,), "m", 0.0,
                   "centre-of-mass offset from the rotor centroid, body FLU: torque -c x [0, 0, T]",
                   com_offset_term),
    QuadEffectSpec("linear_drag", (3,), "kg/s", 0.0,
                   "extra linear drag per body FLU axis: force -c ⊙ v_air_body", linear_drag_term),
    QuadEffectSpec("rotor_drag_moment", (), "N m/(m/s)", 0.0,
                   "moment k (v_y, -v_x, 0) of the body FLU air velocity (blade flapping / rotor drag above "
                   "the CoM; Mahony, Kumar & Corke, IEEE RAM 2012)", rotor_drag_moment_term),
    QuadEffectSpec("external_force", (3,), "N", 0.0, "constant external force, world ENU", external_force_term),
    QuadEffectSpec("external_torque", (3,), "N m", 0.0, "constant external torque, body FLU",
                   external_torque_term),
))


def _present(params: Any, stage: str) -> list[tuple[Any, Any]]:
    effects = getattr(params, "effects", None) or {}
    return [(spec.term, effects[name]) for name, spec in QUAD_EFFECTS.items()
            if name in effects and getattr(spec, "stage", WRENCH_STAGE) == stage]


def has_stage(params: Any, stage: str) -> bool:
    """True when ``params.effects`` holds an effect of ``stage`` (a static question: dict keys)."""
    return bool(_present(params, stage))


def _thrust_scale(xp: Any, x: Array, params: Any, vbat: Array | None) -> Array | None:
    """Product of the thrust-stage factors present (broadcast to (4,)), or None when there are none."""
    scale = None
    for term, value in _present(params, THRUST_STAGE):
        f = term(value, x, params, vbat, xp)
        scale = f if scale is None else scale * f
    if scale is None:
        return None
    return scale * xp.ones(4)


def _effect_wrench(xp: Any, x: Array, thrusts: Array, v_air_body: Array, params: Any):
    """(f_world, f_body, tau_body) summed over the wrench-stage effects present; None parts stay None."""
    out: list[Any] = [None, None, None]
    for term, value in _present(params, WRENCH_STAGE):
        for i, part in enumerate(term(value, x, thrusts, v_air_body, params, xp)):
            if part is not None:
                out[i] = part if out[i] is None else out[i] + part
    return tuple(out)


def rotor_thrust_scale(x: Array, params: Any, vbat: Array | None = None) -> Array:
    """(4,) factor on each rotor's thrust and drag torque from the thrust-stage effects (ones when none).

    ``x`` (13,) state (ENU/FLU; z_world = x[2] for the ground effect), ``vbat`` battery voltage [V] (None:
    ``params.v_ref``)."""
    xp = namespace(x, params, vbat)
    s = _thrust_scale(xp, x, params, vbat)
    return xp.ones(4) if s is None else s


def rotor_thrusts(w: Array, x: Array, params: Any, vbat: Array | None = None) -> Array:
    """Per-rotor thrust (4,) [N] along +z_b: sigma(h) k_T max(w, 0)^2 times :func:`rotor_thrust_scale`.

    ``w`` (4,) rotor speeds [rad/s], sigma = rho(h)/rho0 at h = ground_altitude + x[2] (1 when
    ``params.isa_density`` is False)."""
    xp = namespace(w, x, params, vbat)
    wc = xp.maximum(w, 0.0)
    w2 = wc * wc
    s = _thrust_scale(xp, x, params, vbat)
    if s is not None:
        w2 = s * w2
    sigma = density_ratio(params.ground_altitude + x[2]) if params.isa_density else 1.0
    return (sigma * params.k_T) * w2


def effect_wrench(x: Array, thrusts: Array, v_air_body: Array, params: Any) -> tuple[Array, Array, Array]:
    """Extra wrench of the wrench-stage effects: ``(f_world (3,) [N, ENU], f_body (3,) [N, FLU],
    tau_body (3,) [N m, FLU])`` for per-rotor ``thrusts`` (4,) [N] and the body air velocity
    ``v_air_body`` (3,) [m/s, FLU]. Zeros where no effect contributes."""
    xp = namespace(x, thrusts, v_air_body, params)
    parts = _effect_wrench(xp, x, thrusts, v_air_body, params)
    f_world, f_body, tau_body = (xp.zeros(3) if p is None else p for p in parts)
    return f_world, f_body, tau_body

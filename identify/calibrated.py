"""Calibrated parameters: the :class:`Calibration` record, its JSON file, and :func:`load` for the envs.

``calibrate`` runs the loop on baseline (known-good) data and returns a :class:`Calibration` (full parameter
vector of the grey-box model, the effects added, the flight-to-flight spread of every candidate);
``diagnose`` runs the loop on other data starting from that calibration. ``save_calibration`` writes
``calibrated.json`` (schema ``sixdof.identify.calibration/1``); :func:`load` reads it (or a report.json
that embeds one) and returns a dynamics parameter object of the vehicle:

* Crazyflie / PX4 quad: :class:`CalibratedQuadParams`, a :class:`~sixdof.dynamics.quadcopter.QuadParams`
  (so every quad env accepts it as ``vehicle=``) with ``mass``, ``motor_tau`` (and ``motor_tau_up`` scaled
  alike), ``k_drag_z`` (plus the identified extra linear drag at hover rotor speed) and ``body_drag[2]``
  changed, plus extension fields the nominal model lacks: ``thrust_factor`` (per rotor, relative to
  nominal), ``com_offset`` [m, FLU], ``battery_exponent`` / ``v_ref`` [V], ``external_force`` [N, ENU],
  ``external_torque`` [N m, FLU], ``ground_effect_gain`` / ``rotor_radius`` [m], ``rotor_drag_moment``
  [N m/(m/s)], and the static
  ``effects`` (keys in the order added). :func:`quad_effect_terms` turns them into the ``w``,
  ``f_ext_world`` and ``tau_ext_body`` arguments of :func:`sixdof.dynamics.quadcopter.quad_step`.
* AUV / ROV: :class:`CalibratedAUVParams` / :class:`CalibratedROVParams` (subclasses of the vehicle's
  parameters: buoyancy, added mass, damping changed) with ``current_ned`` [m/s], ``dead_zone``,
  ``velocity_bias`` [m/s, FRD], ``sensor_delay`` [s], ``thrust_factor``.

What an env must do to honour the extension fields (QuadParams itself has none of them): scale rotor i's
thrust by ``thrust_factor[i] * (V / v_ref)^battery_exponent * G(h)`` (e.g. rotor speed by the square root),
add ``-com_offset x [0, 0, T]``, ``external_torque`` and ``rotor_drag_moment (v_y, -v_x, 0)`` (body FLU
velocity) to the body torque and ``external_force`` to the world
force, i.e. pass the outputs of :func:`quad_effect_terms` to ``quad_step``. The marine envs honour the AUV/ROV
extension fields through :mod:`sixdof.dynamics.marine_effects` (the same functions the identification uses).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from sixdof.dynamics import quadcopter as qd
from sixdof.dynamics.marine_effects import SENSOR_DELAY_MAX
from sixdof.dynamics.params import array_field, params_dataclass, require_nonnegative, require_positive, static_field
from sixdof.identify.quad_model import CF_PWM_TO_RPM, CF_ROTOR_RADIUS, QuadModel
from sixdof.identify.greybox import GreyBoxModel
from sixdof.identify.marine_model import MarineModel
from sixdof.identify.model_data import ModelData

__all__ = [
    "Calibration",
    "CalibratedQuadParams",
    "CalibratedAUVParams",
    "CalibratedROVParams",
    "calibrate",
    "diagnose",
    "save_calibration",
    "load_calibration",
    "load",
    "to_params",
    "make_model",
    "model_config",
    "quad_effect_terms",
    "effect_records",
    "CALIBRATION_SCHEMA",
]

CALIBRATION_SCHEMA = "sixdof.identify.calibration/1"


# ------------------------------------------------------------------------------------------- params types
@params_dataclass
class CalibratedQuadParams(qd.QuadParams):
    """QuadParams plus the identified effects the nominal model lacks (see the module docstring)."""

    thrust_factor: np.ndarray = array_field(np.ones(4))  # -, per rotor (vehicle numbering), relative to nominal
    com_offset: np.ndarray = array_field(np.zeros(3))  # m, CoM offset from the rotor centroid, body FLU (z not identified)
    battery_exponent: float = 0.0  # -, thrust ~ (V / v_ref)^battery_exponent
    v_ref: float = 3.7  # V, reference battery voltage of the nominal thrust map
    external_force: np.ndarray = array_field(np.zeros(3))  # N, constant, world ENU
    external_torque: np.ndarray = array_field(np.zeros(3))  # N m, constant, body FLU
    drag_linear: float = 0.0  # kg/s, extra linear drag along z (already folded into k_drag_z at hover speed)
    ground_effect_gain: float = 0.0  # -, K_ge of G(h) = 1 / (1 - K_ge (R / 4h)^2)
    rotor_radius: float = CF_ROTOR_RADIUS  # m, R of the ground effect
    rotor_drag_moment: float = 0.0  # N m/(m/s), body torque k (v_y, -v_x, 0) from the body FLU velocity
    effects: tuple = static_field(())  # effect keys in the order the loop added them
    calibration_source: str = static_field("")

    def validate(self) -> None:
        super().validate()
        tf = np.asarray(self.thrust_factor, dtype=float)
        if tf.shape != (4,):
            raise ValueError(f"parameter thrust_factor must have shape (4,), got {tf.shape}")
        require_positive("thrust_factor", tf)
        for n in ("com_offset", "external_force", "external_torque"):
            a = np.asarray(getattr(self, n), dtype=float)
            if a.shape != (3,) or not np.all(np.isfinite(a)):
                raise ValueError(f"parameter {n} must be a finite 3-vector, got {a.tolist()}")
        require_positive("v_ref", self.v_ref, "V")
        require_nonnegative("ground_effect_gain", self.ground_effect_gain)
        require_positive("rotor_radius", self.rotor_radius, "m")


def quad_effect_terms(params: Any, x: Any, w: Any, vbat: Any = None, wind: Any = None) -> tuple[Any, Any, Any]:
    """(w_eff, f_ext_world, tau_ext_body) implementing the calibrated effects for ``quad_step``.

    ``x`` (13,) state (ENU/FLU), ``w`` (4,) commanded rotor speeds [rad/s], ``vbat`` battery voltage [V]
    (None: v_ref), ``wind`` (3,) air velocity [m/s, ENU] (None: still air; the drag moment uses the
    airspeed). Plain QuadParams give (w, 0, 0). Rotor speeds are scaled by sqrt(thrust factor x battery
    x ground effect) so thrust and rotor torque both scale with the factor.
    """
    from sixdof.dynamics.backend import namespace
    from sixdof.dynamics.rotations import quat_to_rotmat

    xp = namespace(x, w)
    if not isinstance(params, CalibratedQuadParams):
        z = xp.zeros(3)
        return w, z, z
    V = params.v_ref if vbat is None else vbat
    h = xp.maximum(x[2], 2.0 * params.rotor_radius)
    ge = 1.0 / xp.maximum(1.0 - params.ground_effect_gain * (params.rotor_radius / (4.0 * h)) ** 2, 0.05)
    s = xp.asarray(params.thrust_factor) * (V / params.v_ref) ** params.battery_exponent * ge
    w_eff = w * xp.sqrt(s)
    T = params.k_T * xp.sum(w_eff * w_eff)
    c = xp.asarray(params.com_offset)
    tau = -xp.cross(c, xp.stack([0.0 * T, 0.0 * T, T])) + xp.asarray(params.external_torque)
    v_air = x[3:6] if wind is None else x[3:6] - wind
    v_b = quat_to_rotmat(x[6:10]).T @ v_air  # body FLU airspeed
    tau = tau + params.rotor_drag_moment * xp.stack([v_b[1], -v_b[0], 0.0 * v_b[0]])
    return w_eff, xp.asarray(params.external_force), tau


def _marine_ext(base: type) -> type:
    @params_dataclass
    class Ext(base):  # type: ignore[misc, valid-type]
        current_ned: np.ndarray = array_field(np.zeros(3))  # m/s, constant ocean current, NED
        dead_zone: float = 0.0  # N (ROV thrusters) / rad (AUV fins), actuator dead band
        velocity_bias: np.ndarray = array_field(np.zeros(3))  # m/s, body FRD, velocity-sensor (DVL) bias
        sensor_delay: float = 0.0  # s, state measurements lag the controls
        thrust_factor: np.ndarray = array_field(np.ones(8 if base.__name__ == "ROVParams" else 1))  # -, per thruster
        effects: tuple = static_field(())
        calibration_source: str = static_field("")

        def validate(self) -> None:
            super().validate()
            for n in ("current_ned", "velocity_bias"):
                a = np.asarray(getattr(self, n), dtype=float)
                if a.shape != (3,) or not np.all(np.isfinite(a)):
                    raise ValueError(f"parameter {n} must be a finite 3-vector [m/s], got {a.tolist()}")
            require_nonnegative("dead_zone", self.dead_zone, "N" if base.__name__ == "ROVParams" else "rad")
            d = float(self.sensor_delay)
            if not 0.0 <= d <= SENSOR_DELAY_MAX:
                raise ValueError(f"parameter sensor_delay must be in [0, {SENSOR_DELAY_MAX}] s, got {d!r}")
            tf = np.asarray(self.thrust_factor, dtype=float)
            n_thr = 8 if base.__name__ == "ROVParams" else 1
            if tf.shape != (n_thr,):
                raise ValueError(f"parameter thrust_factor must have shape ({n_thr},), got {tf.shape}")
            require_nonnegative("thrust_factor", tf)

    return Ext


def _make_marine_types():
    from sixdof.dynamics.auv import AUVParams
    from sixdof.dynamics.rov import ROVParams

    A = _marine_ext(AUVParams)
    A.__name__ = A.__qualname__ = "CalibratedAUVParams"
    R = _marine_ext(ROVParams)
    R.__name__ = R.__qualname__ = "CalibratedROVParams"
    return A, R


CalibratedAUVParams, CalibratedROVParams = _make_marine_types()


# ------------------------------------------------------------------------------------------ calibration
@dataclass
class Calibration:
    """A calibrated grey-box model: vehicle, model configuration, full parameter values, effects, spread."""

    vehicle: str
    model_config: dict[str, Any]
    theta: dict[str, float]
    effects: list[dict[str, Any]] = field(default_factory=list)
    spread: dict[str, dict[str, float]] = field(default_factory=dict)
    baseline: dict[str, Any] = field(default_factory=dict)
    source: str | None = None

    def model(self) -> GreyBoxModel:
        return make_model(self.vehicle, self.model_config)

    def theta_vector(self, model: GreyBoxModel) -> np.ndarray:
        return model.theta_from(self.theta)

    @property
    def effect_keys(self) -> list[str]:
        return [e["key"] for e in self.effects]

    def to_json(self) -> dict[str, Any]:
        return {"schema": CALIBRATION_SCHEMA, "vehicle": self.vehicle, "model_config": self.model_config,
                "theta": self.theta, "effects": self.effects, "spread": self.spread, "baseline": self.baseline}


def model_config(model: GreyBoxModel) -> dict[str, Any]:
    """JSON-able constructor arguments of ``model`` (see :func:`make_model`)."""
    if isinstance(model, QuadModel):
        return {"kind": "quad", "thrust_map": model.thrust_map, "rotor_xy": model.rotor_xy.tolist(),
                "yaw_per_thrust": model.yaw_per_thrust.tolist(), "body_frame": model.body_frame,
                "hover_thrust": model.hover_thrust, "rotor_radius": model.rotor_radius, "name": model.name,
                "v_ref": model.v_ref}
    if isinstance(model, MarineModel):
        return {"kind": "marine", "vehicle": model.vehicle}
    raise TypeError(f"unsupported model {type(model).__name__}")


def make_model(vehicle: str, config: dict[str, Any] | None = None) -> GreyBoxModel:
    """The grey-box model of ``vehicle`` ("crazyflie", "px4", "quad", "auv", "rov") from a config dict."""
    cfg = dict(config or {})
    if vehicle in ("auv", "rov") or cfg.get("kind") == "marine":
        return MarineModel(cfg.get("vehicle", vehicle))
    if vehicle in ("crazyflie", "quad", "px4") or cfg.get("kind") == "quad":
        if not cfg or vehicle == "crazyflie" and "rotor_xy" not in cfg:
            return QuadModel(v_ref=cfg.get("v_ref", 3.7))
        return QuadModel(thrust_map=cfg["thrust_map"], rotor_xy=np.asarray(cfg["rotor_xy"]),
                         spin_km=np.asarray(cfg["yaw_per_thrust"]), body_frame=cfg["body_frame"],
                         hover_thrust=cfg["hover_thrust"], rotor_radius=cfg["rotor_radius"], name=cfg["name"],
                         v_ref=cfg["v_ref"])
    raise ValueError(f"unknown vehicle {vehicle!r}; use crazyflie, px4, auv or rov")


def _location(model: GreyBoxModel, key: str, theta: dict[str, float]) -> dict[str, Any]:
    e = model.effects[key]
    loc: dict[str, Any] = {}
    if e.name == "rotor_thrust_loss":
        i = int(e.location["rotor"])
        loc = {"rotor": i, "thrust_factor": theta[f"thrust_factor_{i}"]}
    elif e.name == "com_offset":
        loc = {"offset_m": [theta["com_offset_x"], theta["com_offset_y"], 0.0],
               "offset_frame": model.body_frame, "offset_z": "not observable from these data; reported 0"}
    elif e.name == "thruster_loss":
        i = int(e.location["thruster"])
        loc = {"thruster": i, "thrust_factor": theta[f"thrust_factor_{i}"]}
    elif "axis" in e.location:
        loc = {"axis": e.location["axis"]}
    return loc


def _at_bound(model: GreyBoxModel, name: str, value: float) -> bool:
    s = model.spec(name)
    return min(value - s.lower, s.upper - value) <= 1e-3 * (s.upper - s.lower)


def effect_records(model: GreyBoxModel, added: Sequence[dict[str, Any]], final_theta: np.ndarray,
                   stderr: dict[str, float], baseline_theta: np.ndarray | None = None) -> list[dict[str, Any]]:
    """JSON records of the effects in the order added: name, key, parameters (value, unit, stderr, nominal,
    change from the baseline calibration), improvement statistics and location (rotor / offset_m)."""
    th = model.theta_dict(final_theta)
    base = model.theta_dict(baseline_theta) if baseline_theta is not None else None
    out = []
    for order, a in enumerate(added, start=1):
        e = model.effects[a["key"]]
        params = []
        for p in e.params:
            rec = model.param_record(p, th[p], stderr.get(p))
            if base is not None:
                rec["baseline"] = base[p]
                rec["change_from_baseline"] = th[p] - base[p]
            params.append(rec)
        r = {"order": order, "name": e.name, "key": e.key, "description": e.description, "parameters": params,
             "improvement": {"heldout_relative": a["improvement"], "heldout_cost_before": a["heldout_cost_before"],
                             "heldout_cost_after": a["heldout_cost_after"], "delta_bic": a["delta_bic"],
                             "delta_aic": a["delta_aic"], "fold_improvements": a["fold_improvements"]},
             "alternatives": a.get("alternatives", []),
             "at_bound": [p for p in e.params if _at_bound(model, p, th[p])]}
        r.update(_location(model, e.key, th))
        out.append(r)
    return out


def calibrate(model: GreyBoxModel, parts: Sequence[ModelData], config: Any = None, *, spread: bool = True):
    """Run the loop on the baseline ``parts`` (one ModelData per file) and return (Calibration, LoopResult).

    For a quad with battery voltage the battery-effect reference ``v_ref`` is set to the mean airborne
    voltage of the baseline (so beta describes the dependence, not the level that mass already covers).
    """
    from sixdof.identify.model_data import concat_data
    from sixdof.identify.loop import LoopConfig, effect_spread, run_loop

    cfg = config or LoopConfig()
    data = concat_data(list(parts))
    if isinstance(model, QuadModel) and "vbat" in data.inputs and data.meta.get("has_vbat", True):
        model.v_ref = float(np.mean(data.inputs["vbat"][data.use]))
    res = run_loop(model, data, config=cfg)
    sp = effect_spread(model, parts, res.theta, cfg) if spread else {}
    eff = effect_records(model, res.added, res.theta, res.final_fit.stderr)
    cal = Calibration(_vehicle_name(model), model_config(model), model.theta_dict(res.theta), eff, sp,
                      {"files": sorted({s["file"] for s in data.sources if s.get("file")}),
                       "segments": data.sources})
    return cal, res


def diagnose(cal: Calibration, data: ModelData, config: Any = None, model: GreyBoxModel | None = None):
    """Run the loop on ``data`` starting from the calibration (its effects kept, new ones added as changes),
    with the calibration's flight-to-flight spread as the extra acceptance test. Returns the LoopResult."""
    from sixdof.identify.loop import LoopConfig, run_loop

    m = model or cal.model()
    cfg = dataclasses.replace(config) if config is not None else LoopConfig()
    if cal.spread and cfg.spread is None:
        cfg.spread = cal.spread
    return run_loop(m, data, theta0=cal.theta_vector(m), free=[], config=cfg)


def _vehicle_name(model: GreyBoxModel) -> str:
    if isinstance(model, QuadModel):
        return "crazyflie" if model.thrust_map == "crazyflie" else "px4"
    return model.vehicle


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    return x


def save_calibration(cal: Calibration, path: str | Path) -> Path:
    """Write ``cal`` as JSON (schema :data:`CALIBRATION_SCHEMA`)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    d = cal.to_json()
    d["params"] = _jsonable(_params_summary(to_params(cal)))
    p.write_text(json.dumps(_jsonable(d), indent=2))
    return p


def load_calibration(path: str | Path) -> Calibration:
    """Read a calibrated.json (or a report.json holding a ``calibration`` entry)."""
    p = Path(path)
    try:
        d = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{p}: not a readable calibration JSON ({exc})") from None
    if d.get("schema") != CALIBRATION_SCHEMA and isinstance(d.get("calibration"), dict):
        d = d["calibration"]
    if d.get("schema") != CALIBRATION_SCHEMA:
        raise ValueError(f"{p}: not a calibration file (schema {d.get('schema')!r}, expected {CALIBRATION_SCHEMA!r})")
    return Calibration(d["vehicle"], d["model_config"], {k: float(v) for k, v in d["theta"].items()},
                       d.get("effects", []), d.get("spread", {}), d.get("baseline", {}), str(p))


def _params_summary(params: Any) -> dict[str, Any]:
    out = {}
    for f in dataclasses.fields(params):
        v = getattr(params, f.name)
        out[f.name] = np.asarray(v).tolist() if isinstance(v, np.ndarray) else v
    return out


def to_params(cal: Calibration) -> Any:
    """The vehicle's dynamics parameter object with the calibration applied (see the module docstring)."""
    th = cal.theta
    keys = tuple(cal.effect_keys)
    if cal.vehicle in ("crazyflie", "px4"):
        flip = np.array([1.0, 1.0, 1.0])
        if cal.vehicle == "crazyflie":
            base = qd.crazyflie()
            m = float(base.mass) + th["mass_change"]
        else:  # PX4: airframe mass/inertia are not in the log: generic Iris (same motor order as PX4 quad-x)
            base = qd.iris()  # with the identified *relative* effects; FRD -> FLU for offsets and torques
            m = float(base.mass) * (1.0 + th["mass_change"])
            flip = np.array([1.0, -1.0, -1.0])
        tau = th["motor_tau"]
        ratio = tau / float(base.motor_tau) if tau > 0 else 1.0
        a, b = CF_PWM_TO_RPM
        w_hover = float(qd.hover_rotor_speed(base)) if cal.vehicle != "crazyflie" else (a * 40000.0 + b) * 2 * math.pi / 60.0
        kdz = float(base.k_drag_z) + max(th["drag_linear"], 0.0) / (4.0 * w_hover)
        bd = np.array([0.0, 0.0, max(th["drag_quadratic"], 0.0)])
        return CalibratedQuadParams(
            **{f.name: getattr(base, f.name) for f in dataclasses.fields(qd.QuadParams)
               if f.name not in ("mass", "motor_tau", "motor_tau_up", "k_drag_z", "body_drag")},
            mass=max(m, 1e-4), motor_tau=max(tau, 1e-4), motor_tau_up=max(float(base.motor_tau_up) * ratio, 1e-4),
            k_drag_z=kdz, body_drag=bd,
            thrust_factor=np.array([th[f"thrust_factor_{i}"] for i in range(1, 5)]),
            com_offset=flip * np.array([th["com_offset_x"], th["com_offset_y"], 0.0]),
            battery_exponent=th["battery_exponent"], v_ref=float(cal.model_config.get("v_ref", 3.7)),
            external_force=np.array([0.0, 0.0, th["external_force_z"]])
            * (1.0 if cal.vehicle == "crazyflie" else float(base.mass) * float(base.gravity)),
            external_torque=flip * np.array([th["external_torque_x"], th["external_torque_y"], th["external_torque_z"]])
            * (1.0 if cal.vehicle == "crazyflie" else float(base.mass) * float(base.gravity)),
            drag_linear=th["drag_linear"], ground_effect_gain=max(th["ground_effect_gain"], 0.0),
            rotor_drag_moment=th.get("rotor_drag_moment", 0.0)
            * (1.0 if cal.vehicle == "crazyflie" else float(base.mass) * float(base.gravity)),
            effects=keys, calibration_source=cal.source or "")
    if cal.vehicle in ("auv", "rov"):
        model = MarineModel(cal.vehicle)
        base = model.params
        ext = dict(current_ned=np.array([th["current_n"], th["current_e"], 0.0]), dead_zone=th["dead_zone"],
                   velocity_bias=np.array([th["velocity_bias_u"], th["velocity_bias_v"], th["velocity_bias_w"]]),
                   sensor_delay=th["sensor_delay"],
                   thrust_factor=np.array([th[f"thrust_factor_{i}"] for i in range(1, model.n_thrusters + 1)]),
                   effects=keys, calibration_source=cal.source or "")
        fields = {f.name: getattr(base, f.name) for f in dataclasses.fields(base)}
        if cal.vehicle == "rov":
            fields.update(B=float(base.B) + th["buoyancy_offset"],
                          added_mass=np.asarray(base.added_mass) * th["added_mass_scale"],
                          damping_linear=np.asarray(base.damping_linear) * th["damping_linear_scale"],
                          damping_quadratic=np.asarray(base.damping_quadratic) * th["damping_quadratic_scale"])
            return CalibratedROVParams(**fields, **ext)
        rho_g = float(base.rho) * float(base.gravity)
        s = th["damping_quadratic_scale"]
        fields.update(volume=float(base.volume) + th["buoyancy_offset"] / rho_g,
                      M_A=np.asarray(base.M_A) * th["added_mass_scale"],
                      D_lin=np.asarray(base.D_lin) * th["damping_linear_scale"],
                      D_quad=np.asarray(base.D_quad) * s, crossflow_cd=float(base.crossflow_cd) * s,
                      hull_cd0=float(base.hull_cd0) * s)
        return CalibratedAUVParams(**fields, **ext)
    raise ValueError(f"unknown vehicle {cal.vehicle!r} in calibration")


def load(path: str | Path) -> Any:
    """``sixdof.identify.load("calibrated.json")``: the calibrated dynamics parameters of the vehicle.

    Returns a :class:`CalibratedQuadParams` (a QuadParams; pass it as ``vehicle=`` to the quad envs),
    :class:`CalibratedAUVParams` or :class:`CalibratedROVParams`; ``.effects`` lists the added effects.
    """
    return to_params(load_calibration(path))

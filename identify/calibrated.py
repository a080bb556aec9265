"""Calibrated parameters: the :class:`Calibration` record, its JSON file, and :func:`load` for the envs.

``calibrate`` runs the loop on baseline (known-good) data and returns a :class:`Calibration` (full parameter
vector of the grey-box model, the effects added, the flight-to-flight spread of every candidate);
``diagnose`` runs the loop on other data starting from that calibration. ``save_calibration`` writes
``calibrated.json`` (schema ``sixdof.identify.calibration/1``); :func:`load` reads it (or a report.json
that embeds one) and returns a dynamics parameter object of the vehicle:

* Crazyflie / PX4 / full-state quad: a plain :class:`~sixdof.dynamics.quadcopter.QuadParams` (every quad env
  accepts it as ``params=`` / ``vehicle=``) made by :func:`sixdof.identify.mapping.params_from_theta` from the
  calibrated vector (the model's ``vehicle_params``): ``mass``, ``motor_tau`` (``motor_tau_up`` scaled alike),
  ``body_drag`` and ``.effects`` (name -> array of :data:`sixdof.dynamics.quad_effects.QUAD_EFFECTS`; effects at
  their neutral value are absent), so the env's dynamics apply exactly the identified model.
* AUV / ROV: a plain :class:`~sixdof.dynamics.auv.AUVParams` / :class:`~sixdof.dynamics.rov.ROVParams` (pass it
  as ``params=`` to the marine envs) made the same way (:meth:`MarineModel.vehicle_params`): nominal vehicle
  constants, ``.effects`` (name -> array of :data:`sixdof.dynamics.marine_effects.AUV_EFFECTS` /
  ``ROV_EFFECTS``: current_ned, buoyancy_offset, cg/cb_offset, scales, dead_band, thrust_factor /
  propeller_factor, fin_effectiveness, hull_lift_scale, velocity_bias, sensor_delay; neutral ones absent), which
  the vehicle's one model and the env's sensors apply.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from sixdof.identify.quad_model import QuadModel
from sixdof.identify.quad_state_model import QuadStateModel
from sixdof.identify.greybox import GreyBoxModel
from sixdof.identify.marine_model import MarineModel
from sixdof.identify.marine_sim_model import MarineSimModel

#: marine fitting methods: "simulation" (:class:`MarineSimModel`, the default) or "equation" (:class:`MarineModel`)
MARINE_FITS = ("simulation", "equation")
from sixdof.identify.model_data import ModelData

__all__ = [
    "Calibration",
    "calibrate",
    "diagnose",
    "save_calibration",
    "load_calibration",
    "load",
    "to_params",
    "make_model",
    "model_config",
    "effect_records",
    "default_nuisance",
    "CALIBRATION_SCHEMA",
]

CALIBRATION_SCHEMA = "sixdof.identify.calibration/1"


# ------------------------------------------------------------------------------------------- params types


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
    if isinstance(model, QuadStateModel):
        return {"kind": "quad_state", "v_ref": model.v_ref}
    if isinstance(model, MarineSimModel):
        return {"kind": "marine", "vehicle": model.vehicle, "fit": "simulation"}
    if isinstance(model, MarineModel):
        return {"kind": "marine", "vehicle": model.vehicle, "fit": "equation"}
    raise TypeError(f"unsupported model {type(model).__name__}")


def make_model(vehicle: str, config: dict[str, Any] | None = None) -> GreyBoxModel:
    """The grey-box model of ``vehicle`` ("crazyflie", "px4", "quad" (full-state
    :class:`~sixdof.identify.quad_state_model.QuadStateModel`), "auv", "rov") from a config dict."""
    cfg = dict(config or {})
    if vehicle in ("auv", "rov") or cfg.get("kind") == "marine":
        # calibrations saved before the simulation-error model have no "fit" key: they are equation error
        fit = cfg.get("fit", "simulation" if not cfg else "equation")
        if fit not in MARINE_FITS:
            raise ValueError(f"unknown marine fit {fit!r}; use one of {', '.join(MARINE_FITS)}")
        return (MarineSimModel if fit == "simulation" else MarineModel)(cfg.get("vehicle", vehicle))
    if vehicle == "quad" or cfg.get("kind") == "quad_state":
        return QuadStateModel(v_ref=cfg.get("v_ref"))
    if vehicle in ("crazyflie", "px4") or cfg.get("kind") == "quad":
        if not cfg or vehicle == "crazyflie" and "rotor_xy" not in cfg:
            return QuadModel(v_ref=cfg.get("v_ref", 3.7))
        return QuadModel(thrust_map=cfg["thrust_map"], rotor_xy=np.asarray(cfg["rotor_xy"]),
                         spin_km=np.asarray(cfg["yaw_per_thrust"]), body_frame=cfg["body_frame"],
                         hover_thrust=cfg["hover_thrust"], rotor_radius=cfg["rotor_radius"], name=cfg["name"],
                         v_ref=cfg["v_ref"])
    raise ValueError(f"unknown vehicle {vehicle!r}; use crazyflie, px4, quad, auv or rov")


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
    elif e.name in ("cg_offset", "cb_offset"):  # marine CG / CB shift, body FRD
        loc = {"offset_m": [theta[f"{e.name}_{a}"] for a in "xyz"], "offset_frame": model.body_frame}
    elif e.name == "fin_effectiveness":  # AUV fin pair
        fin = e.location["fin"]
        loc = {"fin": fin, "fin_effectiveness": theta[f"fin_effectiveness_{fin}"]}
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
        if a.get("confidence") is not None:  # flight-to-flight test of the change (loop: spread_test)
            r["confidence"] = a["confidence"]
        if a.get("selected_by"):
            r["selected_by"] = a["selected_by"]
        r.update(_location(model, e.key, th))
        out.append(r)
    return out


def default_nuisance(model: GreyBoxModel) -> tuple[str, ...]:
    """Parameters that legitimately differ from flight to flight and are fitted per file when a calibration
    has >= 3 baseline files: for :class:`QuadModel` the mass change (payload and battery mass; in the
    thrust channel also everything that scales the thrust-to-weight ratio per flight, e.g. the battery's
    state beyond the modelled voltage dependence); none for the other models."""
    if isinstance(model, QuadModel):
        return ("mass_change",)
    return ()


def calibrate(model: GreyBoxModel, parts: Sequence[ModelData], config: Any = None, *, spread: bool = True):
    """Run the loop on the baseline ``parts`` (one ModelData per file) and return (Calibration, LoopResult).

    For a quad with battery voltage the battery-effect reference ``v_ref`` is set to the mean airborne
    voltage of the baseline (so beta describes the dependence, not the level that mass already covers).

    Per-flight nuisance (``config.nuisance``; None: :func:`default_nuisance` when there are >= 3 files, else
    none): those parameters are fitted per file inside the loop (:class:`~sixdof.identify.loop.
    GroupNuisanceModel`), so the shared effects are selected and fitted on what the flights have in common: a
    battery-voltage dependence, for instance, is learnt from the voltage changes within each flight, not from
    the flights' different levels, which per-flight payload or battery differences would confound. The
    calibration holds their mean over the files (``theta``), their per-file values (``baseline["nuisance"]``)
    and their spread (``spread[p]`` with ``"nuisance": True``); the spread of every other parameter is
    measured with each file's nuisance fitted (:func:`~sixdof.identify.loop.effect_spread`), and ``diagnose``
    fits the nuisance per diagnosed file. Held-out errors then predict a held-out file with its own nuisance
    fitted on it (one parameter per file).
    """
    from sixdof.identify.model_data import concat_data
    from sixdof.identify.loop import LoopConfig, effect_spread, run_loop

    cfg = dataclasses.replace(config) if config is not None else LoopConfig()
    if cfg.nuisance is None:
        cfg.nuisance = default_nuisance(model) if len(parts) >= 3 else ()
    data = concat_data(list(parts))
    if isinstance(model, (QuadModel, QuadStateModel)) and "vbat" in data.inputs and data.meta.get("has_vbat", True):
        model.v_ref = float(np.mean(data.inputs["vbat"][data.use]))
    res = run_loop(model, data, config=cfg)
    theta = res.base_theta
    nuis: dict[str, Any] = {}
    for q, rec in res.nuisance.items():
        mean = float(theta[model.index([q])[0]])
        nuis[q] = [{"file": r["file"], "value": r["value"], "deviation": r["value"] - mean, "stderr": r["stderr"]}
                   for r in rec["per_flight"]]
    sp = effect_spread(model, parts, theta, cfg) if spread else {}
    for q, rows in nuis.items():
        if spread and len(rows) >= 3:
            sp[q] = {"std": float(np.std([r["deviation"] for r in rows], ddof=1)), "mean": 0.0, "n": len(rows),
                     "nuisance": True}
    eff = effect_records(res.model, res.added, res.theta, res.final_fit.stderr)
    base: dict[str, Any] = {"files": sorted({s["file"] for s in data.sources if s.get("file")}),
                            "segments": data.sources}
    if nuis:
        base["nuisance"] = nuis
    cal = Calibration(_vehicle_name(model), model_config(model), model.theta_dict(theta), eff, sp, base)
    return cal, res


def diagnose(cal: Calibration, data: ModelData | Sequence[ModelData], config: Any = None,
             model: GreyBoxModel | None = None):
    """Run the loop on ``data`` starting from the calibration (its effects kept, new ones added as changes),
    with the calibration's flight-to-flight spread as the extra acceptance test. Returns the LoopResult.

    ``data`` may be several files (a list, or concatenated with one ``groups`` value per file): a pooled
    diagnosis of flights of one condition, whose shared change is tested against the spread's standard error
    over that many flights (:func:`~sixdof.identify.loop.spread_test`). ``config.nuisance`` None: the
    calibration's nuisance parameters (spread entries marked ``nuisance``), fitted per diagnosed file as
    deviations from the baseline mean; ``config.search`` None: the set search is on, and ``min_confidence``
    None: 0.99, for :class:`QuadModel` (the other models keep the loop's defaults)."""
    from sixdof.identify.model_data import concat_data
    from sixdof.identify.loop import LoopConfig, run_loop

    if not isinstance(data, ModelData):
        data = concat_data(list(data))
    m = model or cal.model()
    cfg = dataclasses.replace(config) if config is not None else LoopConfig()
    if cal.spread and cfg.spread is None:
        cfg.spread = cal.spread
    if cfg.nuisance is None:
        cfg.nuisance = tuple(q for q, s in (cal.spread or {}).items() if s.get("nuisance") and q in m.names)
    if cfg.search is None:
        cfg.search = isinstance(m, QuadModel)
    if cfg.min_confidence is None and isinstance(m, QuadModel):
        cfg.min_confidence = 0.99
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
    if cal.vehicle not in ("crazyflie", "px4", "quad", "auv", "rov"):
        raise ValueError(f"unknown vehicle {cal.vehicle!r} in calibration")
    model: Any = make_model(cal.vehicle, cal.model_config)  # every model maps theta with params_from_theta
    return model.vehicle_params(model.theta_from({k: v for k, v in th.items() if k in set(model.names)}))


def load(path: str | Path) -> Any:
    """``sixdof.identify.load("calibrated.json")``: the calibrated dynamics parameters of the vehicle.

    Returns a :class:`~sixdof.dynamics.quadcopter.QuadParams` with ``.effects`` set (pass it as ``params=`` to
    the quad envs), or an :class:`~sixdof.dynamics.auv.AUVParams` / :class:`~sixdof.dynamics.rov.ROVParams` with ``.effects`` set (pass
    it as ``params=`` to the marine envs).
    """
    return to_params(load_calibration(path))

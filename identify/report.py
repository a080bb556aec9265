"""report.json and a Markdown report with plots for a loop result.

``report.json`` (schema ``sixdof.identify.report/1``) holds at least::

    data          files, segments used (file, t0, t1 [s, log clock], duration), unusable inputs with reasons,
                  sample rate, filter cutoffs
    body_frame    "FLU" (Crazyflie) or "FRD" (PX4, marine)
    channels      [{name, unit, filter_hz}]
    error_before  held-out (cross-validated) errors of the starting model (nominal, or the baseline
    error_after   calibration when diagnosing) and of the final model: per channel rmse / nrmse / fit_percent,
                  overall (mean NRMSE)
    effects       in the order added: name, key, parameters [{name, value, unit, stderr, nominal, ...}],
                  improvement {heldout_relative, delta_bic, ...}, and where it applies: ``rotor`` (1-based,
                  vehicle numbering) with ``thrust_factor`` (relative to nominal), ``offset_m`` [x, y, z] in
                  body_frame for a CoM shift, ``thruster`` for marine thrusters
    unexplained   remaining residual diagnostics per channel (whiteness, Ljung-Box p, periodicity with
                  ``dominant_frequency_hz``) and a one-line statement
    selection     loop settings, folds, per-iteration candidate tables (held-out cost, improvement, dBIC ...)
    runtime_s     wall time of this analysis

The Markdown report (``report.md``) shows the same with three figures: measured vs model before/after
(held-out predictions), residual autocorrelation with its 95 % bound, and residual spectra.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from sixdof.identify.calibrated import Calibration, _jsonable, effect_records

__all__ = ["REPORT_SCHEMA", "build_report", "write_report", "markdown", "plot_result", "validate_report",
           "MAX_NRMSE", "goodness_of_fit", "bound_notes", "verdict", "unit_text"]

#: default goodness-of-fit gate: the largest held-out NRMSE (``error_after``, per channel: RMSE / std of the
#: measured channel, so 1 = no better than predicting the mean) a baseline calibration may leave before it is
#: declared unable to explain its own baseline. Measured (this round, default loop settings): CrazyPAD E9
#: five normal flights f_thrust 0.81, thrust_center_x 0.67, thrust_center_y 1.12, yaw_arm 1.01; PX4
#: gps_interference.ulg 1.09 / 1.03 / 1.08 / 1.07 and battery_brownout.ulg 1.04 / 1.04 / 1.02 / 1.15 (the
#: thrust-pattern channels of steady flights carry little explainable variance, so ~1 is their normal level;
#: a clean synthetic Crazyflie hover gives 1.0 there and 0.04 in f_thrust); a synthetic Crazyflie log whose
#: motor commands were shuffled in 1 s blocks (x U(0.7, 1.3)) leaves f_thrust at 1.33. Quads: 1.25, between.
#: Marine (auv, rov): 1.5, not measured on real logs (none are shared); the issue's REMUS case left 66.
MAX_NRMSE = {"crazyflie": 1.25, "px4": 1.25, "quad": 1.25, "auv": 1.5, "rov": 1.5}

REPORT_SCHEMA = "sixdof.identify.report/1"


def _strip(d: Any) -> Any:
    """Drop private (underscore) keys and curves from nested diagnostics."""
    if isinstance(d, dict):
        return {k: _strip(v) for k, v in d.items() if not str(k).startswith("_")}
    if isinstance(d, list):
        return [_strip(v) for v in d]
    return d


def build_report(result: Any, *, vehicle: str, role: str = "diagnosis", calibration: Calibration | None = None,
                 unusable: Sequence[dict[str, str]] = (), runtime_s: float | None = None,
                 extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The report dict of a :class:`~sixdof.identify.loop.LoopResult` (``role``: "calibration" or "diagnosis")."""
    m, d = result.model, result.data
    files = sorted({s["file"] for s in d.sources if s.get("file")})
    base_theta = result.theta0 if role == "diagnosis" else None
    effects = effect_records(m, result.added, result.theta, result.final_fit.stderr, base_theta)
    chans = [{"name": c, "unit": d.units.get(c, ""), "filter_hz": d.fc_of(j)} for j, c in enumerate(d.channels)]
    cfg = result.config
    rep: dict[str, Any] = {
        "schema": REPORT_SCHEMA,
        "role": role,
        "vehicle": vehicle,
        "model": m.describe(),
        "body_frame": m.body_frame,
        "data": {"files": files, "segments": d.sources, "unusable": list(unusable), "sample_rate_hz": d.fs,
                 "samples_used": int(d.use.sum()), "duration_used_s": float(d.use.sum() / d.fs),
                 "warnings": sorted(set(d.meta.get("warnings", []))),
                 "command_signal": d.meta.get("command_signal")},
        "channels": chans,
        "error_before": {**result.error_before, "basis": f"held-out, {result.fold_kind}",
                         "model": "baseline calibration" if role == "diagnosis" else "nominal"},
        "error_after": {**result.error_after, "basis": f"held-out, {result.fold_kind}", "model": "final"},
        "effects": effects,
        "unexplained": result.unexplained,
        "diagnostics_before": _strip({ch: {k: v for k, v in e.items() if k != "cross_correlation"}
                                      for ch, e in result.diagnostics_before["channels"].items()}),
        "diagnostics_after": _strip(result.diagnostics_after["channels"]),
        "selection": {
            "config": {k: getattr(cfg, k) for k in ("folds", "max_effects", "min_improvement", "min_fold_fraction",
                                                    "bic_margin", "screen_top", "min_score", "max_correlation",
                                                    "spread_sigmas", "min_change")} if cfg else {},
            "folds": result.fold_kind,
            "iterations": _strip(result.iterations),
            "uses_normal_spread": bool(cfg is not None and cfg.spread),
        },
        "final_parameters": {n: {"value": result.final_fit.values[n], "stderr": result.final_fit.stderr[n],
                                 "unit": m.spec(n).unit} for n in result.free},
        "runtime_s": runtime_s if runtime_s is not None else result.timing_s.get("total"),
        "timing_s": result.timing_s,
    }
    last = result.iterations[-1] if result.iterations else None
    if last is not None and last.get("chosen") is None and last["evaluated"]:
        b = last["evaluated"][0]
        rep["best_rejected_candidate"] = {k: b.get(k) for k in ("key", "name", "improvement", "fold_wins", "delta_bic",
                                                                 "change_vs_normal_spread", "params",
                                                                 "rejected_because")}
    from sixdof.identify.loop import at_bound_rejections

    rep["at_bound_rejected"] = at_bound_rejections(result.iterations)
    if calibration is not None:
        rep["baseline"] = {"files": calibration.baseline.get("files", []), "calibration": calibration.source,
                           "effects": [{"key": e["key"], "name": e["name"],
                                        "parameters": {p["name"]: p["value"] for p in e["parameters"]}}
                                       for e in calibration.effects]}
    if extra:
        rep.update(extra)
    rep["at_bound_notes"] = bound_notes(rep)
    if role == "diagnosis":
        rep["verdict"] = verdict(rep)
    return _jsonable(rep)


def unit_text(unit: str | None) -> str:
    """A unit for people: "-" for dimensionless ("1", "" or None)."""
    return "-" if unit in (None, "", "1") else str(unit)


def goodness_of_fit(rep: dict[str, Any], max_nrmse: float) -> dict[str, Any]:
    """The goodness-of-fit gate of a calibration report: {passed, max_nrmse, worst [(channel, nrmse)], message}.

    Fails when any channel's held-out NRMSE after calibration (``error_after``) exceeds ``max_nrmse`` (or
    is not finite). ``message`` (only when failed) is one line: "model cannot explain the baseline: <worst
    channels with their NRMSE>; <residual evidence>"."""
    ch = rep["error_after"]["channels"]
    vals = [(c["name"], float(ch[c["name"]]["nrmse"])) for c in rep["channels"]]
    bad = sorted([(n, v) for n, v in vals if not (math.isfinite(v) and v <= max_nrmse)],
                 key=lambda nv: -nv[1] if math.isfinite(nv[1]) else -math.inf)
    out: dict[str, Any] = {"passed": not bad, "max_nrmse": float(max_nrmse),
                           "worst": sorted(vals, key=lambda nv: -nv[1] if math.isfinite(nv[1]) else -math.inf)[:3]}
    if bad:
        ev = rep.get("unexplained", {}).get("statement", "")
        out["failed_channels"] = bad
        out["message"] = ("model cannot explain the baseline: "
                          + ", ".join(f"{n} NRMSE {v:.3g}" for n, v in bad)
                          + f" (held-out, threshold {max_nrmse:g}); " + (ev or "no residual diagnostics"))
    return out


def bound_notes(rep: dict[str, Any]) -> list[str]:
    """One line per effect whose fitted parameter sits at a bound, in the report's effects (final fit) or
    rejected for it during selection: "<effect>: <param> at its bound <value>; not reported as a finding"."""
    lines = []
    for e in rep.get("effects", []):
        vals = {p["name"]: p["value"] for p in e.get("parameters", [])}
        for q in e.get("at_bound", []):
            lines.append(f"{e['key']}: {q} at its bound {_fmt(vals.get(q))}; not reported as a finding")
    for r in rep.get("at_bound_rejected", []):
        for q, v in r["params"].items():
            line = f"{r['key']}: {q} at its bound {_fmt(v)}; not reported as a finding"
            if line not in lines:
                lines.append(line)
    return lines


_ROTOR_HINT = "look for a damaged or loose propeller, a weak motor, or extra weight near M{r}"
_HINTS = {
    "com_offset": "look for a shifted battery or payload",
    "mass_change": "look for added or missing payload",
    "battery_thrust": "check the battery (sag under load, worn cells)",
    "motor_time_constant": "look for worn motors or ESC settings",
    "ocean_current": "an unmodelled water current",
    "buoyancy_offset": "check ballast and trapped air / flooded volumes",
    "thruster_loss": "look for a fouled or damaged thruster",
}


def _confidence_text(c: dict[str, Any] | None) -> str:
    """" (z = 4.8 against the flight-to-flight spread of 7 baseline flights, 3 flights pooled; 99.7 %
    confidence)" from a ``confidence`` / ``vs_baseline`` record; "" without one."""
    if not c or c.get("z") is None:
        return ""
    nf = int(c.get("n_flights") or 1)
    pooled = f", {nf} flights pooled" if nf > 1 else ""
    conf = c.get("confidence")
    ctext = f"; {100 * conf:.1f} % confidence" if conf is not None and conf < 0.9995 else "; > 99.9 % confidence"
    return (f" (z = {c['z']:.1f} against the flight-to-flight spread of {c.get('n_baseline')} baseline flights"
            f"{pooled}{ctext})")


def _per_flight_text(e: dict[str, Any]) -> str | None:
    """"rotor_thrust_loss@3 per flight: -5.1, -5.8, -5.3 % (the same sign in all 3)" or None."""
    c = e.get("confidence") or {}
    per = c.get("per_flight")
    if not per:
        return None
    pct = str(c.get("param", "")).startswith("thrust_factor")
    vals = ", ".join(f"{100 * x['change']:+.1f}" if pct else _fmt(x["change"], 3) for x in per)
    same = "the same sign in all" if c.get("same_sign") else "not the same sign in all"
    return f"{e['key']} per flight: {vals}{' %' if pct else ''} ({same} {len(per)})"


def _nuisance_finding(q: str, rec: dict[str, Any]) -> tuple[str | None, str | None]:
    """(finding sentence or None, caveat or None) for a per-flight nuisance's shift against the baseline."""
    vb = rec.get("vs_baseline")
    if not vb:
        return None, None
    dev = float(rec.get("mean_deviation", 0.0))
    if q == "mass_change":
        rel = rec.get("relative_to_mass")
        amount = f"{1000 * abs(dev):.1f} g" if rec.get("unit") == "kg" else f"{100 * abs(dev):.1f} % of the nominal mass"
        share = f"{100 * abs(rel):.1f} % " if rel is not None else ""
        if dev > 0:
            text = (f"the flights need {share}more thrust for their weight than the baseline flights (as if {amount} "
                    "heavier): look for added payload, a weaker battery, or propellers or motors that give less thrust")
        else:
            text = (f"the flights need {share}less thrust for their weight than the baseline flights (as if {amount} "
                    "lighter): look for missing payload, a fresher battery, or propellers that give more thrust")
    else:
        text = f"{q.replace('_', ' ')} differs from the baseline flights by {_fmt(dev, 3)} {unit_text(rec.get('unit'))}"
    if vb.get("finding"):
        return text + _confidence_text(vb), None
    if float(vb.get("z", 0.0)) < 2.0:  # unremarkable
        return None, None
    return None, (f"{text} - not a finding: z = {float(vb.get('z', 0.0)):.1f} against the flight-to-flight spread "
                  f"over {vb.get('n_flights')} flight(s), below the acceptance "
                  f"({100 * float(vb.get('confidence', 0.0)):.1f} % confidence)")


def _near_miss(rep: dict[str, Any], br: dict[str, Any] | None, z_min: float = 2.0) -> str | None:
    """"rotor_thrust_loss@3 (thrust_factor_3 = 0.957) comes close (z = 4.4, 98.9 % confidence)" when the best
    rejected candidate failed only the flight-to-flight spread test with z >= ``z_min``, else None."""
    if not br or not br.get("rejected_because") or (br.get("improvement") or 0.0) <= 0:
        return None
    if not all("flight-to-flight spread" in w for w in br["rejected_because"]):
        return None
    st = None
    for it in reversed((rep.get("selection") or {}).get("iterations", [])):
        st = next((r.get("spread_test") for r in it.get("evaluated", []) if r.get("key") == br["key"]), None)
        if st:
            break
    if not st or st.get("z", 0.0) < z_min:
        return None
    vals = ", ".join(f"{k} = {_fmt(v, 3)}" for k, v in (br.get("params") or {}).items())
    return (f"{br['key']} ({vals}) comes close (z = {st['z']:.1f}, {100 * st['confidence']:.1f} % confidence "
            "against the normal flights)")


def _marine_finding(e: dict[str, Any], ref: str, conf: str) -> str | None:
    """The sentence of a marine effect (fin pair, current, buoyancy), or None for the generic text."""
    vals = {p["name"]: p for p in e.get("parameters", [])}
    if e.get("name") == "fin_effectiveness":
        fin = e.get("fin", "fin")
        p = vals.get(f"fin_effectiveness_{fin}")
        if p is None:
            return None
        rel = float(p["value"]) / float(p.get("baseline", 1.0) or 1.0) - 1.0
        what = "rudder fins" if fin == "rudder" else "stern planes"
        return (f"the {what} give {abs(100 * rel):.0f} % {'less' if rel < 0 else 'more'} lift than in {ref}{conf}: "
                f"look for a damaged, bent or fouled {'rudder fin' if fin == 'rudder' else 'stern plane'} or a "
                "slipping fin linkage")
    if e.get("name") == "ocean_current" and "current_n" in vals:
        n = float(vals["current_n"]["value"]) - float(vals["current_n"].get("baseline", 0.0) or 0.0)
        ea = float(vals["current_e"]["value"]) - float(vals["current_e"].get("baseline", 0.0) or 0.0)
        towards = math.degrees(math.atan2(ea, n)) % 360.0
        return (f"a water current of {math.hypot(n, ea):.2f} m/s towards {towards:.0f} deg (north {n:.2f}, east "
                f"{ea:.2f} m/s) that the log does not declare{conf}")
    if e.get("name") == "buoyancy_offset" and "buoyancy_offset" in vals:
        p = vals["buoyancy_offset"]
        d = float(p["value"]) - float(p.get("baseline", 0.0) or 0.0)
        return (f"the vehicle is {abs(d):.1f} N {'more' if d > 0 else 'less'} buoyant than in {ref}{conf}: "
                + ("check for trapped air or lost ballast" if d > 0 else "check for flooding or added ballast"))
    return None


def _finding(e: dict[str, Any], role: str, marine_vehicle: bool = False) -> str:
    ref = ("the baseline logs" if marine_vehicle else "the baseline flights") if role == "diagnosis" else "nominal"
    conf = _confidence_text(e.get("confidence"))
    marine = _marine_finding(e, "the baseline logs" if role == "diagnosis" else "the nominal model", conf)
    if marine is not None:
        return marine
    if "rotor" in e and e.get("thrust_factor") is not None:
        p = next((p for p in e["parameters"] if p["name"].startswith("thrust_factor")), None)
        base = p.get("baseline", 1.0) if p else 1.0
        rel = float(e["thrust_factor"]) / float(base or 1.0) - 1.0
        more = "less" if rel < 0 else "more"
        return (f"rotor {e['rotor']} gives {abs(100 * rel):.0f} % {more} thrust than {ref}{conf}: "
                + _ROTOR_HINT.format(r=e["rotor"]))
    if "thruster" in e and e.get("thrust_factor") is not None:
        return (f"thruster {e['thruster']} gives {abs(100 * (float(e['thrust_factor']) - 1.0)):.0f} % "
                f"{'less' if float(e['thrust_factor']) < 1 else 'more'} thrust than nominal{conf}: "
                + _HINTS["thruster_loss"])
    if "offset_m" in e:
        off = e["offset_m"]
        return (f"the centre of mass is shifted by [{1000 * off[0]:.1f}, {1000 * off[1]:.1f}] mm "
                f"({e.get('offset_frame', '')} x, y) from {ref}{conf}: " + _HINTS["com_offset"])
    vals = ", ".join(f"{p['name']} = {_fmt(p['value'], 3)} {unit_text(p.get('unit'))}".replace(" -", "")
                     for p in e["parameters"])
    hint = _HINTS.get(e["name"])
    return f"{e['name'].replace('_', ' ')} ({vals}){conf}" + (f": {hint}" if hint else "")


def verdict(rep: dict[str, Any], near_tie: float = 0.8, small: float = 0.05) -> dict[str, Any]:
    """A plain verdict built from a report: {sentence, caveats [str]}.

    The sentence names the effects that are findings (added, no parameter at a bound) with their confidence
    against the flight-to-flight spread and what to look for, the best alternative that explains one almost
    as well (held-out improvement >= ``near_tie`` x the finding's, among the candidates of the same
    iteration), and a per-flight nuisance (mass) shift beyond the spread. Caveats: parameters at a bound,
    near-ties, effects that changed the held-out error by less than ``small`` (relative), the gate, the
    per-flight estimates of a pooled diagnosis, the independence assumption of pooling, a disagreement of
    the greedy selection and the set search, nuisance shifts below the acceptance, and for no finding the
    best rejected candidate with its reasons."""
    role = rep.get("role", "diagnosis")
    marine_vehicle = rep.get("vehicle") in ("auv", "rov")
    caveats: list[str] = []
    gate = rep.get("gate")
    if gate and not gate.get("passed", True):
        caveats.append(gate["message"])
    caveats += bound_notes(rep)
    found = [e for e in rep.get("effects", []) if not e.get("at_bound")]
    parts = []
    for k, e in enumerate(found):
        s = _finding(e, role, marine_vehicle)
        alts = [a for a in e.get("alternatives", [])
                if a.get("improvement", 0.0) >= near_tie * e["improvement"]["heldout_relative"] > 0]
        if alts:
            s += f"; {alts[0]['key']} explains it almost as well"
            caveats.append(f"near-tie: {alts[0]['key']} improves the held-out error by "
                           f"{100 * alts[0]['improvement']:.1f} % against {100 * e['improvement']['heldout_relative']:.1f} % "
                           f"for {e['key']}")
        if e["improvement"]["heldout_relative"] < small:
            caveats.append(f"{e['key']} changed the held-out error little "
                           f"({100 * e['improvement']['heldout_relative']:.1f} %)")
        pf = _per_flight_text(e)
        if pf:
            caveats.append(pf)
        parts.append(s)
    for q, rec in (rep.get("nuisance") or {}).items():
        ns, cav = _nuisance_finding(q, rec)
        if ns:
            parts.append(ns)
        if cav:
            caveats.append(cav)
    if parts:
        sentence = "; ".join(p if k == 0 else "also " + p for k, p in enumerate(parts)) + "."
        sentence = sentence[0].upper() + sentence[1:]
    else:
        what = (("the baseline logs" if marine_vehicle else "the baseline flights") if role == "diagnosis"
                else "the nominal model")
        n = int((rep.get("pooled") or {}).get("n_flights") or 1)
        sentence = f"No effect found: {'these flights are' if n > 1 else 'this log is'} consistent with {what}."
        br = rep.get("best_rejected_candidate")
        near = _near_miss(rep, br)
        if near:
            sentence = (f"No finding beyond the normal flight-to-flight variation, but {near}: "
                        + ("more flights of this condition pooled (--pool) would decide."
                           if n == 1 else "more flights would decide."))
        if br and br.get("improvement") is not None and br["improvement"] > 0:
            caveats.append(f"closest candidate {br['key']} (held-out improvement {100 * br['improvement']:.1f} %) "
                           "rejected: " + "; ".join(br.get("rejected_because") or []))
    n_pool = max([int((e.get("confidence") or {}).get("n_flights") or 1) for e in found]
                 + [int((rep.get("pooled") or {}).get("n_flights") or 1)])
    if n_pool > 1:
        caveats.append(f"pooled over {n_pool} flights: the confidence assumes they vary independently like the "
                       "baseline flights (e.g. battery re-seated between flights); flights flown back to back share "
                       "part of their deviation and the confidence is then optimistic")
    ss = rep.get("selection_search")
    if ss and not ss.get("agree", True):
        caveats.append("selection is path-dependent here: " + str(ss.get("statement", "")))
    return {"sentence": sentence, "caveats": caveats}


def validate_report(rep: dict[str, Any]) -> list[str]:
    """Problems with a report dict against the schema described in the module docstring (empty = valid)."""
    errs = []
    for k in ("data", "body_frame", "channels", "error_before", "error_after", "effects", "unexplained"):
        if k not in rep:
            errs.append(f"missing key {k!r}")
    if errs:
        return errs
    if rep["body_frame"] not in ("FLU", "FRD"):
        errs.append(f"body_frame must be FLU or FRD, got {rep['body_frame']!r}")
    for k in ("files", "segments"):
        if k not in rep["data"]:
            errs.append(f"data lacks {k!r}")
    names = [c["name"] for c in rep["channels"]]
    for k in ("error_before", "error_after"):
        e = rep[k]
        if "overall" not in e or "channels" not in e:
            errs.append(f"{k} needs 'channels' and 'overall'")
            continue
        for n in names:
            if n not in e["channels"]:
                errs.append(f"{k} lacks channel {n!r}")
            elif not {"rmse", "nrmse"} <= set(e["channels"][n]):
                errs.append(f"{k}[{n!r}] needs rmse and nrmse")
    for i, ef in enumerate(rep["effects"]):
        for k in ("name", "parameters", "improvement"):
            if k not in ef:
                errs.append(f"effects[{i}] lacks {k!r}")
        for p in ef.get("parameters", []):
            if not {"name", "value", "unit", "stderr"} <= set(p):
                errs.append(f"effects[{i}] parameter lacks name/value/unit/stderr: {p}")
        if ef.get("name") == "rotor_thrust_loss":
            r = ef.get("rotor")
            ok = isinstance(r, int) or (isinstance(r, list) and all(isinstance(x, int) for x in r))
            if not ok or "thrust_factor" not in ef:
                errs.append(f"effects[{i}] rotor_thrust_loss needs an int/list 'rotor' and 'thrust_factor'")
        if ef.get("name") == "com_offset":
            off = ef.get("offset_m")
            if not (isinstance(off, list) and len(off) == 3):
                errs.append(f"effects[{i}] com_offset needs offset_m [x, y, z]")
    u = rep["unexplained"]
    if "statement" not in u or "dominant_frequency_hz" not in u:
        errs.append("unexplained needs 'statement' and 'dominant_frequency_hz'")
    return errs


# ------------------------------------------------------------------------------------------------ plots
def _residual_curves(result: Any, max_lag_s: float = 5.0) -> dict[str, dict[str, dict[str, Any]]]:
    """The arrays the residual figures plot, per channel and for "before" / "after" (held-out predictions
    ``cv_pred_before`` / ``cv_pred_after`` against the filtered measurement, rows in ``data.use``), all in
    the channel's own units so that a residual that shrank shows as a smaller curve:

    ``rmse``, ``mean`` [unit]; ``t`` [s] and ``r`` [unit] (the residual over the used samples, segments
    concatenated); ``lags`` [s] and ``acov`` [unit^2], the autocovariance *about zero* (mean not removed,
    ``acov[0]`` = RMSE^2, a bias a flat floor mean^2), with ``bound`` [unit^2] = 1.96 RMSE^2 / sqrt(n), the 95 % band of white noise of
    that power; ``f`` [Hz] and ``psd`` [unit^2/Hz] (mean removed, :func:`sixdof.identify.residuals.spectrum`)
    and ``cum`` [unit^2] = mean^2 + the integral of ``psd`` from 0 to f (its last value ~ RMSE^2, so a bias
    shows at f = 0)."""
    from sixdof.identify.residuals import spectrum

    d = result.data
    segs = [(a, b) for a, b in d.use_segments if b - a >= 4]
    y = d.y_filtered
    out: dict[str, dict[str, dict[str, Any]]] = {}
    n = int(sum(b - a for a, b in segs))
    L = int(min(max(1, round(max_lag_s * d.fs)), max(1, min((b - a for a, b in segs), default=2) // 2)))
    for j, ch in enumerate(d.channels):
        fc = d.fc_of(j)
        out[ch] = {}
        for which, pred in (("before", result.cv_pred_before), ("after", result.cv_pred_after)):
            e = np.asarray(y[:, j] - pred[:, j], dtype=float)
            pieces = [e[a:b] for a, b in segs]
            r = np.concatenate(pieces) if pieces else np.zeros(0)
            ms = float(np.mean(r * r)) if r.size else float("nan")
            acov = np.zeros(L + 1)
            cnt = np.zeros(L + 1)
            for p in pieces:
                m = min(L + 1, p.size)
                F = np.fft.rfft(p, 2 * p.size)
                acov[:m] += np.fft.irfft(F * np.conj(F))[:m]
                cnt[:m] += p.size - np.arange(m)
            acov /= np.maximum(cnt, 1)  # unbiased per lag: a bias stays a flat mean^2 floor
            f, P = spectrum(e, segs, d.fs)
            keep = f <= (fc if fc else 0.5 * d.fs) * 1.5
            f, P = f[keep], P[keep]
            mean = float(np.mean(r)) if r.size else float("nan")
            df = float(f[1] - f[0]) if f.size > 1 else 0.0
            cum = mean * mean + np.concatenate([[0.0], np.cumsum(0.5 * (P[1:] + P[:-1]) * df)])
            out[ch][which] = {"rmse": math.sqrt(ms), "mean": mean, "t": np.arange(r.size) / d.fs, "r": r,
                              "lags": np.arange(L + 1) / d.fs, "acov": acov,
                              "bound": 1.96 * ms / math.sqrt(max(n, 1)), "f": f, "psd": P, "cum": cum}
    return out


def _unit_sq(unit: str | None) -> str:
    u = unit_text(unit)
    return "-" if u == "-" else (f"{u}^2" if u.isalnum() else f"({u})^2")


def _residual_figures(result: Any, max_points: int = 6000) -> list[tuple[Any, str]]:
    """(figure, file name) of residual_acf.png and residual_spectrum.png (see :func:`plot_result`)."""
    import matplotlib.pyplot as plt

    d = result.data
    C = len(d.channels)
    cur = _residual_curves(result)
    style = {"before": "C3", "after": "C0"}
    figs = []
    fig, axes = plt.subplots(2, C, figsize=(3.4 * C, 5.6), squeeze=False)
    for j, ch in enumerate(d.channels):
        u = unit_text(d.units.get(ch))
        top, bot = axes[0, j], axes[1, j]
        for which in ("before", "after"):
            c = cur[ch][which]
            lab = f"{which} RMSE {_fmt(c['rmse'], 3)} {u}".replace(" -", "")
            step = max(1, c["r"].size // max_points)
            top.plot(c["t"][::step], c["r"][::step], style[which], lw=0.6, alpha=0.8, label=lab)
            bot.plot(c["lags"], c["acov"], style[which], lw=0.9, label=lab)
            bot.axhspan(-c["bound"], c["bound"], color=style[which], alpha=0.12, lw=0, zorder=0)
        top.axhline(0.0, color="0.5", lw=0.5)
        bot.axhline(0.0, color="0.5", lw=0.5)
        top.set_title(ch, fontsize=8)
        top.set_ylabel(f"residual [{u}]", fontsize=7)
        top.set_xlabel("time in used segments [s]", fontsize=7)
        bot.set_ylabel(f"autocovariance [{_unit_sq(d.units.get(ch))}]", fontsize=7)
        bot.set_xlabel("lag [s] (mean not removed; band: white noise)", fontsize=7)
        for ax in (top, bot):
            ax.tick_params(labelsize=7)
        top.legend(fontsize=6, loc="upper right")
    fig.tight_layout()
    figs.append((fig, "residual_acf.png"))
    fig, axes = plt.subplots(2, C, figsize=(3.4 * C, 5.6), squeeze=False)
    for j, ch in enumerate(d.channels):
        u2 = _unit_sq(d.units.get(ch))
        u = unit_text(d.units.get(ch))
        top, bot = axes[0, j], axes[1, j]
        for which, diag in (("before", getattr(result, "diagnostics_before", None)),
                            ("after", getattr(result, "diagnostics_after", None))):
            c = cur[ch][which]
            lab = f"{which} RMSE {_fmt(c['rmse'], 3)} {u}".replace(" -", "")
            top.plot(c["f"][1:], np.maximum(c["psd"][1:], 1e-300), style[which], lw=0.8, label=lab)
            bot.plot(c["f"], np.maximum(c["cum"], 1e-300), style[which], lw=0.9,
                     label=f"{which}: mean^2 {_fmt(c['mean'] ** 2, 2)}, total {_fmt(c['rmse'] ** 2, 3)}")
            e = (diag or {}).get("channels", {}).get(ch, {}) if isinstance(diag, dict) else {}
            if e.get("periodic") and e.get("dominant_frequency_hz"):
                top.axvline(e["dominant_frequency_hz"], color=style[which], ls="--", lw=0.7)
        top.set_yscale("log")
        bot.set_yscale("log")
        top.set_title(ch, fontsize=8)
        top.set_ylabel(f"PSD [{u2}/Hz]", fontsize=7)
        bot.set_ylabel(f"mean^2 + cumulative power [{u2}]", fontsize=7)
        bot.set_xlabel("frequency [Hz]", fontsize=7)
        for ax in (top, bot):
            ax.tick_params(labelsize=7)
        top.legend(fontsize=6)
        bot.legend(fontsize=6, loc="lower right")
    fig.tight_layout()
    figs.append((fig, "residual_spectrum.png"))
    return figs


def plot_result(result: Any, out_dir: str | Path, max_points: int = 6000) -> list[str]:
    """measured_vs_model.png, residual_acf.png, residual_spectrum.png in ``out_dir``; returns file names.

    The residual figures show before and after on the same axes in the channel's units (not normalised per
    curve), with the held-out RMSE in the legends: residual_acf.png the residuals over time and their
    autocovariance about zero (a bias counts); residual_spectrum.png the PSD and mean^2 + cumulative power
    (log y); the arrays come from :func:`_residual_curves`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    d = result.data
    C = len(d.channels)
    use = np.flatnonzero(d.use)
    step = max(1, use.size // max_points)
    idx = use[::step]
    x = np.arange(idx.size) * step / d.fs
    names = []
    fig, axes = plt.subplots(C, 1, figsize=(11, 2.2 * C), sharex=True, squeeze=False)
    for j, ch in enumerate(d.channels):
        ax = axes[j, 0]
        u = unit_text(d.units.get(ch))
        rm = {}
        for which, pred in (("before", result.cv_pred_before), ("after", result.cv_pred_after)):
            e = d.y_filtered[use, j] - pred[use, j]
            rm[which] = f"RMSE {_fmt(float(np.sqrt(np.mean(e * e))) if e.size else None, 3)} {u}".replace(" -", "")
        ax.plot(x, d.y_filtered[idx, j], "k", lw=0.8, label="measured")
        ax.plot(x, result.cv_pred_before[idx, j], "C3", lw=0.8, alpha=0.8, label=f"before (held-out), {rm['before']}")
        ax.plot(x, result.cv_pred_after[idx, j], "C0", lw=0.8, alpha=0.9, label=f"after (held-out), {rm['after']}")
        ax.set_ylabel(f"{ch}\n[{u}]", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=6, loc="upper right", ncol=3)
    axes[-1, 0].set_xlabel("time in used segments [s] (segments concatenated)")
    fig.tight_layout()
    fig.savefig(out / "measured_vs_model.png", dpi=90)
    plt.close(fig)
    names.append("measured_vs_model.png")
    for fig, fname in _residual_figures(result, max_points):
        fig.savefig(out / fname, dpi=90)
        plt.close(fig)
        names.append(fname)
    return names


# --------------------------------------------------------------------------------------------- markdown
def _fmt(v: Any, digits: int = 4) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        if not math.isfinite(v):
            return "-"
        return f"{v:.{digits}g}"
    return str(v)


def markdown(rep: dict[str, Any], figures: Sequence[str] = ()) -> str:
    """Markdown text of a report dict."""
    L = [f"# {rep.get('role', 'analysis').capitalize()} report: {rep.get('vehicle')}", ""]
    gate = rep.get("gate")
    if gate and not gate.get("passed", True):
        L += [f"**{gate['message']}**", ""]
        if gate.get("forced"):
            L += ["(--force: the calibration was used for diagnosis anyway.)", ""]
        if rep.get("not_diagnosed"):
            L += ["Not diagnosed (the calibration failed the goodness-of-fit gate):"]
            L += [f"- `{f}`" for f in rep["not_diagnosed"]] + [""]
    v = rep.get("verdict")
    if v:
        L += [f"**Verdict:** {v['sentence']}", ""]
        L += [f"- caveat: {c}" for c in v.get("caveats", []) if not (gate and c == gate.get("message"))]
        if v.get("caveats"):
            L.append("")
    elif bound_notes(rep):
        L += [f"- {b}" for b in bound_notes(rep)] + [""]
    dat = rep["data"]
    L.append(f"Body frame **{rep['body_frame']}**; {len(dat['files'])} file(s), {len(dat['segments'])} segment(s), "
             f"{_fmt(dat.get('duration_used_s'))} s used; runtime {_fmt(rep.get('runtime_s'), 3)} s.")
    L.append("")
    for f in dat["files"]:
        L.append(f"- `{f}`")
    if dat.get("unusable"):
        L.append("")
        L.append("Unusable inputs:")
        for u in dat["unusable"]:
            L.append(f"- `{u['file']}`: {u['reason']}")
    if rep.get("baseline"):
        L += ["", "Baseline calibration effects: " + (", ".join(e["key"] for e in rep["baseline"]["effects"]) or "none")]
    L += ["", "## Errors (held-out)", "", "| channel | unit | NRMSE before | NRMSE after | RMSE before | RMSE after |",
          "|---|---|---|---|---|---|"]
    for c in rep["channels"]:
        b = rep["error_before"]["channels"][c["name"]]
        a = rep["error_after"]["channels"][c["name"]]
        L.append(f"| {c['name']} | {unit_text(c['unit'])} | {_fmt(b['nrmse'])} | {_fmt(a['nrmse'])} | {_fmt(b['rmse'])} | "
                 f"{_fmt(a['rmse'])} |")
    L.append(f"| overall (mean NRMSE) | | {_fmt(rep['error_before']['overall']['nrmse_mean'])} | "
             f"{_fmt(rep['error_after']['overall']['nrmse_mean'])} | | |")
    L += ["", f"Basis: {rep['error_before'].get('basis')}.", "", "## Effects added (in order)", ""]
    if not rep["effects"]:
        L.append("None: no candidate effect improved the held-out error significantly.")
    for e in rep["effects"]:
        loc = ""
        if "rotor" in e:
            loc = f" at rotor {e['rotor']} (thrust factor {_fmt(e['thrust_factor'])})"
        elif "offset_m" in e:
            loc = " offset_m = [" + ", ".join(_fmt(v) for v in e["offset_m"]) + f"] ({rep['body_frame']})"
        elif "thruster" in e:
            loc = f" at thruster {e['thruster']}"
        imp = e["improvement"]
        L.append(f"{e['order']}. **{e['name']}**{loc}: held-out improvement {100 * imp['heldout_relative']:.1f} %, "
                 f"dBIC {_fmt(imp['delta_bic'])}")
        for p in e["parameters"]:
            ch = f", change from baseline {_fmt(p['change_from_baseline'])}" if "change_from_baseline" in p else ""
            L.append(f"   - {p['name']} = {_fmt(p['value'])} +- {_fmt(p['stderr'], 2)} {unit_text(p['unit'])} "
                     f"(nominal {_fmt(p['nominal'])}{ch})")
        if e.get("confidence"):
            c = e["confidence"]
            L.append(f"   - flight-to-flight test of {c.get('param')}: shift {_fmt(c.get('shift'), 3)}, standard error "
                     f"{_fmt(c.get('se'), 2)} (baseline std {_fmt(c.get('baseline_std'), 2)} over {c.get('n_baseline')} "
                     f"flights, {c.get('n_flights')} flight(s) here, VIF {_fmt(c.get('vif'), 3)})"
                     + _confidence_text(c))
            pf = _per_flight_text(e)
            if pf:
                L.append(f"   - {pf}")
    for q, rec in (rep.get("nuisance") or {}).items():
        vals = ", ".join(_fmt(r["value"], 3) for r in rec.get("per_flight", []))
        L.append(f"\nPer-flight nuisance {q} [{unit_text(rec.get('unit'))}] (fitted per file, not a candidate): {vals}"
                 + (f"; mean shift from the baseline {_fmt(rec['mean_deviation'], 3)}" + _confidence_text(rec["vs_baseline"])
                    + (" - a finding" if rec["vs_baseline"].get("finding") else " - below the acceptance")
                    if rec.get("vs_baseline") else ""))
    ss = rep.get("selection_search")
    if ss:
        L.append(f"\nSet search ({ss.get('n_sets')} sets of up to {ss.get('max_size')} of {', '.join(ss.get('pool', []))}): "
                 + str(ss.get("statement", "")))
    br = rep.get("best_rejected_candidate")
    if br:
        L += ["", f"Best candidate not added: {br['key']} (held-out improvement {100 * br['improvement']:.1f} %; "
              + "; ".join(br.get("rejected_because") or []) + ")"]
    L += ["", "## Unexplained", "", rep["unexplained"]["statement"], ""]
    if rep["unexplained"].get("dominant_frequency_hz"):
        L.append(f"Dominant periodic residual frequency: {rep['unexplained']['dominant_frequency_hz']:.3f} Hz")
        L.append("")
    for f in figures:
        L += [f"![{f}]({f})", ""]
    its = rep.get("selection", {}).get("iterations", [])
    if its:
        L += ["## Selection", "", "| iteration | candidate | held-out improvement | fold wins | dBIC | significant |",
              "|---|---|---|---|---|---|"]
        for it in its:
            for r in it["evaluated"]:
                L.append(f"| {it['iteration']} | {r['key']} | {100 * r['improvement']:.2f} % | {_fmt(r['fold_wins'], 2)} "
                         f"| {_fmt(r['delta_bic'])} | {'yes' if r['significant'] else 'no'} |")
    return "\n".join(L) + "\n"


def write_report(rep: dict[str, Any], out_dir: str | Path, result: Any = None, *, plots: bool = True,
                 name: str = "report") -> dict[str, Any]:
    """Write ``<name>.json`` and ``<name>.md`` (and the figures when ``result`` is given) into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figs: list[str] = []
    if plots and result is not None:
        figs = plot_result(result, out)
    (out / f"{name}.json").write_text(json.dumps(_jsonable(rep), indent=2))
    (out / f"{name}.md").write_text(markdown(rep, figs))
    return {"json": str(out / f"{name}.json"), "markdown": str(out / f"{name}.md"), "figures": figs}

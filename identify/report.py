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


def _finding(e: dict[str, Any], role: str) -> str:
    ref = "the baseline flights" if role == "diagnosis" else "nominal"
    if "rotor" in e and e.get("thrust_factor") is not None:
        p = next((p for p in e["parameters"] if p["name"].startswith("thrust_factor")), None)
        base = p.get("baseline", 1.0) if p else 1.0
        rel = float(e["thrust_factor"]) / float(base or 1.0) - 1.0
        more = "less" if rel < 0 else "more"
        return (f"rotor {e['rotor']} gives {abs(100 * rel):.0f} % {more} thrust than {ref}: "
                + _ROTOR_HINT.format(r=e["rotor"]))
    if "thruster" in e and e.get("thrust_factor") is not None:
        return (f"thruster {e['thruster']} gives {abs(100 * (float(e['thrust_factor']) - 1.0)):.0f} % "
                f"{'less' if float(e['thrust_factor']) < 1 else 'more'} thrust than nominal: "
                + _HINTS["thruster_loss"])
    if "offset_m" in e:
        off = e["offset_m"]
        return (f"the centre of mass is shifted by [{1000 * off[0]:.1f}, {1000 * off[1]:.1f}] mm "
                f"({e.get('offset_frame', '')} x, y) from {ref}: " + _HINTS["com_offset"])
    vals = ", ".join(f"{p['name']} = {_fmt(p['value'], 3)} {unit_text(p.get('unit'))}".replace(" -", "")
                     for p in e["parameters"])
    hint = _HINTS.get(e["name"])
    return f"{e['name'].replace('_', ' ')} ({vals})" + (f": {hint}" if hint else "")


def verdict(rep: dict[str, Any], near_tie: float = 0.8, small: float = 0.05) -> dict[str, Any]:
    """A plain verdict built from a report: {sentence, caveats [str]}.

    The sentence names the first effect that is a finding (added, no parameter at a bound) with what to look
    for, and the best alternative that explains it almost as well (held-out improvement >= ``near_tie`` x the
    finding's, among the candidates of the same iteration). Caveats: parameters at a bound, near-ties, effects
    that changed the held-out error by less than ``small`` (relative), the gate, and for no finding the best
    rejected candidate with its reasons."""
    role = rep.get("role", "diagnosis")
    caveats: list[str] = []
    gate = rep.get("gate")
    if gate and not gate.get("passed", True):
        caveats.append(gate["message"])
    caveats += bound_notes(rep)
    found = [e for e in rep.get("effects", []) if not e.get("at_bound")]
    if found:
        parts = []
        for k, e in enumerate(found):
            s = _finding(e, role)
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
            parts.append(s if k == 0 else "also " + s)
        sentence = "; ".join(parts) + "."
        sentence = sentence[0].upper() + sentence[1:]
    else:
        what = "the baseline flights" if role == "diagnosis" else "the nominal model"
        sentence = f"No effect found: this log is consistent with {what}."
        br = rep.get("best_rejected_candidate")
        if br and br.get("improvement") is not None and br["improvement"] > 0:
            caveats.append(f"closest candidate {br['key']} (held-out improvement {100 * br['improvement']:.1f} %) "
                           "rejected: " + "; ".join(br.get("rejected_because") or []))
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
def plot_result(result: Any, out_dir: str | Path, max_points: int = 6000) -> list[str]:
    """measured_vs_model.png, residual_acf.png, residual_spectrum.png in ``out_dir``; returns file names."""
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
        ax.plot(x, d.y_filtered[idx, j], "k", lw=0.8, label="measured")
        ax.plot(x, result.cv_pred_before[idx, j], "C3", lw=0.8, alpha=0.8, label="before (held-out)")
        ax.plot(x, result.cv_pred_after[idx, j], "C0", lw=0.8, alpha=0.9, label="after (held-out)")
        ax.set_ylabel(f"{ch}\n[{d.units.get(ch, '')}]", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0, 0].legend(fontsize=7, loc="upper right", ncol=3)
    axes[-1, 0].set_xlabel("time in used segments [s] (segments concatenated)")
    fig.tight_layout()
    fig.savefig(out / "measured_vs_model.png", dpi=90)
    plt.close(fig)
    names.append("measured_vs_model.png")
    for kind, fname in (("_acf", "residual_acf.png"), ("_psd", "residual_spectrum.png")):
        fig, axes = plt.subplots(1, C, figsize=(3.2 * C, 2.8), squeeze=False)
        for j, ch in enumerate(d.channels):
            ax = axes[0, j]
            for diag, col, lab in ((result.diagnostics_before, "C3", "before"), (result.diagnostics_after, "C0", "after")):
                e = diag["channels"][ch]
                if kind == "_acf":
                    lags, acf, bound = e["_acf"]
                    ax.plot(lags, acf, col, lw=0.9, label=lab)
                    ax.axhspan(-bound, bound, color="0.85", zorder=0)
                else:
                    f, P = e["_psd"]
                    ax.semilogy(f[1:], np.maximum(P[1:], 1e-300), col, lw=0.8, label=lab)
                    if e.get("periodic") and e.get("dominant_frequency_hz"):
                        ax.axvline(e["dominant_frequency_hz"], color=col, ls="--", lw=0.7)
            ax.set_title(ch, fontsize=8)
            ax.set_xlabel("lag [s]" if kind == "_acf" else "frequency [Hz]", fontsize=7)
            ax.tick_params(labelsize=7)
        axes[0, 0].legend(fontsize=7)
        fig.tight_layout()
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

"""The add-best-effect calibration loop.

1. Fit the nominal model's free parameters (``model.nominal_free``, possibly none) on all data.
2. Analyse the residual (:mod:`.residuals`).
3. Screen every applicable candidate effect with a score (Lagrange-multiplier) test: the share of the
   weighted residual energy a Gauss-Newton step in the candidate's parameters (orthogonal to the already
   free ones) would remove. The ``screen_top`` best are then fitted for real (all free parameters plus the
   candidate's, bounded least squares) and cross-validated: K folds (whole files when there are at least K,
   else interleaved time blocks), each fitted on the other folds and scored on its own held-out samples.
4. Rank by pooled held-out cost; near-ties (within ``tie_tolerance``) are broken by Delta BIC, and BIC ties
   (within 2) by the physical prior (a CoM offset or a mass change before a constant external torque or
   force, which fit the same data almost equally). The best candidate is added if it is *significant*: held-out cost reduced
   by at least ``min_improvement`` (relative), in at least ``min_fold_fraction`` of the folds, and with
   Delta BIC = n_eff ln(J1/J0) + p ln(n_eff) below ``-bic_margin`` (n_eff: effective number of independent
   residual samples, so coloured residuals do not count as evidence many times over), and with no parameter
   estimate correlated beyond ``max_correlation`` with an already free one (not separately identifiable),
   and a parameter change of at least ``min_change`` x its typical scale (a resolution floor: e.g. 1 ms of
   delay, 1 % of thrust, 0.2 mm of CoM offset), and, when diagnosing against a calibration with several
   baseline flights, a change of at least ``spread_sigmas`` flight-to-flight standard deviations, and
   (``reject_at_bound``, default) no fitted parameter at one of its bounds (within 1e-3 of the span): an
   effect pinned to a bound absorbs some other mismatch and is not a finding; it stays in the candidate
   table with ``rejected_because`` "<param> at its bound <value>" and the report lists it
   (:func:`at_bound_rejections`).
   After each addition a backward step drops an earlier effect that is no longer needed.
5. Refit, repeat; stop when nothing significant is left and state what remains unexplained (residual
   colour, periodic components with their frequency, remaining error).

:func:`run_loop` returns a :class:`LoopResult`; :mod:`.report` turns it into report.json and Markdown.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from sixdof.identify.model_data import Effect, ModelData
from sixdof.identify.greybox import GreyBoxModel
from sixdof.identify.fit import FitResult, channel_sigma, fit, residuals, row_step, weighted_cost
from sixdof.identify.residuals import analyze_residuals, error_metrics

__all__ = ["LoopConfig", "LoopResult", "run_loop", "make_folds", "cross_validate", "score_candidates",
           "describe_unexplained", "at_bound_rejections"]


@dataclass
class LoopConfig:
    """Selection settings (defaults used for every result in the report)."""

    folds: int = 4
    max_effects: int = 5
    min_improvement: float = 0.02
    min_fold_fraction: float = 0.75
    bic_margin: float = 0.0
    screen_top: int = 4
    min_score: float = 0.005
    prune: bool = True
    prune_correlation: float = 0.3
    max_correlation: float = 0.97
    min_change: float = 0.1
    tie_tolerance: float = 0.01
    reject_at_bound: bool = True  # a candidate whose fitted parameter sits at a bound is not a finding
    spread: dict[str, dict[str, float]] | None = None
    spread_sigmas: float = 3.0
    candidates: Sequence[str] | None = None
    exclude: Sequence[str] = ()
    max_nfev: int = 30
    cv_nfev: int = 6
    progress: Callable[[str], None] | None = None


@dataclass
class LoopResult:
    """Everything the loop did: effects added (in order), per-iteration candidate tables, errors, diagnostics."""

    model: GreyBoxModel
    data: ModelData
    theta0: np.ndarray
    theta: np.ndarray
    free: list[str]
    added: list[dict[str, Any]]
    iterations: list[dict[str, Any]]
    final_fit: FitResult
    error_before: dict[str, Any]
    error_after: dict[str, Any]
    diagnostics_before: dict[str, Any]
    diagnostics_after: dict[str, Any]
    unexplained: dict[str, Any]
    cv_pred_before: np.ndarray
    cv_pred_after: np.ndarray
    folds: list[np.ndarray]
    fold_kind: str
    sigma: np.ndarray
    timing_s: dict[str, float] = field(default_factory=dict)
    config: LoopConfig | None = None

    @property
    def effect_keys(self) -> list[str]:
        return [a["key"] for a in self.added]

    @property
    def effect_names(self) -> list[str]:
        return [a["name"] for a in self.added]


def _say(cfg: LoopConfig, msg: str) -> None:
    if cfg.progress is not None:
        cfg.progress(msg)


def make_folds(data: ModelData, k: int) -> tuple[list[np.ndarray], str]:
    """Held-out masks: whole files (``data.groups``) round-robin if there are >= k of them, else 2k
    contiguous time blocks over the concatenated segments with fold j = blocks j and j + k."""
    groups = np.unique(data.groups)
    inseg = data.use
    if len(groups) >= k:
        masks = [np.zeros(data.n, dtype=bool) for _ in range(k)]
        for i, g in enumerate(groups):
            masks[i % k] |= data.groups == g
        return [m & inseg for m in masks], f"leave-files-out ({len(groups)} files in {k} folds)"
    idx = np.flatnonzero(inseg)
    chunks = np.array_split(idx, 2 * k)
    masks = []
    for j in range(k):
        m = np.zeros(data.n, dtype=bool)
        m[chunks[j]] = True
        m[chunks[j + k]] = True
        masks.append(m)
    return masks, f"interleaved time blocks ({2 * k} blocks in {k} folds)"


def cross_validate(model: GreyBoxModel, data: ModelData, theta: np.ndarray, free: Sequence[str],
                   folds: Sequence[np.ndarray], sigma: np.ndarray, max_nfev: int = 30) -> dict[str, Any]:
    """Per-fold held-out weighted cost, the assembled held-out prediction (N, C) and the fold estimates."""
    pred = np.zeros_like(data.y_filtered)
    costs = []
    thetas = []
    for m in folds:
        th = theta
        if free:
            fr = fit(model, data, theta, free, sigma=sigma, mask=~m, max_nfev=max_nfev, uncertainty=False)
            th = fr.theta
        yhat = model.predict_filtered(th, data)
        pred[m] = yhat[m]
        costs.append(weighted_cost(data.y_filtered - yhat, sigma, m))
        thetas.append(th)
    return {"costs": np.array(costs), "pred": pred, "thetas": thetas}


def score_candidates(model: GreyBoxModel, data: ModelData, theta: np.ndarray, free: Sequence[str],
                     cands: Sequence[Effect], sigma: np.ndarray) -> dict[str, float]:
    """Score test per candidate: share of the weighted residual energy removable by a linearised step in
    the candidate's parameters, orthogonal to the currently free parameters."""
    rows = np.concatenate([np.arange(a, b, row_step(data)) for a, b in data.segments])
    rows = rows[data.use[rows]]
    res = residuals(model, data, theta)[rows] / sigma
    e = res.ravel()
    names = list(dict.fromkeys([p for c in cands for p in c.params]))
    if not names:
        return {}
    J = model.jacobian(theta, data, list(free) + names)[rows] / sigma[None, :, None]
    J = J.reshape(-1, J.shape[-1])
    nf = len(free)
    Jf = J[:, :nf]
    if nf:
        Q, _ = np.linalg.qr(Jf)
        e_p = e - Q @ (Q.T @ e)
    else:
        Q = None
        e_p = e
    ee = float(e @ e)
    out = {}
    col = {n: nf + i for i, n in enumerate(names)}
    for c in cands:
        Jc = J[:, [col[p] for p in c.params]]
        if Q is not None:
            Jc = Jc - Q @ (Q.T @ Jc)
        if not np.any(Jc):
            out[c.key] = 0.0
            continue
        coef, *_ = np.linalg.lstsq(Jc, e_p, rcond=None)
        proj = Jc @ coef
        out[c.key] = float(proj @ proj) / ee if ee > 0 else 0.0
    return out


def describe_unexplained(diag: dict[str, Any], channels: Sequence[str], units: dict[str, str]) -> dict[str, Any]:
    """The ``unexplained`` record: per-channel whiteness / periodicity / remaining error and a statement."""
    per = {}
    coloured, periodic = [], []
    for ch in channels:
        d = diag["channels"][ch]
        w = d["whiteness"]
        rec = {"rmse": d["rmse"], "unit": units.get(ch, ""), "nrmse": d["nrmse"], "white": w["white"],
               "ljung_box_p": w["ljung_box_p"], "acf_fraction_outside_95": w["fraction_outside"],
               "periodic": d["periodic"],
               "dominant_frequency_hz": d["dominant_frequency_hz"] if d["periodic"] else None,
               "spectral_peak_hz": d["dominant_frequency_hz"], "peak_prominence": d["peak_prominence"],
               "peak_share": d["peak_share"]}
        sig_x = {k: v for k, v in d["cross_correlation"].items() if v["significant"]}
        if sig_x:
            k = max(sig_x, key=lambda n: abs(sig_x[n]["peak"]))
            rec["strongest_cross_correlation"] = {"regressor": k, **sig_x[k]}
        per[ch] = rec
        if not w["white"]:
            coloured.append(ch)
        if d["periodic"]:
            periodic.append((ch, d["dominant_frequency_hz"], d["peak_prominence"], d["peak_share"]))
    parts = []
    if coloured:
        parts.append("residual still coloured (not white at 1 %) in " + ", ".join(coloured))
    else:
        parts.append("residual white in every channel")
    dom = None
    if periodic:
        best = max(periodic, key=lambda p: p[2] * p[3])
        dom = float(best[1])
        parts.append("periodic component(s): " + "; ".join(
            f"{c} at {f:.2f} Hz (peak {pr:.0f}x background, {100 * s:.0f} % of band power)" for c, f, pr, s in periodic))
    else:
        parts.append("no periodic component")
    parts.append("remaining NRMSE " + ", ".join(f"{ch} {per[ch]['nrmse']:.3g}" for ch in channels))
    return {"statement": "; ".join(parts), "white": not coloured, "periodic": bool(periodic),
            "dominant_frequency_hz": dom, "channels": per}


def _ref_scale(model: GreyBoxModel, data: ModelData, theta: np.ndarray) -> np.ndarray:
    yhat = model.predict_filtered(theta, data)[data.use]
    return np.sqrt(np.mean(yhat**2, axis=0))


def _spread_z(model: GreyBoxModel, theta_new: np.ndarray, theta_old: np.ndarray, params: Sequence[str],
              spread: dict[str, dict[str, float]] | None) -> float | None:
    """Largest |change| / (flight-to-flight std) over ``params`` (None without a spread for them)."""
    if not spread:
        return None
    z = [abs(float(theta_new[i] - theta_old[i])) / max(spread[p]["std"], 1e-300)
         for p, i in zip(params, model.index(params)) if p in spread]
    return float(max(z)) if z else None


def _collinear(fr: FitResult, params: Sequence[str], limit: float) -> str | None:
    """Name of an already free parameter whose estimate correlates with one of ``params`` beyond ``limit``
    (the two are not separately identifiable from these data), else None."""
    C = fr.correlation
    if C.size == 0 or not np.all(np.isfinite(C)):
        return None
    idx = {n: i for i, n in enumerate(fr.free)}
    worst, name = 0.0, None
    for p in params:
        for q in fr.free:
            if q in params:
                continue
            r = abs(C[idx[p], idx[q]])
            if r > worst:
                worst, name = r, q
    return f"{name} (|r| = {worst:.3f})" if worst > limit else None


def _prune(model: GreyBoxModel, data: ModelData, theta: np.ndarray, theta_start: np.ndarray, free: list[str],
           added: list[dict[str, Any]], folds: Sequence[np.ndarray], cfg: LoopConfig, chosen: dict[str, Any]):
    """Backward step: drop the earlier effect whose removal (parameters back to their starting values, the
    rest refitted) costs least held-out accuracy, if that loss is below half the entry threshold. Only
    effects whose estimates correlate (> ``prune_correlation``) with the new effect's are tried."""
    res = residuals(model, data, theta)
    sigma = channel_sigma(res, data.use)
    cur = cross_validate(model, data, theta, free, folds, sigma, cfg.cv_nfev)
    base = float(cur["costs"].sum())
    best = None
    fr_new = chosen["_fit"]
    C = fr_new.correlation
    pos = {n: i for i, n in enumerate(fr_new.free)}
    new_params = added[-1]["effect"].params
    for a in added[:-1]:
        e = a["effect"]
        # only an effect whose estimates correlate with the new one's can have become redundant
        if C.size and np.all(np.isfinite(C)):
            r = max(abs(C[pos[p], pos[q]]) for p in e.params for q in new_params if p in pos and q in pos)
            if r < cfg.prune_correlation:
                continue
        th = theta.copy()
        idx = model.index(e.params)
        th[idx] = theta_start[idx]
        fr_free = [p for p in free if p not in e.params]
        fr = fit(model, data, th, fr_free, sigma=sigma, max_nfev=cfg.max_nfev) if fr_free else fit(model, data, th, [])
        cv = cross_validate(model, data, fr.theta, fr_free, folds, sigma, cfg.cv_nfev)
        change = float(cv["costs"].sum()) / max(base, 1e-300) - 1.0
        if best is None or change < best[0]:
            best = (change, a, fr, fr_free)
    if best is None or best[0] >= 0.5 * cfg.min_improvement:
        return theta, free, None
    change, a, fr, fr_free = best
    added.remove(a)
    rec = dict(a)
    rec["cost_change"] = change
    return fr.theta, fr_free, rec


def run_loop(
    model: GreyBoxModel,
    data: ModelData,
    *,
    theta0: np.ndarray | None = None,
    free: Sequence[str] | list[str] | None = None,
    config: LoopConfig | None = None,
) -> LoopResult:
    """Run the loop on ``data`` starting from ``theta0`` (default: the nominal model, all effects neutral).

    ``free``: parameters fitted from the start (default ``model.nominal_free``); effects already present in
    ``theta0`` (a calibration) stay at their values unless a candidate of the same effect is added, which
    then re-fits them as a *change* relative to that calibration.
    """
    cfg = config or LoopConfig()
    t_start = time.perf_counter()
    theta = model.neutral() if theta0 is None else np.asarray(theta0, dtype=float).copy()
    theta_start = theta.copy()
    free_names: list[str] = list(model.nominal_free if free is None else free)
    folds, fold_kind = make_folds(data, cfg.folds)
    inseg = data.use
    sigma0 = channel_sigma(residuals(model, data, theta), inseg)
    if free_names:
        _say(cfg, f"fitting the nominal free parameters {free_names}")
        fr = fit(model, data, theta, free_names, sigma=sigma0, max_nfev=cfg.max_nfev)
        theta = fr.theta
    ref_scale = _ref_scale(model, data, theta_start)
    cv0 = cross_validate(model, data, theta_start, list(free_names), folds, sigma0, cfg.max_nfev)
    err_before = error_metrics(data.y_filtered, cv0["pred"], data.channels, inseg, ref_scale)
    res0 = residuals(model, data, theta)
    diag_before = analyze_residuals(res0, data.y_filtered, data.y_filtered - res0, data.channels, data.use_segments,
                                    data.fs, data.fc, data.regressors, ref_scale)
    added: list[dict[str, Any]] = []
    iterations: list[dict[str, Any]] = []
    active: list[str] = []
    allowed = set(cfg.candidates) if cfg.candidates is not None else None
    t_fit = time.perf_counter()
    while len(added) < cfg.max_effects:
        it = len(iterations) + 1
        res = residuals(model, data, theta)
        sigma = channel_sigma(res, inseg)
        cur = cross_validate(model, data, theta, free_names, folds, sigma, cfg.cv_nfev)
        rows = np.concatenate([np.arange(a, b, row_step(data)) for a, b in data.segments])
        rows = rows[data.use[rows]]
        cost_full = weighted_cost(res[rows], sigma)
        cands = [c for c in model.candidates(data, exclude=list(active) + list(cfg.exclude))
                 if allowed is None or c.key in allowed or c.name in allowed]
        if not cands:
            break
        scores = score_candidates(model, data, theta, free_names, cands, sigma)
        order = sorted(cands, key=lambda c: -scores.get(c.key, 0.0))
        top = [c for c in order if scores.get(c.key, 0.0) >= cfg.min_score][: cfg.screen_top]
        _say(cfg, f"iteration {it}: screened {len(cands)} candidates, best scores "
                  + ", ".join(f"{c.key} {scores[c.key]:.3f}" for c in order[:4]))
        table = []
        fits = []
        for c in top:
            fr = fit(model, data, theta, free_names + list(c.params), sigma=sigma, max_nfev=cfg.max_nfev)
            cv = cross_validate(model, data, fr.theta, free_names + list(c.params), folds, sigma, cfg.cv_nfev)
            fits.append((c, fr, cv))
        # one effective sample count for the whole iteration (median over the candidates' fitted residuals),
        # so the information criterion compares candidates on their cost and parameter count only
        n_eff = float(np.median([max(fr.n_eff, 2.0) for _, fr, _ in fits])) if fits else 2.0
        for c, fr, cv in fits:
            rel_f = 1.0 - cv["costs"] / np.maximum(cur["costs"], 1e-300)
            pooled = 1.0 - float(cv["costs"].sum() / max(cur["costs"].sum(), 1e-300))
            p = len(c.params)
            ratio = max(fr.cost, 1e-300) / max(cost_full, 1e-300)
            dbic = n_eff * math.log(ratio) + p * math.log(max(n_eff, 2.0))
            daic = n_eff * math.log(ratio) + 2 * p
            wins = float(np.mean(rel_f > 0))
            collinear = _collinear(fr, c.params, cfg.max_correlation)
            zmax = _spread_z(model, fr.theta, theta, c.params, cfg.spread)
            beyond = zmax is None or zmax >= cfg.spread_sigmas
            idx_c = model.index(c.params)
            rel_change = float(np.max(np.abs(fr.theta[idx_c] - theta[idx_c]) / model.scales(c.params)))
            lo_b, hi_b = model.bounds(c.params)
            span = hi_b - lo_b
            at_bound = [q for q, v, a, b, s in zip(c.params, fr.theta[idx_c], lo_b, hi_b, span)
                        if min(v - a, b - v) <= 1e-3 * s]
            bound_ok = not (cfg.reject_at_bound and at_bound)
            bound_vals = {q: float(fr.values[q]) for q in at_bound}
            sig = (pooled >= cfg.min_improvement and wins >= cfg.min_fold_fraction and dbic < -cfg.bic_margin
                   and collinear is None and beyond and rel_change >= cfg.min_change and bound_ok)
            row = {"key": c.key, "name": c.name, "score": scores[c.key], "heldout_cost": float(cv["costs"].sum()),
                   "heldout_cost_current": float(cur["costs"].sum()), "improvement": pooled,
                   "fold_improvements": rel_f.tolist(), "fold_wins": wins, "delta_bic": dbic, "delta_aic": daic,
                   "n_eff": n_eff, "significant": bool(sig), "collinear_with": collinear,
                   "change_vs_normal_spread": zmax, "change_vs_scale": rel_change, "at_bound": at_bound,
                   "rejected_because": [why for ok, why in (
                       (pooled >= cfg.min_improvement, f"held-out improvement < {cfg.min_improvement:g}"),
                       (wins >= cfg.min_fold_fraction, f"improves in < {cfg.min_fold_fraction:g} of the folds"),
                       (dbic < -cfg.bic_margin, "BIC does not improve"),
                       (collinear is None, f"collinear with {collinear}"),
                       (beyond, f"change within {cfg.spread_sigmas:g} sigma of the normal flight-to-flight spread"),
                       (rel_change >= cfg.min_change, "parameter change below the resolution floor"),
                       (bound_ok, "; ".join(f"{q} at its bound {v:.4g}" for q, v in bound_vals.items())))
                       if not ok],
                   "at_bound_values": bound_vals,
                   "params": {n: fr.values[n] for n in c.params}, "stderr": {n: fr.stderr[n] for n in c.params},
                   "_fit": fr, "_cv": cv, "_effect": c}
            table.append(row)
            _say(cfg, f"  {c.key:24s} held-out improvement {100 * pooled:6.2f} %  folds {wins:.2f}  "
                      f"dBIC {dbic:9.1f}  " + ", ".join(f"{n}={v:.4g}" for n, v in row["params"].items()))
        table.sort(key=lambda r: r["heldout_cost"])
        chosen = next((r for r in table if r["significant"]), None)
        if chosen is not None:  # near-ties (held-out cost within tie_tolerance) go to the physically preferred effect
            ties = [r for r in table if r["significant"]
                    and r["heldout_cost"] <= chosen["heldout_cost"] * (1.0 + cfg.tie_tolerance)]
            best_bic = min(r["delta_bic"] for r in ties)
            ties = [r for r in ties if r["delta_bic"] <= best_bic + 2.0]  # then the information criterion
            chosen = min(ties, key=lambda r: (r["_effect"].prior, r["delta_bic"]))  # then the physical prior
        iterations.append({"iteration": it, "current_heldout_cost": float(cur["costs"].sum()),
                           "scores": scores, "evaluated": [{k: v for k, v in r.items() if not k.startswith("_")}
                                                           for r in table],
                           "chosen": chosen["key"] if chosen else None})
        if chosen is None:
            _say(cfg, f"iteration {it}: no significant candidate; stopping")
            break
        c = chosen["_effect"]
        fr = chosen["_fit"]
        theta = fr.theta
        free_names = free_names + list(c.params)
        active.append(c.key)
        added.append({"key": c.key, "name": c.name, "effect": c, "improvement": chosen["improvement"],
                      "heldout_cost_before": chosen["heldout_cost_current"], "heldout_cost_after": chosen["heldout_cost"],
                      "delta_bic": chosen["delta_bic"], "delta_aic": chosen["delta_aic"],
                      "fold_improvements": chosen["fold_improvements"], "params_at_addition": dict(chosen["params"]),
                      "stderr_at_addition": dict(chosen["stderr"]), "iteration": it, "at_bound": chosen["at_bound"],
                      "alternatives": [{"key": r["key"], "improvement": r["improvement"],
                                        "significant": r["significant"]} for r in table if r is not chosen]})
        _say(cfg, f"iteration {it}: added {c.key} (held-out improvement {100 * chosen['improvement']:.1f} %)")
        if cfg.prune and len(added) >= 2:
            theta, free_names, removed = _prune(model, data, theta, theta_start, free_names, added, folds, cfg, chosen)
            if removed is not None:
                active.remove(removed["key"])
                iterations[-1]["removed"] = {k: v for k, v in removed.items() if k != "effect"}
                _say(cfg, f"iteration {it}: removed {removed['key']} (no longer needed: held-out cost "
                          f"{100 * removed['cost_change']:+.2f} % without it)")
    t_loop = time.perf_counter()
    sigma = channel_sigma(residuals(model, data, theta), inseg)
    final = (fit(model, data, theta, free_names, sigma=sigma, max_nfev=cfg.max_nfev) if free_names
             else fit(model, data, theta, []))
    theta = final.theta
    cv1 = cross_validate(model, data, theta, free_names, folds, sigma, cfg.max_nfev)
    err_after = error_metrics(data.y_filtered, cv1["pred"], data.channels, inseg, ref_scale)
    res1 = residuals(model, data, theta)
    diag_after = analyze_residuals(res1, data.y_filtered, data.y_filtered - res1, data.channels, data.use_segments,
                                   data.fs, data.fc, data.regressors, ref_scale)
    unexpl = describe_unexplained(diag_after, data.channels, data.units)
    t_end = time.perf_counter()
    return LoopResult(model, data, theta_start, theta, free_names, added, iterations, final, err_before, err_after,
                      diag_before, diag_after, unexpl, cv0["pred"], cv1["pred"], list(folds), fold_kind, sigma,
                      {"total": t_end - t_start, "selection": t_loop - t_fit, "final": t_end - t_loop}, cfg)


# ------------------------------------------------------------------------------------------- pipeline
def effect_spread(model: GreyBoxModel, parts: Sequence[ModelData], theta: np.ndarray,
                  config: LoopConfig | None = None) -> dict[str, dict[str, float]]:
    """Flight-to-flight spread of every candidate effect under the calibration ``theta``: each candidate is
    fitted alone (as a change from ``theta``) on each baseline file; returns {param: {"std", "mean", "n"}}
    over the files (needs >= 3 files). :func:`diagnose` accepts an effect only when its change exceeds
    ``spread_sigmas`` of this spread, so ordinary differences between normal flights are not reported."""
    cfg = config or LoopConfig()
    if len(parts) < 3:
        return {}
    vals: dict[str, list[float]] = {}
    for d in parts:
        sigma = channel_sigma(residuals(model, d, theta), d.use)
        for c in model.candidates(d):
            fr = fit(model, d, theta, list(c.params), sigma=sigma, max_nfev=cfg.cv_nfev * 2, uncertainty=False)
            for p in c.params:
                vals.setdefault(p, []).append(fr.values[p] - float(theta[model.index([p])[0]]))
    return {p: {"std": float(np.std(v, ddof=1)), "mean": float(np.mean(v)), "n": len(v)} for p, v in vals.items()
            if len(v) >= 3}


def at_bound_rejections(iterations: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Candidates that would have been added but for a fitted parameter at its bound: one record per
    (iteration, candidate) whose only reason for rejection is the bound: {key, name, iteration, params
    {param: value at the bound}, improvement}. Candidates rejected for other reasons as well are left out."""
    out = []
    for it in iterations:
        for r in it.get("evaluated", []):
            vals = r.get("at_bound_values") or {}
            why = r.get("rejected_because") or []
            if vals and len(why) == 1 and "at its bound" in why[0]:
                out.append({"key": r["key"], "name": r["name"], "iteration": it["iteration"], "params": dict(vals),
                            "improvement": r["improvement"]})
    return out

"""The add-best-effect calibration loop.

1. Fit the nominal model's free parameters (``model.nominal_free``, possibly none) on all data.
2. Analyse the residual (:mod:`.residuals`).
3. Screen every applicable candidate effect with a score (Lagrange-multiplier) test: the share of the
   weighted residual energy a Gauss-Newton step in the candidate's parameters (orthogonal to the already
   free ones) would remove. The ``screen_top`` best are then fitted for real (all free parameters plus the
   candidate's, bounded least squares) and cross-validated: K folds (whole files when there are at least K,
   else interleaved time blocks), each fitted on the other folds and scored on its own held-out samples.
   With ``cv_method="gauss_newton"`` (the simulation-error marine model, whose every evaluation is a
   simulation) a fold is not refitted: its estimate is one bounded Gauss-Newton step from the full-data fit
   with the Jacobian that fit ended with (:func:`cross_validate`); the free parameters are then refitted under
   each iteration's channel weights first, so that the step linearises about the optimum of those weights.
4. Rank by pooled held-out cost; near-ties (within ``tie_tolerance``) are broken by Delta BIC, and BIC ties
   (within 2) by the physical prior (a CoM offset or a mass change before a constant external torque or
   force, which fit the same data almost equally). The best candidate is added if it is *significant*: held-out cost reduced
   by at least ``min_improvement`` (relative), in at least ``min_fold_fraction`` of the folds, and with
   Delta BIC = n_eff ln(J1/J0) + p ln(n_eff) below ``-bic_margin`` (n_eff: effective number of independent
   residual samples, so coloured residuals do not count as evidence many times over), and with no parameter
   estimate correlated beyond ``max_correlation`` with an already free one (not separately identifiable),
   and a parameter change of at least ``min_change`` x its typical scale (a resolution floor: e.g. 1 ms of
   delay, 1 % of thrust, 0.2 mm of CoM offset), and, when diagnosing against a calibration with several
   baseline flights, a shift of at least ``spread_sigmas`` flight-to-flight standard errors with a
   confidence of at least ``min_confidence`` (see "Spread test" below), and
   (``reject_at_bound``, default) no fitted parameter at one of its bounds (within 1e-3 of the span): an
   effect pinned to a bound absorbs some other mismatch and is not a finding; it stays in the candidate
   table with ``rejected_because`` "<param> at its bound <value>" and the report lists it
   (:func:`at_bound_rejections`).
   After each addition a backward step drops an earlier effect that is no longer needed.
5. Refit, repeat; stop when nothing significant is left and state what remains unexplained (residual
   colour, periodic components with their frequency, remaining error).
6. (``search``) Selection that does not depend on the greedy path: the ``search_top`` best-screened effects
   (plus the greedy ones) are combined into every set of up to ``search_size`` effects; all sets are ranked by
   a linearised (Gauss-Newton) BIC from one Jacobian at the nominal fit, the ``search_refine`` best, every
   single effect of the pool, the greedy set and its subsets are fitted and cross-validated with common
   channel weights, and scored by
   held-out BIC, n_eff ln(J_cv(S) / J_cv(0)) + p ln(n_eff), among the sets whose every effect passes the
   acceptance tests above. The best set replaces the greedy one when it scores better by more than
   ``search_margin``, or when the greedy set fails the tests under the common weights (then possibly by the
   empty set); ``LoopResult.search`` records both, whether they agree and which was used.

Per-file nuisance parameters (``nuisance``, e.g. ``("mass_change",)``): quantities that legitimately differ
from flight to flight (payload and battery mass, the thrust-to-weight ratio of a battery's state) are fitted
per file (``data.groups``) by :class:`GroupNuisanceModel` as deviations ``p@flight<g>`` from the shared value,
so they neither inflate the flight-to-flight spread of the other parameters nor pass for a defect; held-out
files get their own nuisance fitted on their samples (conditional prediction). Effects that touch a nuisance
parameter, or are :data:`~sixdof.identify.model_data.EQUIVALENT` to one, are no candidates; against a spread
the collinearity test leaves the nuisance out (the spread itself was measured with it free).
``LoopResult.nuisance`` holds the per-file values and, against a calibration's nuisance spread, the test of
their mean shift (a consistent payload / thrust-to-weight change is reported as such).

Spread test (:func:`spread_test`): the change of a parameter from the calibration, estimated from ``n_d``
files (one flight, or a pooled diagnosis of several flights of one condition), is compared with the same
change fitted on each of the ``n_b`` baseline files: shift = change - their mean (what normal flights show
is no finding), standard error ``se = std sqrt(1/n_d + 1/n_b) sqrt(VIF)`` (VIF: the inflation of the
parameter's variance by the other effects fitted with it; the spread was measured with the effect alone),
``z = |shift| / se`` and confidence ``1 - p`` with p the two-sided Student-t tail (n_b - 1 degrees of
freedom). Accepted when ``z >= spread_sigmas`` and confidence ``>= min_confidence``. Each added effect carries
this in ``confidence`` (with per-flight estimates and their sign consistency when n_d >= 2). Candidates whose
linearised change has ``z < screen_spread x spread_sigmas`` are not fitted.

:func:`run_loop` returns a :class:`LoopResult`; :mod:`.report` turns it into report.json and Markdown.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from sixdof.identify.model_data import Effect, ModelData
from sixdof.identify.greybox import GreyBoxModel
from sixdof.identify.fit import FitResult, channel_sigma, fit, residuals, row_step, weighted_cost
from sixdof.identify.nuisance import GroupNuisanceModel, _n_files, group_parts, nuisance_conflict, spread_test
from sixdof.identify.residuals import analyze_residuals, error_metrics

__all__ = ["LoopConfig", "LoopResult", "run_loop", "make_folds", "cross_validate", "score_candidates",
           "describe_unexplained", "at_bound_rejections", "effect_spread", "GroupNuisanceModel", "group_parts",
           "nuisance_conflict", "spread_test", "report_extra"]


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
    #: with a spread, a change must also reach this confidence (two-sided Student-t with n_baseline - 1
    #: degrees of freedom, :func:`spread_test`): a spread measured on few flights is itself uncertain.
    #: None = 0 here (``diagnose`` uses 0.99 for the quad models)
    min_confidence: float | None = None
    candidates: Sequence[str] | None = None
    exclude: Sequence[str] = ()
    max_nfev: int = 30
    cv_nfev: int = 6
    progress: Callable[[str], None] | None = None
    #: parameters fitted per file (data.groups) as nuisance (see the module docstring); None or () = none here
    #: (:func:`~sixdof.identify.calibrated.calibrate` / ``diagnose`` pick the model's default for None)
    nuisance: Sequence[str] | None = None
    #: path-independent set search after the greedy loop (step 6); None = off here (``diagnose`` turns it on
    #: for the quad models)
    search: bool | None = None
    #: against a calibration's spread, candidates whose linearised (Gauss-Newton) change has a spread z below
    #: screen_spread x spread_sigmas are not fitted (they cannot become findings)
    screen_spread: float = 0.5
    search_top: int = 5
    search_size: int = 3
    search_refine: int = 4
    search_margin: float = 2.0
    #: cross-validation of a fitted parameter set: "refit" (each fold refitted by least squares from the
    #: full-data estimate, ``cv_nfev`` evaluations; the nominal cross-validation starts from ``theta0`` with
    #: ``max_nfev``) or "gauss_newton" (each fold one bounded Gauss-Newton step from the full-data estimate
    #: with the model's Jacobian there, which the fit has just computed, halved while the fold's training cost
    #: rises: one simulation per fold instead of a refit; :func:`cross_validate`). The simulation-error
    #: marine model uses "gauss_newton" (:attr:`~sixdof.identify.marine_sim_model.MarineSimModel.LOOP_SETTINGS`)
    cv_method: str = "refit"
    #: relative cost-reduction tolerance of every least-squares fit of the loop (``scipy`` ``ftol``)
    fit_ftol: float = 1e-8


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
    #: per-file nuisance parameters: {param: {shared, unit, per_flight [...], mean_deviation, std_deviation,
    #: vs_baseline {change, se, z, confidence, ...} (diagnosis), finding}}; empty without nuisance
    nuisance: dict[str, Any] = field(default_factory=dict)
    #: the set search (step 6): {greedy, best, agree, adopted, candidates [...]}; None when not run
    search: dict[str, Any] | None = None

    @property
    def base_model(self) -> GreyBoxModel:
        """The vehicle model (the nuisance wrapper's base, else ``model``)."""
        return self.model.base if isinstance(self.model, GroupNuisanceModel) else self.model

    @property
    def base_theta(self) -> np.ndarray:
        """``theta`` in the base model's layout, nuisance parameters at their shared value plus the mean
        per-file deviation (the typical flight)."""
        if isinstance(self.model, GroupNuisanceModel):
            return self.model.centred_base(self.theta)
        return self.theta

    @property
    def effect_keys(self) -> list[str]:
        return [a["key"] for a in self.added]

    @property
    def effect_names(self) -> list[str]:
        return [a["name"] for a in self.added]


def _say(cfg: LoopConfig, msg: str) -> None:
    if cfg.progress is not None:
        cfg.progress(msg)


# ------------------------------------------------------------------------------------- per-file nuisance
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
                   folds: Sequence[np.ndarray], sigma: np.ndarray, max_nfev: int = 30, method: str = "refit",
                   ftol: float = 1e-8) -> dict[str, Any]:
    """Per-fold held-out weighted cost, the assembled held-out prediction (N, C) and the fold estimates.

    ``method`` "refit": each fold's free parameters refitted on the other folds from ``theta`` (``max_nfev``
    evaluations, ``ftol``); "gauss_newton": :func:`_cv_gauss_newton` (``theta`` must be a fit of ``free`` on
    all the data; a per-file nuisance model always refits)."""
    if method not in ("refit", "gauss_newton"):
        raise ValueError(f"cross-validation method must be 'refit' or 'gauss_newton', got {method!r}")
    nm = model if isinstance(model, GroupNuisanceModel) else None
    if method == "gauss_newton" and nm is None:
        return _cv_gauss_newton(model, data, theta, free, folds, sigma)
    pred = np.zeros_like(data.y_filtered)
    costs = []
    thetas = []
    for m in folds:
        th = theta
        fr_free = list(free)
        if nm is not None:  # per-file nuisance: a held-out file's own is fitted on its held-out samples below; a
            # file with no held-out samples keeps its value (its own samples determine it); one split is refitted
            train, held = data.use & ~m, data.use & m
            keep = []
            for n in fr_free:
                if n in nm._dev:
                    rows_g = data.groups == nm._dev[n][1]
                    if not np.any(train[rows_g]) or not np.any(held[rows_g]):
                        continue
                keep.append(n)
            fr_free = keep
        if fr_free:
            fr = fit(model, data, theta, fr_free, sigma=sigma, mask=~m, max_nfev=max_nfev, uncertainty=False,
                     ftol=ftol)
            th = fr.theta
        if nm is not None:
            th = nm.fit_heldout(th, data, m, free, sigma, max_nfev)
        yhat = model.predict_filtered(th, data)
        pred[m] = yhat[m]
        costs.append(weighted_cost(data.y_filtered - yhat, sigma, m))
        thetas.append(th)
    return {"costs": np.array(costs), "pred": pred, "thetas": thetas}


def _predict_many(model: GreyBoxModel, thetas: Sequence[np.ndarray], data: ModelData) -> list[np.ndarray | None]:
    """Filtered predictions of several parameter vectors (the model's ``predict_filtered_many`` when it has one,
    e.g. concurrent simulations); None where the prediction fails (a diverged simulation)."""
    many = getattr(model, "predict_filtered_many", None)
    if many is not None:
        return list(many(thetas, data))
    out: list[np.ndarray | None] = []
    for th in thetas:
        try:
            y = model.predict_filtered(th, data)
        except FloatingPointError:
            y = None
        out.append(y if y is not None and np.all(np.isfinite(y)) else None)
    return out


def _cv_gauss_newton(model: GreyBoxModel, data: ModelData, theta: np.ndarray, free: Sequence[str],
                     folds: Sequence[np.ndarray], sigma: np.ndarray, halvings: int = 3) -> dict[str, Any]:
    """Cross-validation by one Gauss-Newton step per fold (``method="gauss_newton"`` of :func:`cross_validate`).

    ``theta`` is the least-squares estimate of ``free`` on all the data; a fold's estimate (fitted on the other
    folds) differs from it by a small step, which the linearisation about ``theta`` gives: the bounded
    linear least-squares step ``min |W (J dx + r)|^2`` over the fold's training rows (``J`` the model's
    Jacobian at ``theta``, which :func:`~sixdof.identify.fit.fit` computed at its last step, so a model that
    caches it pays nothing; ``W`` the channel weights ``1/sigma``; scaled by the parameter scales with a
    1e-9 relative ridge so that unidentifiable directions do not move; ``theta + dx`` kept inside the bounds;
    solved on the Cholesky factor of the normal equations, p x p).
    Every fold's step is then simulated (one prediction each, all together); a step that raises the fold's
    training cost (or diverges) is halved up to ``halvings`` times, else the fold keeps ``theta``. The
    held-out cost is that of the true (nonlinear) prediction at the fold's estimate."""
    from scipy.linalg import solve_triangular
    from scipy.optimize import lsq_linear

    from sixdof.identify.fit import _rows

    theta = np.asarray(theta, dtype=float)
    y = data.y_filtered
    base = model.predict_filtered(theta, data)
    free = list(dict.fromkeys(free))
    steps = []
    if free:
        idx = model.index(free)
        lo, hi = model.bounds(free)
        xs = model.scales(free)
        J = model.jacobian(theta, data, free)
        lb = np.minimum((lo - theta[idx]) / xs, 0.0)  # theta itself is always admissible
        ub = np.maximum((hi - theta[idx]) / xs, 0.0)
        for m in folds:
            rows = _rows(data, ~m)
            A = (J[rows] / sigma[None, :, None]).reshape(-1, len(free)) * xs[None, :]
            b = -((base[rows] - y[rows]) / sigma).ravel()
            # the same bounded least squares on its p x p normal-equation factor: |A z - b|^2 + ridge |z|^2 =
            # |R z - R^-T A^T b|^2 + const with R^T R = A^T A + ridge I
            G = A.T @ A
            G = G + 1e-9 * max(float(np.max(np.diag(G))), 1e-300) * np.eye(len(free))
            R = np.linalg.cholesky(G).T
            c = solve_triangular(R, A.T @ b, trans="T")
            sol = lsq_linear(R, c, bounds=(lb, ub), method="bvls")
            steps.append(sol.x * xs)
    else:
        idx = np.zeros(0, dtype=int)
        steps = [np.zeros(0) for _ in folds]
    train_cost0 = [weighted_cost(y - base, sigma, data.use & ~m) for m in folds]
    thetas: list[np.ndarray] = [theta] * len(folds)
    preds: list[np.ndarray] = [base] * len(folds)
    todo = [k for k, dx in enumerate(steps) if dx.size and np.any(dx != 0)]
    scale = 1.0
    for _ in range(halvings + 1):
        if not todo:
            break
        trial = []
        for k in todo:
            th = theta.copy()
            th[idx] = np.clip(theta[idx] + scale * steps[k], *model.bounds(free))
            trial.append(th)
        ys = _predict_many(model, trial, data)
        left = []
        for k, th, yk in zip(todo, trial, ys):
            if yk is not None and weighted_cost(y - yk, sigma, data.use & ~folds[k]) <= train_cost0[k]:
                thetas[k], preds[k] = th, yk
            else:
                left.append(k)
        todo = left
        scale *= 0.5
    pred = np.zeros_like(y)
    costs = []
    for m, yk in zip(folds, preds):
        pred[m] = yk[m]
        costs.append(weighted_cost(y - yk, sigma, m))
    return {"costs": np.array(costs), "pred": pred, "thetas": thetas}


def score_candidates(model: GreyBoxModel, data: ModelData, theta: np.ndarray, free: Sequence[str],
                     cands: Sequence[Effect], sigma: np.ndarray, steps: dict[str, dict[str, float]] | None = None
                     ) -> dict[str, float]:
    """Score test per candidate: share of the weighted residual energy removable by a linearised step in
    the candidate's parameters, orthogonal to the currently free parameters. ``steps`` (a dict, filled when
    given): that Gauss-Newton step {candidate key: {param: change}}."""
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
        if steps is not None:
            steps[c.key] = {p: float(v) for p, v in zip(c.params, coef)}
    return out


def _linear_z(steps: dict[str, float], spread: dict[str, dict[str, float]] | None, n_files: int) -> float | None:
    """Largest spread z of a candidate's Gauss-Newton step (None without a spread for its parameters)."""
    if not spread:
        return None
    zs = [st["z"] for p, v in steps.items() if (st := spread_test(v, spread.get(p), n_files)) is not None]
    return max(zs) if zs else None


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


def _vif(fr: FitResult | None, params: Sequence[str], model: GreyBoxModel) -> dict[str, float]:
    """Variance inflation 1 / (1 - R^2) of each of ``params`` by the other effects' free parameters in ``fr``
    (R^2 from the estimates' correlation matrix; nuisance parameters and the effect's own parameters are left
    out: the baseline spread was measured with them free)."""
    out = {p: 1.0 for p in params}
    if fr is None or fr.correlation.size == 0:
        return out
    nu = set(model.dev_names) if isinstance(model, GroupNuisanceModel) else set()
    pos = {n: i for i, n in enumerate(fr.free)}
    others = [pos[q] for q in fr.free if q not in params and q not in nu]
    if not others:
        return out
    C = fr.correlation
    for p in params:
        if p not in pos:
            continue
        i = pos[p]
        c = C[i, others]
        Coo = C[np.ix_(others, others)]
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(Coo))):
            continue
        r2 = float(c @ np.linalg.pinv(Coo, rcond=1e-10) @ c)
        out[p] = 1.0 / max(1.0 - min(r2, 1.0), 1e-6)
    return out


def _spread_stats(model: GreyBoxModel, theta_new: np.ndarray, theta_old: np.ndarray, params: Sequence[str],
                  spread: dict[str, dict[str, float]] | None, n_files: int,
                  fr: FitResult | None = None) -> dict[str, Any] | None:
    """:func:`spread_test` of the parameter of ``params`` with the largest z (None without a spread for them).

    The baseline spread of a parameter was measured with its effect fitted alone; fitted together with other
    effects (``fr``) its flight-to-flight variation grows by the variance inflation factor, so ``se`` is
    multiplied by sqrt(VIF) (``vif`` in the record): two nearly collinear effects that cancel each other are no
    finding even when each value alone looks large."""
    if not spread:
        return None
    vif = _vif(fr, params, model)
    best = None
    for p, i in zip(params, model.index(params)):
        st = spread_test(float(theta_new[i] - theta_old[i]), spread.get(p), n_files)
        if st is None:
            continue
        k = math.sqrt(vif.get(p, 1.0))
        st["se"] *= k
        st["z"] /= k
        if k > 1.0:
            from scipy import stats

            nb = st["n_baseline"]
            st["p_value"] = float(2.0 * (stats.t.sf(st["z"], nb - 1) if nb >= 2 else stats.norm.sf(st["z"])))
            st["confidence"] = 1.0 - st["p_value"]
        st["vif"] = vif.get(p, 1.0)
        if best is None or st["z"] > best["z"]:
            best = {"param": p, **st}
    return best


def _collinear(fr: FitResult, params: Sequence[str], limit: float, skip: Sequence[str] = ()) -> str | None:
    """Name of an already free parameter whose estimate correlates with one of ``params`` beyond ``limit``
    (the two are not separately identifiable from these data), else None. ``skip``: parameters left out (the
    per-file nuisance: a candidate's confusion with a flight's own mass shows in the flight-to-flight spread,
    which is measured with the nuisance free; a clean thrust channel makes the two correlate strongly even
    when both are well determined)."""
    C = fr.correlation
    if C.size == 0 or not np.all(np.isfinite(C)):
        return None
    idx = {n: i for i, n in enumerate(fr.free)}
    worst, name = 0.0, None
    sk = set(skip)
    for p in params:
        for q in fr.free:
            if q in params or q in sk:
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
    fr_new = chosen["_fit"]
    C = fr_new.correlation
    pos = {n: i for i, n in enumerate(fr_new.free)}
    new_params = added[-1]["effect"].params
    tries = []
    for a in added[:-1]:
        e = a["effect"]
        # only an effect whose estimates correlate with the new one's can have become redundant
        if C.size and np.all(np.isfinite(C)):
            r = max(abs(C[pos[p], pos[q]]) for p in e.params for q in new_params if p in pos and q in pos)
            if r < cfg.prune_correlation:
                continue
        tries.append(a)
    if cfg.cv_method == "gauss_newton" and not tries:
        return theta, free, None
    theta = _reweighted(model, data, theta, free, sigma, cfg)
    cur = cross_validate(model, data, theta, free, folds, sigma, cfg.cv_nfev, cfg.cv_method, cfg.fit_ftol)
    base = float(cur["costs"].sum())
    best = None
    for a in tries:
        e = a["effect"]
        th = theta.copy()
        idx = model.index(e.params)
        th[idx] = theta_start[idx]
        fr_free = [p for p in free if p not in e.params]
        fr = (fit(model, data, th, fr_free, sigma=sigma, max_nfev=cfg.max_nfev, ftol=cfg.fit_ftol) if fr_free
              else fit(model, data, th, []))
        cv = cross_validate(model, data, fr.theta, fr_free, folds, sigma, cfg.cv_nfev, cfg.cv_method, cfg.fit_ftol)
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


def _reweighted(model: GreyBoxModel, data: ModelData, theta: np.ndarray, free: Sequence[str], sigma: np.ndarray,
                cfg: LoopConfig) -> np.ndarray:
    """With ``cv_method="gauss_newton"``: ``theta`` refitted (warm, all the data) under the channel weights
    ``sigma`` of a new iteration, so that it is the least-squares estimate the Gauss-Newton cross-validation
    linearises about (the weights change after each fit, and with them the optimum of the free parameters:
    a candidate fitted from an estimate made under the old weights would get the credit of the new ones).
    Unchanged otherwise (the refit cross-validation re-converges each fold itself)."""
    if cfg.cv_method != "gauss_newton" or not list(free):
        return theta
    return fit(model, data, theta, list(free), sigma=sigma, max_nfev=cfg.max_nfev, ftol=cfg.fit_ftol,
               uncertainty=False).theta


def _check_candidate(model: GreyBoxModel, cfg: LoopConfig, fr: FitResult, theta_ref: np.ndarray, c: Effect,
                     n_files: int) -> dict[str, Any]:
    """Per-effect acceptance tests of a fitted candidate (spread, resolution floor, bounds, collinearity)."""
    skip = model.dev_names if isinstance(model, GroupNuisanceModel) and cfg.spread else []
    collinear = _collinear(fr, c.params, cfg.max_correlation, skip)
    st = _spread_stats(model, fr.theta, theta_ref, c.params, cfg.spread, n_files, fr)
    zmax = st["z"] if st is not None else None
    min_conf = cfg.min_confidence or 0.0
    beyond = st is None or (st["z"] >= cfg.spread_sigmas and st["confidence"] >= min_conf)
    idx_c = model.index(c.params)
    rel_change = float(np.max(np.abs(fr.theta[idx_c] - theta_ref[idx_c]) / model.scales(c.params)))
    lo_b, hi_b = model.bounds(c.params)
    span = hi_b - lo_b
    at_bound = [q for q, v, a, b, s in zip(c.params, fr.theta[idx_c], lo_b, hi_b, span) if min(v - a, b - v) <= 1e-3 * s]
    bound_ok = not (cfg.reject_at_bound and at_bound)
    bound_vals = {q: float(fr.theta[model.index([q])[0]]) for q in at_bound}
    ok = collinear is None and beyond and rel_change >= cfg.min_change and bound_ok
    why = [w for good, w in (
        (collinear is None, f"collinear with {collinear}"),
        (beyond, f"change within the normal flight-to-flight spread"
                 + (f" (z = {zmax:.2f} over {n_files} flight(s), {100 * st['confidence']:.1f} % confidence; needs "
                    f"{cfg.spread_sigmas:g} sigma" + (f" and {100 * min_conf:g} %" if min_conf else "") + ")"
                    if st is not None else "")),
        (rel_change >= cfg.min_change, "parameter change below the resolution floor"),
        (bound_ok, "; ".join(f"{q} at its bound {v:.4g}" for q, v in bound_vals.items()))) if not good]
    return {"ok": ok, "collinear": collinear, "spread": st, "zmax": zmax, "beyond": beyond, "rel_change": rel_change,
            "at_bound": at_bound, "bound_vals": bound_vals, "bound_ok": bound_ok, "why": why}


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

    With ``config.nuisance`` the model is wrapped in a :class:`GroupNuisanceModel` (``theta0`` and ``free`` in
    the base layout; the per-file deviations start at zero and are always free); ``LoopResult.model`` /
    ``theta`` are then in the wrapper's layout (``base_model`` / ``base_theta`` give the vehicle's).
    """
    cfg = config or LoopConfig()
    t_start = time.perf_counter()
    nuis = tuple(cfg.nuisance or ())
    if nuis and not isinstance(model, GroupNuisanceModel):
        base = model
        model = GroupNuisanceModel(base, nuis, data)
        theta = model.extend(base.neutral() if theta0 is None else np.asarray(theta0, dtype=float))
        free_names: list[str] = [n for n in (model.nominal_free if free is None else free) if n not in nuis]
        free_names += model.dev_names
    else:
        theta = model.neutral() if theta0 is None else np.asarray(theta0, dtype=float).copy()
        free_names = list(model.nominal_free if free is None else free)
    theta_start = theta.copy()
    n_files = _n_files(model, data)
    folds, fold_kind = make_folds(data, cfg.folds)
    inseg = data.use
    sigma0 = channel_sigma(residuals(model, data, theta), inseg)
    if free_names:
        _say(cfg, f"fitting the nominal free parameters {free_names}")
        fr = fit(model, data, theta, free_names, sigma=sigma0, max_nfev=cfg.max_nfev, ftol=cfg.fit_ftol)
        theta = fr.theta
    theta_nominal = theta.copy()
    free_nominal = list(free_names)
    ref_scale = _ref_scale(model, data, theta_start)
    if cfg.cv_method == "gauss_newton":  # folds linearised about the nominal fit (needs a fitted theta)
        cv0 = cross_validate(model, data, theta, list(free_names), folds, sigma0, cfg.cv_nfev, cfg.cv_method)
    else:
        cv0 = cross_validate(model, data, theta_start, list(free_names), folds, sigma0, cfg.max_nfev)
    err_before = error_metrics(data.y_filtered, cv0["pred"], data.channels, inseg, ref_scale)
    res0 = residuals(model, data, theta)
    diag_before = analyze_residuals(res0, data.y_filtered, data.y_filtered - res0, data.channels, data.use_segments,
                                    data.fs, data.fc, data.regressors, ref_scale)
    added: list[dict[str, Any]] = []
    iterations: list[dict[str, Any]] = []
    active: list[str] = []
    allowed = set(cfg.candidates) if cfg.candidates is not None else None
    first: dict[str, Any] = {}
    t_fit = time.perf_counter()
    t_marks = []  # start of each iteration
    while len(added) < cfg.max_effects:
        t_marks.append(time.perf_counter())
        it = len(iterations) + 1
        res = residuals(model, data, theta)
        sigma = channel_sigma(res, inseg)
        if cfg.cv_method == "gauss_newton" and free_names:  # the estimate under this iteration's weights
            theta = _reweighted(model, data, theta, free_names, sigma, cfg)
            res = residuals(model, data, theta)
        cur = cross_validate(model, data, theta, free_names, folds, sigma, cfg.cv_nfev, cfg.cv_method,
                             cfg.fit_ftol)
        rows = np.concatenate([np.arange(a, b, row_step(data)) for a, b in data.segments])
        rows = rows[data.use[rows]]
        cost_full = weighted_cost(res[rows], sigma)
        cands = [c for c in model.candidates(data, exclude=list(active) + list(cfg.exclude))
                 if allowed is None or c.key in allowed or c.name in allowed]
        if not cands:
            break
        steps: dict[str, dict[str, float]] = {}
        scores = score_candidates(model, data, theta, free_names, cands, sigma, steps)
        order = sorted(cands, key=lambda c: -scores.get(c.key, 0.0))
        # against a calibration's spread, a candidate whose linearised change stays well inside the normal
        # flight-to-flight spread (z < screen_spread x spread_sigmas) cannot become a finding: not fitted
        lz = {c.key: _linear_z(steps.get(c.key, {}), cfg.spread, n_files) for c in cands}
        within = [c.key for c in order
                  if (z_ := lz[c.key]) is not None and z_ < cfg.screen_spread * cfg.spread_sigmas]
        top = [c for c in order if scores.get(c.key, 0.0) >= cfg.min_score and c.key not in within][: cfg.screen_top]
        _say(cfg, f"iteration {it}: screened {len(cands)} candidates, best scores "
                  + ", ".join(f"{c.key} {scores[c.key]:.3f}" for c in order[:4]))
        table = []
        fits = []
        for c in top:
            fr = fit(model, data, theta, free_names + list(c.params), sigma=sigma, max_nfev=cfg.max_nfev,
                     ftol=cfg.fit_ftol)
            cv = cross_validate(model, data, fr.theta, free_names + list(c.params), folds, sigma, cfg.cv_nfev,
                                cfg.cv_method, cfg.fit_ftol)
            fits.append((c, fr, cv))
        # one effective sample count for the whole iteration (median over the candidates' fitted residuals),
        # so the information criterion compares candidates on their cost and parameter count only
        n_eff = float(np.median([max(fr.n_eff, 2.0) for _, fr, _ in fits])) if fits else 2.0
        if it == 1:
            first = {"sigma": sigma, "cv": cur, "cost_full": cost_full, "n_eff": n_eff, "scores": scores,
                     "within_spread": set(within),
                     "fits": {frozenset([c.key]): (fr, cv) for c, fr, cv in fits}}
        for c, fr, cv in fits:
            rel_f = 1.0 - cv["costs"] / np.maximum(cur["costs"], 1e-300)
            pooled = 1.0 - float(cv["costs"].sum() / max(cur["costs"].sum(), 1e-300))
            p = len(c.params)
            ratio = max(fr.cost, 1e-300) / max(cost_full, 1e-300)
            dbic = n_eff * math.log(ratio) + p * math.log(max(n_eff, 2.0))
            daic = n_eff * math.log(ratio) + 2 * p
            wins = float(np.mean(rel_f > 0))
            chk = _check_candidate(model, cfg, fr, theta, c, n_files)
            sig = pooled >= cfg.min_improvement and wins >= cfg.min_fold_fraction and dbic < -cfg.bic_margin and chk["ok"]
            row = {"key": c.key, "name": c.name, "score": scores[c.key], "heldout_cost": float(cv["costs"].sum()),
                   "heldout_cost_current": float(cur["costs"].sum()), "improvement": pooled,
                   "fold_improvements": rel_f.tolist(), "fold_wins": wins, "delta_bic": dbic, "delta_aic": daic,
                   "n_eff": n_eff, "significant": bool(sig), "collinear_with": chk["collinear"],
                   "change_vs_normal_spread": chk["zmax"], "spread_test": chk["spread"],
                   "change_vs_scale": chk["rel_change"], "at_bound": chk["at_bound"],
                   "rejected_because": [why for ok, why in (
                       (pooled >= cfg.min_improvement, f"held-out improvement < {cfg.min_improvement:g}"),
                       (wins >= cfg.min_fold_fraction, f"improves in < {cfg.min_fold_fraction:g} of the folds"),
                       (dbic < -cfg.bic_margin, "BIC does not improve")) if not ok] + chk["why"],
                   "at_bound_values": chk["bound_vals"],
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
                           "scores": scores, "linearised_spread_z": {k: v for k, v in lz.items() if v is not None},
                           "screened_within_spread": within,
                           "evaluated": [{k: v for k, v in r.items() if not k.startswith("_")} for r in table],
                           "chosen": chosen["key"] if chosen else None})
        if chosen is None:
            _say(cfg, f"iteration {it}: no significant candidate; stopping")
            break
        c = chosen["_effect"]
        fr = chosen["_fit"]
        theta = fr.theta
        free_names = free_names + list(c.params)
        active.append(c.key)
        added.append(_added_record(c, chosen, it, table))
        _say(cfg, f"iteration {it}: added {c.key} (held-out improvement {100 * chosen['improvement']:.1f} %)")
        if cfg.prune and len(added) >= 2:
            theta, free_names, removed = _prune(model, data, theta, theta_start, free_names, added, folds, cfg, chosen)
            if removed is not None:
                active.remove(removed["key"])
                iterations[-1]["removed"] = {k: v for k, v in removed.items() if k != "effect"}
                _say(cfg, f"iteration {it}: removed {removed['key']} (no longer needed: held-out cost "
                          f"{100 * removed['cost_change']:+.2f} % without it)")
    t_marks.append(time.perf_counter())
    search_rec = None
    if cfg.search and first:
        theta, free_names, added, search_rec = _search(model, data, theta_nominal, free_nominal, theta, free_names,
                                                       added, folds, first, cfg, n_files, allowed)
    t_loop = time.perf_counter()
    sigma = channel_sigma(residuals(model, data, theta), inseg)
    final = (fit(model, data, theta, free_names, sigma=sigma, max_nfev=cfg.max_nfev, ftol=cfg.fit_ftol)
             if free_names else fit(model, data, theta, []))
    theta = final.theta
    cv1 = cross_validate(model, data, theta, free_names, folds, sigma, cfg.max_nfev, cfg.cv_method, cfg.fit_ftol)
    err_after = error_metrics(data.y_filtered, cv1["pred"], data.channels, inseg, ref_scale)
    res1 = residuals(model, data, theta)
    diag_after = analyze_residuals(res1, data.y_filtered, data.y_filtered - res1, data.channels, data.use_segments,
                                   data.fs, data.fc, data.regressors, ref_scale)
    unexpl = describe_unexplained(diag_after, data.channels, data.units)
    for a in added:  # the finding's confidence against the flight-to-flight spread, with the final values
        a["confidence"] = _confidence(model, data, theta, theta_start, a["effect"], cfg, n_files, sigma, final)
    nuis_rec = _nuisance_summary(model, theta, theta_start, final, cfg, n_files) if nuis else {}
    t_end = time.perf_counter()
    return LoopResult(model, data, theta_start, theta, free_names, added, iterations, final, err_before, err_after,
                      diag_before, diag_after, unexpl, cv0["pred"], cv1["pred"], list(folds), fold_kind, sigma,
                      {"total": t_end - t_start, "nominal": t_fit - t_start, "selection": t_loop - t_fit,
                       **{f"iteration_{k + 1}": b - a for k, (a, b) in enumerate(zip(t_marks, t_marks[1:]))},
                       "final": t_end - t_loop}, cfg,
                      nuis_rec, search_rec)


def _added_record(c: Effect, chosen: dict[str, Any], it: int, table: Sequence[dict[str, Any]]) -> dict[str, Any]:
    return {"key": c.key, "name": c.name, "effect": c, "improvement": chosen["improvement"],
            "heldout_cost_before": chosen["heldout_cost_current"], "heldout_cost_after": chosen["heldout_cost"],
            "delta_bic": chosen["delta_bic"], "delta_aic": chosen["delta_aic"],
            "fold_improvements": chosen["fold_improvements"], "params_at_addition": dict(chosen["params"]),
            "stderr_at_addition": dict(chosen["stderr"]), "iteration": it, "at_bound": chosen["at_bound"],
            "alternatives": [{"key": r["key"], "improvement": r["improvement"],
                              "significant": r["significant"]} for r in table if r is not chosen]}


def _confidence(model: GreyBoxModel, data: ModelData, theta: np.ndarray, theta_start: np.ndarray, effect: Effect,
                cfg: LoopConfig, n_files: int, sigma: np.ndarray, final: FitResult | None = None) -> dict[str, Any] | None:
    """The spread test of an added effect at the final values, plus (several files) the per-file estimates:
    each file's change fitted on its own samples (its nuisance free, the rest at the final values), their
    mean, standard deviation, t = mean / (sd / sqrt(n)) and whether all have the sign of the pooled change."""
    st = _spread_stats(model, theta, theta_start, effect.params, cfg.spread, n_files, final)
    if st is None:
        return None
    p = st["param"]
    if n_files >= 2:
        per = []
        nm = model if isinstance(model, GroupNuisanceModel) else None
        base = nm.base if nm is not None else model
        i_b = int(base.index([p])[0])
        ref = (nm.theta_of(theta_start, -1) if nm is not None else theta_start)[i_b]
        for g, idx, sub, f in group_parts(data):
            if not sub.use.any():
                continue
            tg = nm.theta_of(theta, g) if nm is not None else np.array(theta, dtype=float)
            free_g = list(effect.params) + (list(nm.nuisance) if nm is not None else [])
            r = fit(base, sub, tg, free_g, sigma=sigma, max_nfev=cfg.cv_nfev * 2, uncertainty=False)
            per.append({"file": f, "change": float(r.values[p] - ref)})
        ch = np.array([x["change"] for x in per])
        if ch.size >= 2:
            sd = float(np.std(ch, ddof=1))
            st["per_flight"] = per
            st["per_flight_mean"] = float(ch.mean())
            st["per_flight_std"] = sd
            st["per_flight_t"] = float(ch.mean() / (sd / math.sqrt(ch.size))) if sd > 0 else float("inf")
            st["same_sign"] = bool(np.all(np.sign(ch) == np.sign(st["change"])))
    return st


def _nuisance_summary(model: GreyBoxModel, theta: np.ndarray, theta_start: np.ndarray, final: FitResult,
                      cfg: LoopConfig, n_files: int) -> dict[str, Any]:
    """Per-file values of the nuisance parameters and, against a calibration's nuisance spread, the test of
    their mean deviation (a consistent shift of e.g. the mass over the diagnosed flights)."""
    if not isinstance(model, GroupNuisanceModel):
        return {}
    out: dict[str, Any] = {}
    for q in model.nuisance:
        i = model._base_idx[q]
        shared = float(theta[i])
        rows = []
        for g in model.groups:
            n = f"{q}@flight{g}"
            d = float(theta[model.index([n])[0]])
            rows.append({"flight": g, "file": model.files.get(g), "deviation": d, "value": shared + d,
                         "stderr": final.stderr.get(n)})
        devs = np.array([r["deviation"] for r in rows])
        sp = model.base.spec(q)
        rec: dict[str, Any] = {"shared": shared, "unit": sp.unit, "per_flight": rows,
                               "mean_deviation": float(devs.mean()) if devs.size else 0.0,
                               "std_deviation": float(np.std(devs, ddof=1)) if devs.size >= 2 else None}
        if sp.path == "mass":  # the deviation as a fraction of the vehicle's (shared) mass
            rec["relative_to_mass"] = sp.factor * rec["mean_deviation"] / (sp.offset + sp.factor * shared)
        st = spread_test(rec["mean_deviation"], (cfg.spread or {}).get(q), n_files)
        if st is not None:
            rel = abs(rec["mean_deviation"]) / float(model.base.spec(q).scale)
            st["finding"] = bool(st["z"] >= cfg.spread_sigmas and st["confidence"] >= (cfg.min_confidence or 0.0)
                                 and rel >= cfg.min_change)
            st["same_sign"] = bool(np.all(np.sign(devs) == np.sign(rec["mean_deviation"])))
            rec["vs_baseline"] = st
        out[q] = rec
    return out


def _search(model: GreyBoxModel, data: ModelData, theta0: np.ndarray, free0: list[str], theta_g: np.ndarray,
            free_g: list[str], added: list[dict[str, Any]], folds: Sequence[np.ndarray], first: dict[str, Any],
            cfg: LoopConfig, n_files: int, allowed: set[str] | None):
    """Step 6 of the module docstring. Returns (theta, free, added, record)."""
    sigma = first["sigma"]
    cv_empty = float(first["cv"]["costs"].sum())
    n_eff = max(float(first["n_eff"]), 2.0)
    scores = first["scores"]
    greedy = [a["key"] for a in added]
    cands = {c.key: c for c in model.candidates(data, exclude=list(cfg.exclude))
             if allowed is None or c.key in allowed or c.name in allowed}
    ranked = [k for k in sorted(scores, key=lambda k: -scores[k])
              if k in cands and scores[k] >= cfg.min_score and k not in first.get("within_spread", ())]
    pool = [k for k in greedy if k in cands]
    for k in ranked:
        if len(pool) >= max(cfg.search_top, len(greedy)):
            break
        if k not in pool:
            pool.append(k)
    size = min(max(cfg.search_size, len(greedy)), len(pool))
    sets = [frozenset(S) for r in range(1, size + 1) for S in itertools.combinations(pool, r)]
    if not sets:
        return theta_g, free_g, added, None
    # linearised ranking of every set from one Jacobian at the nominal fit
    rows = np.concatenate([np.arange(a, b, row_step(data)) for a, b in data.segments])
    rows = rows[data.use[rows]]
    e = (residuals(model, data, theta0)[rows] / sigma).ravel()
    pnames = list(dict.fromkeys(p for k in pool for p in cands[k].params))
    J = model.jacobian(theta0, data, list(free0) + pnames)[rows] / sigma[None, :, None]
    J = J.reshape(-1, J.shape[-1])
    nf = len(free0)
    if nf:
        Q, _ = np.linalg.qr(J[:, :nf])
        e_p = e - Q @ (Q.T @ e)
        Jp = J[:, nf:] - Q @ (Q.T @ J[:, nf:])
    else:
        e_p, Jp = e, J
    col = {n: i for i, n in enumerate(pnames)}
    e0 = max(float(e_p @ e_p), 1e-300)  # the empty set's cost (nominal parameters refitted)
    lin = {}
    for S in sets:
        ps = [p for k in S for p in cands[k].params]
        A = Jp[:, [col[p] for p in ps]]
        coef, *_ = np.linalg.lstsq(A, e_p, rcond=None)
        r = e_p - A @ coef
        lin[S] = n_eff * math.log(max(float(r @ r), 1e-300 * e0) / e0) + len(ps) * math.log(n_eff)
    gset = frozenset(greedy)
    refine = sorted(sets, key=lambda S: lin[S])[: cfg.search_refine]
    # every single effect of the pool, and the greedy set and its subsets, are always scored (an invalid
    # greedy set falls back to a valid part; a single effect hidden behind better-fitting sets is not missed)
    refine += [frozenset([k]) for k in pool]
    refine += [frozenset(S) for r in range(1, len(greedy) + 1) for S in itertools.combinations(greedy, r)
               if frozenset(S) in lin]
    memo = dict(first["fits"])
    th_guess = np.array(theta0, dtype=float)
    for k in pool:  # warm starts: the greedy values, else the single-effect fits
        idx = model.index(cands[k].params)
        if k in greedy:
            th_guess[idx] = theta_g[idx]
        elif frozenset([k]) in memo:
            th_guess[idx] = memo[frozenset([k])][0].theta[idx]

    def evaluate(S: frozenset) -> dict[str, Any]:
        ps = [p for k in sorted(S) for p in cands[k].params]
        if S in memo:
            fr, cv = memo[S]
        else:
            start = np.array(theta0, dtype=float)
            idx = model.index(ps)
            start[idx] = th_guess[idx]
            fr = fit(model, data, start, list(free0) + ps, sigma=sigma, max_nfev=cfg.max_nfev, ftol=cfg.fit_ftol)
            cv = cross_validate(model, data, fr.theta, list(free0) + ps, folds, sigma, cfg.cv_nfev, cfg.cv_method,
                                cfg.fit_ftol)
            memo[S] = (fr, cv)
        J_cv = float(cv["costs"].sum())
        score = n_eff * math.log(max(J_cv, 1e-300) / max(cv_empty, 1e-300)) + len(ps) * math.log(n_eff)
        imp = 1.0 - J_cv / max(cv_empty, 1e-300)
        wins = float(np.mean(cv["costs"] < first["cv"]["costs"]))
        checks = {k: _check_candidate(model, cfg, fr, theta0, cands[k], n_files) for k in S}
        why = [f"{k}: {w}" for k, ch in checks.items() for w in ch["why"]]
        if imp < cfg.min_improvement:
            why.append(f"held-out improvement < {cfg.min_improvement:g}")
        if wins < cfg.min_fold_fraction:
            why.append(f"improves in < {cfg.min_fold_fraction:g} of the folds")
        if score >= -cfg.bic_margin:
            why.append("held-out BIC does not improve")
        return {"set": sorted(S), "heldout_cost": J_cv, "improvement": imp, "fold_wins": wins, "score": score,
                "linearised_score": lin.get(S), "valid": not why, "rejected_because": why,
                "params": {p: float(fr.theta[model.index([p])[0]]) for p in ps}, "_fit": fr, "_cv": cv,
                "_checks": checks}

    evals = [evaluate(S) for S in dict.fromkeys(refine)]
    valid = [r for r in evals if r["valid"]]
    best = min(valid, key=lambda r: r["score"]) if valid else None
    g_eval = next((r for r in evals if frozenset(r["set"]) == gset), None)
    g_score = g_eval["score"] if g_eval is not None else 0.0  # the empty greedy set scores 0
    g_valid = g_eval is None or g_eval["valid"]
    best_set = frozenset(best["set"]) if best is not None else frozenset()
    agree = best_set == gset
    # the search's set replaces the greedy one when it scores better by the margin, or when the greedy set
    # fails the acceptance tests under the search's common channel weights (then even by the empty set)
    adopt = not agree and (not g_valid or (best is not None and best["score"] < g_score - cfg.search_margin))
    rec = {"pool": pool, "max_size": size, "n_sets": len(sets), "greedy": greedy,
           "greedy_score": g_score if gset else 0.0, "greedy_valid": bool(g_valid), "best": sorted(best_set),
           "best_score": best["score"] if best is not None else 0.0, "agree": agree, "adopted": bool(adopt),
           "margin": cfg.search_margin,
           "candidates": [{k: v for k, v in r.items() if not k.startswith("_")} for r in sorted(evals, key=lambda r: r["score"])]}
    msg = ("greedy and set search agree" if agree else
           f"greedy selection {', '.join(greedy) or 'none'} and set search {', '.join(sorted(best_set)) or 'none'} "
           "disagree" + ("" if g_valid or g_eval is None else " (the greedy set fails the acceptance tests: "
                         + "; ".join(g_eval["rejected_because"]) + ")")
           + ("; the search's set is used" if adopt else "; the greedy set is kept (within the margin)"))
    rec["statement"] = msg
    _say(cfg, msg)
    if not adopt:
        return theta_g, free_g, added, rec
    if not best_set:
        return np.array(theta0, dtype=float), list(free0), [], rec
    # rebuild the added records for the adopted set: members ordered by their single-effect linearised score,
    # each record's improvement is over the set of the members before it
    order = sorted(best_set, key=lambda k: lin.get(frozenset([k]), 0.0))
    new_added: list[dict[str, Any]] = []
    prev_cost, prev_folds = cv_empty, first["cv"]["costs"]
    prev_fit_cost = first["cost_full"]
    for j, k in enumerate(order):
        S = frozenset(order[: j + 1])
        r = next((x for x in evals if frozenset(x["set"]) == S), None) or evaluate(S)
        fr, cv = r["_fit"], r["_cv"]
        c = cands[k]
        pk = len(c.params)
        dbic = n_eff * math.log(max(fr.cost, 1e-300) / max(prev_fit_cost, 1e-300)) + pk * math.log(n_eff)
        daic = n_eff * math.log(max(fr.cost, 1e-300) / max(prev_fit_cost, 1e-300)) + 2 * pk
        chosen = {"improvement": 1.0 - r["heldout_cost"] / max(prev_cost, 1e-300), "heldout_cost_current": prev_cost,
                  "heldout_cost": r["heldout_cost"], "delta_bic": dbic, "delta_aic": daic,
                  "fold_improvements": (1.0 - cv["costs"] / np.maximum(prev_folds, 1e-300)).tolist(),
                  "params": {n: fr.values[n] for n in c.params}, "stderr": {n: fr.stderr[n] for n in c.params},
                  "at_bound": r["_checks"][k]["at_bound"]}
        rec_k = _added_record(c, chosen, 0, [])
        rec_k["selected_by"] = "set search"
        rec_k["alternatives"] = [{"key": "+".join(x["set"]), "improvement": x["improvement"], "significant": x["valid"]}
                                 for x in evals if x is not r and len(x["set"]) == j + 1][:3]
        new_added.append(rec_k)
        prev_cost, prev_folds, prev_fit_cost = r["heldout_cost"], cv["costs"], fr.cost
    assert best is not None
    fr_best = best["_fit"]
    return fr_best.theta, list(free0) + [p for k in order for p in cands[k].params], new_added, rec


def report_extra(result: LoopResult) -> dict[str, Any]:
    """Top-level report entries of the nuisance and the set search (pass as ``build_report(..., extra=)``):
    ``nuisance`` (:attr:`LoopResult.nuisance`) and ``selection_search`` (:attr:`LoopResult.search`)."""
    out: dict[str, Any] = {}
    if result.nuisance:
        out["nuisance"] = result.nuisance
    if result.search is not None:
        out["selection_search"] = result.search
    return out


# ------------------------------------------------------------------------------------------- pipeline
def effect_spread(model: GreyBoxModel, parts: Sequence[ModelData], theta: np.ndarray,
                  config: LoopConfig | None = None) -> dict[str, dict[str, float]]:
    """Flight-to-flight spread of every candidate effect under the calibration ``theta`` (base layout): each
    candidate is fitted alone (as a change from ``theta``) on each baseline file, together with that file's
    nuisance parameters (``config.nuisance``: their per-flight variation is then not part of the spread, and
    effects in :func:`nuisance_conflict` get none); returns {param: {"std", "mean", "n"}} over the files
    (needs >= 3 files). :func:`diagnose` accepts an effect only when its change exceeds ``spread_sigmas`` of
    this spread (standard error over the diagnosed files, :func:`spread_test`), so ordinary differences
    between normal flights are not reported."""
    cfg = config or LoopConfig()
    if len(parts) < 3:
        return {}
    nuis = [q for q in (cfg.nuisance or ()) if q in model.names]
    vals: dict[str, list[float]] = {}
    for d in parts:
        th = np.asarray(theta, dtype=float)
        if nuis:  # the file's own nuisance first (cheap), then every candidate with it
            th = fit(model, d, th, nuis, max_nfev=cfg.cv_nfev * 2, uncertainty=False).theta
        sigma = channel_sigma(residuals(model, d, th), d.use)
        for c in model.candidates(d):
            if nuis and nuisance_conflict(model, c, nuis):
                continue
            fr = fit(model, d, th, list(c.params) + nuis, sigma=sigma, max_nfev=cfg.cv_nfev * 2, uncertainty=False)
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

"""Grey-box least-squares fit of a :class:`~sixdof.identify.greybox.GreyBoxModel`'s free parameters.

The cost is the channel-weighted mean squared prediction error of the low-pass filtered channels::

    J(theta) = 1/n sum_k sum_c ((y_f[k, c] - yhat_f[k, c](theta)) / sigma_c)^2

minimised by ``scipy.optimize.least_squares`` (trust-region reflective, bounds from the parameter specs,
Jacobian from the model: forward differences of the numpy quadcopter model, ``jax.jacfwd`` of the marine
models). ``sigma_c`` are fixed channel scales (by default the residual standard deviation of the starting
model) so the channels' units do not matter. Rows are decimated to about 4 samples per filter cutoff
period (the filtered residual carries no more information).

Standard errors: ``cov = s^2 (J^T J)^-1 * (n_rows / n_eff)`` with ``s^2 = RSS / (n_rows - p)`` and ``n_eff``
the effective number of independent residuals (integrated autocorrelation time of each channel's residual,
Ljung & Box style truncation), so coloured residuals widen the error bars instead of understating them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from scipy.optimize import least_squares

from sixdof.identify.greybox import GreyBoxModel
from sixdof.identify.model_data import ModelData

__all__ = ["FitResult", "fit", "residuals", "channel_sigma", "weighted_cost", "effective_samples", "row_step"]


@dataclass
class FitResult:
    """Outcome of :func:`fit`. ``theta`` is the full parameter vector; ``values``/``stderr`` the free ones."""

    theta: np.ndarray
    free: list[str]
    values: dict[str, float]
    stderr: dict[str, float]
    cov: np.ndarray
    cost: float
    sigma: np.ndarray
    n_rows: int
    n_eff: float
    success: bool
    nfev: int
    message: str
    correlation: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    def summary(self, model: GreyBoxModel | None = None) -> str:
        parts = []
        for n in self.free:
            u = f" {model.spec(n).unit}" if model is not None else ""
            parts.append(f"{n} = {self.values[n]:.6g} +- {self.stderr[n]:.2g}{u}")
        return f"cost {self.cost:.6g} ({self.n_rows} rows, n_eff {self.n_eff:.0f}); " + "; ".join(parts)


def row_step(data: ModelData) -> int:
    """Decimation of the filtered rows: about 4 rows per cutoff period (1 when unfiltered)."""
    fc = data.fc_max
    if fc is None or fc <= 0:
        return 1
    return max(1, int(data.fs / (4.0 * fc)))


def residuals(model: GreyBoxModel, data: ModelData, theta: np.ndarray) -> np.ndarray:
    """Filtered residual y_f - yhat_f (N, C)."""
    return data.y_filtered - model.predict_filtered(theta, data)


def channel_sigma(res: np.ndarray, mask: np.ndarray | None = None, floor: np.ndarray | float | None = None) -> np.ndarray:
    """Per-channel RMS of the residual (the channel weights); a tiny floor keeps zero channels finite."""
    r = res if mask is None else res[mask]
    s = np.sqrt(np.mean(r * r, axis=0))
    fl = 1e-12 if floor is None else floor
    base = np.maximum(np.nanmax(s) * 1e-9, 1e-300)
    return np.maximum(np.maximum(s, fl), base)


def weighted_cost(res: np.ndarray, sigma: np.ndarray, mask: np.ndarray | None = None) -> float:
    r = res if mask is None else res[mask]
    if r.shape[0] == 0:
        return float("nan")
    return float(np.mean(np.sum((r / sigma) ** 2, axis=1)))


def effective_samples(res: np.ndarray, segments: Sequence[tuple[int, int]] | None = None, max_lag: int = 400) -> float:
    """Sum over channels of n / tau_int, tau_int = 1 + 2 sum_k rho_k (summed until rho_k < 0.05)."""
    res = np.asarray(res, dtype=float)
    n, c = res.shape
    total = 0.0
    for j in range(c):
        x = res[:, j] - res[:, j].mean()
        v = float(np.dot(x, x))
        if v <= 0 or n < 4:
            total += n
            continue
        L = min(max_lag, n // 2)
        f = np.fft.rfft(x, 2 * n)
        ac = np.fft.irfft(f * np.conj(f))[: L + 1] / v
        tau = 1.0
        for k in range(1, L + 1):
            if ac[k] < 0.05:
                break
            tau += 2.0 * ac[k]
        total += n / tau
    return float(total)


def _rows(data: ModelData, mask: np.ndarray | None) -> np.ndarray:
    step = row_step(data)
    sel = np.zeros(data.n, dtype=bool)
    for i0, i1 in data.segments:
        sel[i0:i1:step] = True
    sel &= data.use
    if mask is not None:
        sel &= mask
    return np.flatnonzero(sel)


def fit(
    model: GreyBoxModel,
    data: ModelData,
    theta0: np.ndarray,
    free: Sequence[str],
    *,
    sigma: np.ndarray | None = None,
    mask: np.ndarray | None = None,
    max_nfev: int = 40,
    xtol: float = 1e-8,
    ftol: float = 1e-8,
    uncertainty: bool = True,
) -> FitResult:
    """Fit ``free`` parameters (names of the model's layout) starting from ``theta0``.

    ``mask`` (N,) bool restricts the rows (cross-validation training set); ``sigma`` (C,) channel scales
    (default: RMS residual of ``theta0``). Parameters outside ``free`` stay at their ``theta0`` values.
    """
    free = list(dict.fromkeys(free))
    theta0 = np.asarray(theta0, dtype=float)
    rows = _rows(data, mask)
    yf = data.y_filtered
    if sigma is None:
        sigma = channel_sigma(residuals(model, data, theta0), mask)
    sigma = np.asarray(sigma, dtype=float)
    nr = rows.size
    norm = 1.0 / np.sqrt(max(nr, 1))
    idx = model.index(free) if free else np.zeros(0, dtype=int)

    def full(x: np.ndarray) -> np.ndarray:
        th = theta0.copy()
        th[idx] = x
        return th

    def fun(x: np.ndarray) -> np.ndarray:
        pred = model.predict_filtered(full(x), data)
        return (((pred[rows] - yf[rows]) / sigma) * norm).ravel()

    def jac(x: np.ndarray) -> np.ndarray:
        J = model.jacobian(full(x), data, free)[rows]  # (nr, C, p)
        return ((J / sigma[None, :, None]) * norm).reshape(nr * len(sigma), len(free))

    if not free:
        r = fun(np.zeros(0))
        cost = float(np.sum(r * r))
        return FitResult(theta0.copy(), [], {}, {}, np.zeros((0, 0)), cost, sigma, nr, float(nr), True, 1,
                         "no free parameters")
    lo, hi = model.bounds(free)
    xs = model.scales(free)
    # trust-region-reflective stalls on a bound (its scaling uses the distance to it): start slightly inside
    gap = np.minimum(1e-2 * xs, 0.25 * (hi - lo))
    x0 = np.clip(theta0[idx], lo + gap, hi - gap)
    sol = least_squares(fun, x0, jac=jac, bounds=(lo, hi), x_scale=xs, method="trf", max_nfev=max_nfev,
                        xtol=xtol, ftol=ftol, gtol=1e-10)
    theta = full(sol.x)
    r = sol.fun
    cost = float(np.sum(r * r))
    stderr = {n: float("nan") for n in free}
    cov = np.full((len(free), len(free)), np.nan)
    corr = np.full((len(free), len(free)), np.nan)
    n_eff = float(nr)
    if uncertainty:
        res_full = residuals(model, data, theta)
        msk = data.use.copy()
        if mask is not None:
            msk &= mask
        n_eff_full = effective_samples(res_full[msk] / sigma)
        n_eff = min(float(nr * len(sigma)), n_eff_full)
        J = sol.jac / norm  # unnormalised rows
        rss = cost / norm**2
        dof = max(J.shape[0] - len(free), 1)
        s2 = rss / dof
        inflate = max(1.0, (nr * len(sigma)) / max(n_eff, 1.0))
        try:
            JTJ = J.T @ J
            cov = np.linalg.pinv(JTJ, rcond=1e-12) * s2 * inflate
            sd = np.sqrt(np.clip(np.diag(cov), 0, None))
            stderr = {n: float(v) for n, v in zip(free, sd)}
            with np.errstate(invalid="ignore", divide="ignore"):
                corr = cov / np.outer(sd, sd)
        except np.linalg.LinAlgError:
            pass
    return FitResult(theta, free, {n: float(theta[i]) for n, i in zip(free, idx)}, stderr, cov, cost, sigma, nr,
                     n_eff, bool(sol.success), int(sol.nfev), str(sol.message), corr)

"""Per-flight nuisance parameters and the flight-to-flight spread test of the calibration loop.

:class:`GroupNuisanceModel` fits chosen parameters (e.g. the quad's mass) per file (``data.groups``) as
``p@flight<g>`` deviations; :func:`spread_test` compares a change with the baseline flights' spread.
Split from :mod:`sixdof.identify.loop`, which re-exports these names.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from sixdof.identify.fit import fit
from sixdof.identify.greybox import GreyBoxModel
from sixdof.identify.model_data import EQUIVALENT, Effect, ModelData, ParamSpec

__all__ = ["group_parts", "nuisance_conflict", "GroupNuisanceModel", "spread_test"]


def group_parts(data: ModelData) -> list[tuple[int, np.ndarray, ModelData, str | None]]:
    """One ``(group, rows, sub-data, file)`` per file (``data.groups`` value) of ``data``: its segments as
    their own ModelData (caches in ``meta`` dropped), the row indices into ``data``. Cached in ``data.meta``."""
    c = data.meta.get("_group_parts")
    if c is not None and c[0] == id(data) and c[1] == data.n:
        return c[2]
    seg_g = [int(data.groups[a]) for a, b in data.segments]
    out = []
    for g in sorted(set(seg_g)):
        si = [i for i, sg in enumerate(seg_g) if sg == g]
        sub = data.subset(si)
        sub.meta = {k: v for k, v in sub.meta.items() if not str(k).startswith("_")}
        idx = np.concatenate([np.arange(*data.segments[i]) for i in si])
        if np.any(data.groups[idx] != g):
            raise ValueError("a segment spans several files (data.groups); per-file nuisance needs one file per segment")
        f = data.sources[si[0]].get("file") if data.sources else None
        out.append((g, idx, sub, f))
    data.meta["_group_parts"] = (id(data), data.n, out)
    return out


def nuisance_conflict(model: GreyBoxModel, effect: Effect, nuisance: Sequence[str]) -> bool:
    """True when ``effect`` touches a nuisance parameter or is :data:`EQUIVALENT` to an effect that does
    (e.g. a constant vertical force next to a per-flight mass): it is then no candidate."""
    nu = set(nuisance)
    if set(effect.params) & nu:
        return True
    for k in (effect.key, effect.name):
        other = EQUIVALENT.get(k)
        if other is not None and other in model.effects and set(model.effects[other].params) & nu:
            return True
    return False


class GroupNuisanceModel(GreyBoxModel):
    """``base`` plus per-file nuisance parameters: for each ``p`` in ``nuisance`` and each file ``g`` of
    ``data`` (``data.groups`` values with used samples), ``p@flight<g>`` is file g's deviation from the shared
    ``p`` (same unit; bounds: the base bounds relative to neutral). The layout is the base layout followed by
    the deviations; file g's samples are predicted by the base model with ``p = shared + deviation`` on its own
    segments (:func:`group_parts`), so the filtered prediction and the Jacobian equal the base model's file by
    file. Candidates: the base candidates less those in :func:`nuisance_conflict`."""

    def __init__(self, base: GreyBoxModel, nuisance: Sequence[str], data: ModelData):
        super().__init__()
        self.base = base
        self.nuisance = tuple(dict.fromkeys(nuisance))
        for a in ("vehicle", "kind", "body_frame", "channels", "units"):
            setattr(self, a, getattr(base, a))
        parts = group_parts(data)
        self.groups = [g for g, _, sub, _ in parts if sub.use.any()]
        self.files = {g: f for g, _, _, f in parts}
        self.n_base = len(base.specs)
        specs: list[ParamSpec] = list(base.specs)
        self._dev: dict[str, tuple[str, int]] = {}
        self._dev_idx: dict[tuple[str, int], int] = {}
        for q in self.nuisance:
            sp = base.spec(q)
            for g in self.groups:
                name = f"{q}@flight{g}"
                self._dev[name] = (q, g)
                self._dev_idx[(q, g)] = len(specs)
                specs.append(ParamSpec(name, sp.unit, 0.0, sp.lower - sp.neutral, sp.upper - sp.neutral, sp.scale,
                                       f"{q} of file {self.files.get(g) or g} minus the shared value (nuisance)"))
        self.specs = specs
        self.effects = base.effects
        self.nominal_free = [n for n in base.nominal_free if n not in self.nuisance]
        self._base_idx = {q: int(base.index([q])[0]) for q in self.nuisance}
        # fast path: the base model takes the nuisance per sample (one prediction for all files)
        self._fast = set(self.nuisance) <= set(getattr(base, "per_sample_params", ()))

    def __getattr__(self, name: str) -> Any:  # model-specific attributes (v_ref, thrust_map, ...) of the base
        if name == "base":
            raise AttributeError(name)
        return getattr(self.base, name)

    @property
    def dev_names(self) -> list[str]:
        return list(self._dev)

    def devs_of(self, g: int) -> list[str]:
        """Nuisance parameter names of file ``g``."""
        return [n for n, (_, gg) in self._dev.items() if gg == g]

    def extend(self, theta_base: np.ndarray) -> np.ndarray:
        """A base-layout vector with all deviations zero."""
        th = np.zeros(len(self.specs))
        th[: self.n_base] = np.asarray(theta_base, dtype=float)[: self.n_base]
        return th

    def theta_of(self, theta: np.ndarray, g: int) -> np.ndarray:
        """The base-layout vector of file ``g`` (shared + its deviations)."""
        th = np.array(theta[: self.n_base], dtype=float)
        for q, i in self._base_idx.items():
            j = self._dev_idx.get((q, g))
            if j is not None:
                th[i] += theta[j]
        return th

    def centred_base(self, theta: np.ndarray) -> np.ndarray:
        """Base-layout vector with each nuisance parameter at shared + mean deviation over the files."""
        th = np.array(theta[: self.n_base], dtype=float)
        for q, i in self._base_idx.items():
            d = [theta[self._dev_idx[(q, g)]] for g in self.groups]
            if d:
                th[i] += float(np.mean(d))
        return th

    def candidates(self, data: ModelData, exclude: Sequence[str] = ()) -> list[Effect]:
        return [e for e in self.base.candidates(data, exclude) if not nuisance_conflict(self.base, e, self.nuisance)]

    def describe(self) -> dict[str, Any]:
        d = dict(self.base.describe())
        d["nuisance_per_file"] = list(self.nuisance)
        return d

    def vehicle_params(self, theta: np.ndarray, **kw: Any) -> Any:
        """The base model's vehicle parameters of the typical flight (:meth:`centred_base`)."""
        return self.base.vehicle_params(self.centred_base(theta), **kw)  # type: ignore[attr-defined]

    def _per_sample(self, theta: np.ndarray, data: ModelData) -> dict[str, np.ndarray]:
        """{q: (N,) shared + the sample's file deviation} for the fast path."""
        out = {}
        for q, i in self._base_idx.items():
            v = np.full(data.n, float(theta[i]))
            for g in self.groups:
                v[data.groups == g] += theta[self._dev_idx[(q, g)]]
            out[q] = v
        return out

    def predict(self, theta: np.ndarray, data: ModelData) -> np.ndarray:
        if self._fast:
            return self.base.predict(np.asarray(theta[: self.n_base]), data,  # type: ignore[call-arg]
                                     per_sample=self._per_sample(theta, data))
        parts = group_parts(data)
        out = np.zeros((data.n, len(self.channels)))
        covered = np.zeros(data.n, dtype=bool)
        for g, idx, sub, _ in parts:
            out[idx] = self.base.predict(self.theta_of(theta, g), sub)
            covered[idx] = True
        if not covered.all():  # samples outside every segment: shared values
            out[~covered] = self.base.predict(np.asarray(theta[: self.n_base]), data)[~covered]
        return out

    def jacobian(self, theta: np.ndarray, data: ModelData, names: Sequence[str]) -> np.ndarray:
        names = list(names)
        out = np.zeros((data.n, len(self.channels), len(names)))
        if self._fast:  # forward differences of the shared parameters; a deviation's column is its files' rows
            ub = list(dict.fromkeys(self._dev[n][0] if n in self._dev else n for n in names))
            tb = np.array(theta[: self.n_base], dtype=float)
            ps = self._per_sample(theta, data)
            y0 = self.base.predict(tb, data, per_sample=ps)  # type: ignore[call-arg]
            colsd: dict[str, np.ndarray] = {}
            for b in ub:
                i = self._base_idx.get(b, None)
                sp = self.base.spec(b)
                v = tb[int(self.base.index([b])[0])]
                h = 1e-6 * max(abs(v), sp.scale) if sp.scale > 0 else 1e-7
                if v + h > sp.upper:
                    h = -h
                th, ps_h = tb.copy(), ps
                if i is not None:
                    ps_h = dict(ps)
                    ps_h[b] = ps[b] + h
                else:
                    th[int(self.base.index([b])[0])] += h
                colsd[b] = (self.base.predict(th, data, per_sample=ps_h) - y0) / h  # type: ignore[call-arg]
            Jb = data.filt(np.stack([colsd[b] for b in ub], axis=-1)) if ub else out
            for j, n in enumerate(names):
                if n in self._dev:
                    q, g = self._dev[n]
                    rows = data.groups == g
                    out[rows, :, j] = Jb[rows, :, ub.index(q)]
                else:
                    out[:, :, j] = Jb[:, :, ub.index(n)]
            return out
        for g, idx, sub, _ in group_parts(data):
            cols: list[int] = []
            bnames: list[str] = []
            for j, n in enumerate(names):
                if n in self._dev:
                    q, gg = self._dev[n]
                    if gg != g:
                        continue
                    n = q
                cols.append(j)
                bnames.append(n)
            if not cols:
                continue
            ub = list(dict.fromkeys(bnames))
            J = self.base.jacobian(self.theta_of(theta, g), sub, ub)
            for j, b in zip(cols, bnames):
                out[idx, :, j] = J[:, :, ub.index(b)]
        return out

    def fit_heldout(self, theta: np.ndarray, data: ModelData, heldout: np.ndarray, free: Sequence[str],
                    sigma: np.ndarray, max_nfev: int) -> np.ndarray:
        """``theta`` with the free nuisance of every file that has no training samples (none outside
        ``heldout`` in use) fitted on its held-out samples, everything else fixed (conditional prediction)."""
        th = np.array(theta, dtype=float)
        fr_set = set(free)
        for g, idx, sub, _ in group_parts(data):
            mine = [n for n in self.devs_of(g) if n in fr_set]
            if not mine or np.any(data.use[idx] & ~heldout[idx]) or not np.any(heldout[idx] & data.use[idx]):
                continue
            qs = [self._dev[n][0] for n in mine]
            tg = self.theta_of(th, g)
            r = fit(self.base, sub, tg, qs, sigma=sigma, mask=heldout[idx], max_nfev=max_nfev, uncertainty=False)
            for n, q in zip(mine, qs):
                th[self.index([n])[0]] += r.values[q] - tg[self._base_idx[q]]
        return th


def _n_files(model: GreyBoxModel, data: ModelData) -> int:
    if isinstance(model, GroupNuisanceModel):
        return max(len(model.groups), 1)
    return max(int(np.unique(data.groups[data.use]).size), 1)


def spread_test(change: float, spread_entry: dict[str, float] | None, n_files: int) -> dict[str, Any] | None:
    """Flight-to-flight test of one parameter change (from the calibration) estimated from ``n_files`` files
    against a baseline spread entry {std, mean, n} (the same change fitted on each of n baseline files):
    {change, shift, se, z, n_flights, n_baseline, baseline_std, baseline_mean, p_value, confidence} with
    shift = change - mean (what the baseline flights themselves show is no finding), se = std sqrt(1/n_files
    + 1/n), z = |shift| / se and the two-sided Student-t (n - 1 dof) p-value of z (normal when n < 2)."""
    if not spread_entry:
        return None
    from scipy import stats

    sd = max(float(spread_entry["std"]), 1e-300)
    mu = float(spread_entry.get("mean", 0.0) or 0.0)
    nb = int(spread_entry.get("n", 0) or 0)
    se = sd * math.sqrt(1.0 / max(n_files, 1) + (1.0 / nb if nb > 0 else 0.0))
    shift = float(change) - mu
    z = abs(shift) / se
    pv = float(2.0 * (stats.t.sf(z, nb - 1) if nb >= 2 else stats.norm.sf(z)))
    return {"change": float(change), "shift": shift, "se": se, "z": z, "n_flights": int(n_files), "n_baseline": nb,
            "baseline_std": sd, "baseline_mean": mu, "p_value": pv, "confidence": 1.0 - pv}

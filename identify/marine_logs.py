"""Marine logs (13-state NED/FRD + controls) in the project schema and their ModelData for the marine model."""

from __future__ import annotations

from typing import Any

import numpy as np

from sixdof.identify.marine_model import MarineModel
from sixdof.identify.model_data import ModelData, UnusableDataError, concat_data, guard_mask, runs

__all__ = ["marine_data", "MARINE_STATE_COLUMNS", "marine_control_columns", "marine_log", "marine_log_data"]


def marine_data(X: np.ndarray, U: np.ndarray, dt: float, vehicle: str, *, fc: float = 2.0,
                source: str | None = None, guard: float = 1.0) -> ModelData:
    """:class:`ModelData` of :class:`MarineModel` from measured 13-states ``X`` (N, 13; NED/FRD) and controls
    ``U`` (N, m) at step ``dt`` [s]: measured channels nu_dot by central differences (filtered at ``fc``)."""
    from sixdof.dynamics.backend import check_array

    X = np.asarray(check_array("X", X), dtype=float)
    U = np.asarray(check_array("U", U), dtype=float)
    n = X.shape[0]
    if X.ndim != 2 or X.shape[1] != 13:
        raise ValueError(f"X must be (N, 13), got {X.shape}")
    if U.shape[0] != n:
        raise ValueError(f"U has {U.shape[0]} samples, X has {n}")
    nu_dot = np.gradient(X[:, 7:13], dt, axis=0)
    t = np.arange(n) * dt
    regs = {f"u{i + 1}": U[:, i] for i in range(U.shape[1])}
    for j, nm in enumerate(("u", "v", "w", "p", "q", "r")):
        regs[f"nu_{nm}"] = X[:, 7 + j]
    model = MarineModel
    units = dict(model.units)
    return ModelData(nu_dot, {"x": X, "u": U, "t_rel": t}, [(0, n)], 1.0 / dt, fc, model.channels, units, t, regs,
                     [{"file": source, "t0": 0.0, "t1": float(t[-1]), "duration_s": float(n * dt)}],
                     meta={"model": vehicle, "source": source, "warnings": []},
                     use=guard_mask(n, [(0, n)], int(round(guard / dt))))


#: columns of a marine log in the project schema (:mod:`sixdof.identify.csvlog`): 13-state, NED / FRD
MARINE_STATE_COLUMNS: tuple[tuple[str, str], ...] = (
    ("x", "m"), ("y", "m"), ("z", "m"), ("qw", "1"), ("qx", "1"), ("qy", "1"), ("qz", "1"),
    ("u", "m/s"), ("v", "m/s"), ("w", "m/s"), ("p", "rad/s"), ("q", "rad/s"), ("r", "rad/s"))


def marine_control_columns(vehicle: str) -> tuple[tuple[str, str], ...]:
    """Control columns (name, SI unit) of a marine log: ROV thrust1..thrust8 [N] (BlueROV2 Heavy thruster
    order), AUV rudder [rad], stern [rad], propeller [rpm] (REMUS 100; any convertible unit is accepted)."""
    if vehicle == "rov":
        return tuple((f"thrust{i}", "N") for i in range(1, 9))
    if vehicle == "auv":
        return (("rudder", "rad"), ("stern", "rad"), ("propeller", "rpm"))
    raise ValueError(f"vehicle must be 'auv' or 'rov', got {vehicle!r}")


def marine_log(X: np.ndarray, U: np.ndarray, dt: float, vehicle: str, *, source: str | None = None,
               t0: float = 0.0) -> Any:
    """A :class:`~sixdof.identify.logs.FlightLog` of measured 13-states ``X`` (N, 13) and controls ``U``
    (N, m) sampled every ``dt`` [s], in the marine log schema (write it with
    :func:`sixdof.identify.csvlog.write_csv_log`; read it back with :func:`marine_log_data`)."""
    from sixdof.identify.logs import FlightLog, Signal

    X = np.asarray(X, dtype=float)
    U = np.asarray(U, dtype=float)
    cols = marine_control_columns(vehicle)
    if X.ndim != 2 or X.shape[1] != 13 or U.shape != (X.shape[0], len(cols)):
        raise ValueError(f"X must be (N, 13) and U (N, {len(cols)}) for the {vehicle}, got {X.shape} and {U.shape}")
    t = t0 + np.arange(X.shape[0]) * float(dt)
    log = FlightLog(source=source or f"{vehicle}:arrays", vehicle=vehicle)
    for j, (n, u) in enumerate(MARINE_STATE_COLUMNS):
        log.add(Signal(n, t, X[:, j], u))
    for j, (n, u) in enumerate(cols):
        log.add(Signal(n, t, U[:, j], u))
    log.metadata.update({"kind": "marine", "vehicle": vehicle})
    return log


def marine_log_data(log: Any, vehicle: str, *, rate: float | None = None, fc: float = 2.0,
                    guard: float = 1.0, frozen_s: float = 1.0, min_duration: float = 5.0,
                    max_bad_fraction: float = 0.5) -> ModelData:
    """:class:`ModelData` of :class:`MarineModel` from a marine log (:func:`marine_log` schema, e.g. a CSV in
    the project schema): states resampled linearly and controls held (zero-order) onto a uniform grid at
    ``rate`` [Hz] (default: the log's own rate), units converted to SI. Raises :class:`UnusableDataError`
    naming every missing column, or fewer than 50 samples.

    Bad data are cut (the pieces become segments; ``meta["bad_data"]`` and a warning say how much and why):
    time gaps of the log (grid points inside a gap wider than 5x the median sample interval of a signal), non-finite
    states or controls (a DVL dropout logged as NaN), and a frozen DVL: body velocity (u, v, w) repeated
    exactly for longer than ``frozen_s`` [s]. Pieces shorter than ``min_duration`` [s] (and 50 samples) are
    dropped; the log is unusable (one-line reason) when nothing is left or more than ``max_bad_fraction``
    of it is bad."""
    from sixdof.identify.logs import MissingSignalsError
    from sixdof.identify.prepare import prepare

    src = getattr(log, "source", None)
    states = [n for n, _ in MARINE_STATE_COLUMNS]
    ctrls = marine_control_columns(vehicle)
    names = states + [n for n, _ in ctrls]
    try:
        ds = prepare(log, names, rate=rate, methods={n: ("zoh" if n not in states else "linear") for n in names},
                     to_units={n: u for n, u in list(MARINE_STATE_COLUMNS) + list(ctrls)}, min_duration=0.0)
    except MissingSignalsError as exc:
        raise UnusableDataError(src, f"unusable for the {vehicle} model: missing {', '.join(exc.missing)}") from None
    if ds.t.shape[0] < 50:
        raise UnusableDataError(src, f"only {ds.t.shape[0]} samples (need >= 50)")
    X = np.stack([ds[n] for n in states], axis=1)
    U = np.stack([ds[n] for n, _ in ctrls], axis=1)  # in the units of marine_control_columns (AUV shaft: rpm)
    dt = float(ds.t[1] - ds.t[0])
    qn = np.linalg.norm(X[:, 3:7], axis=1)
    fin = np.all(np.isfinite(X), axis=1) & np.all(np.isfinite(U), axis=1)
    if np.any(fin & (qn < 0.5)):
        raise UnusableDataError(src, "attitude quaternion (qw, qx, qy, qz) is not a unit quaternion")
    # bad data, cut: time gaps of the log (grid points between samples further apart than the gap limit),
    # non-finite samples (DVL dropouts logged as NaN), and DVL velocity frozen (u, v, w repeated exactly) for
    # longer than frozen_s
    gap = ~np.asarray(ds.valid, dtype=bool)
    nan = ~fin
    uvw = X[:, 7:10]
    same = np.concatenate([[False], np.all(uvw[1:] == uvw[:-1], axis=1)])
    frozen = np.zeros(ds.t.shape, dtype=bool)
    k_frozen = max(int(round(frozen_s / dt)), 2)
    for a, b in runs(same):
        if b - a >= k_frozen:
            frozen[a - 1:b] = True
    good = ~(gap | nan | frozen)
    cuts = {"time gaps": float(gap.sum() * dt), "non-finite (NaN) state or control": float(nan.sum() * dt),
            f"DVL velocity frozen > {frozen_s:g} s": float(frozen.sum() * dt)}
    reasons = [f"{k} {v:.1f} s" for k, v in cuts.items() if v > 0]
    k_min = max(int(round(min_duration / dt)), 50)
    keep = [(a, b) for a, b in runs(good) if b - a >= k_min]
    if not keep:
        raise UnusableDataError(src, "no usable stretch of >= " f"{max(min_duration, 50 * dt):g} s after cutting bad "
                                     "data (" + ", ".join(reasons or ["none"]) + ")")
    bad_s = float((~good).sum() * dt)
    if bad_s > 0 and bad_s > max_bad_fraction * ds.t.shape[0] * dt:
        raise UnusableDataError(src, f"{100 * bad_s / (ds.t.shape[0] * dt):.0f} % of the log is bad data ("
                                     + ", ".join(reasons) + f"; more than {100 * max_bad_fraction:.0f} %)")
    parts = []
    for a, b in keep:
        Xs = X[a:b].copy()
        Xs[:, 3:7] /= qn[a:b, None]
        p = marine_data(Xs, U[a:b], dt, vehicle, fc=fc, source=src, guard=guard)
        t0 = float(ds.t[a] - ds.t[0])
        p.t = p.t + t0
        p.inputs["t_rel"] = p.inputs["t_rel"] + t0
        p.sources = [{**p.sources[0], "t0": float(ds.t[a]), "t1": float(ds.t[b - 1])}]
        parts.append(p)
    md = concat_data(parts)
    md.groups = np.zeros(md.n, dtype=int)  # one file: the cut pieces stay one cross-validation group
    md.meta = dict(parts[0].meta)
    md.meta["prepare"] = ds.report
    md.meta["warnings"] = list(getattr(log, "warnings", []))
    md.meta["bad_data"] = {"cut_s": cuts, "segments": [(float(ds.t[a]), float(ds.t[b - 1])) for a, b in keep]}
    if reasons:
        md.meta["warnings"].append("bad data cut: " + ", ".join(reasons))
    return md



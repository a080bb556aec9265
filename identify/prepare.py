"""Data preparation for calibration: alignment/resampling onto a common grid and selection of usable segments.

* :func:`resample` puts signals logged at different rates onto one uniform grid (linear interpolation, or
  zero-order hold for commands/status), refusing to extrapolate beyond any signal's span, and marks grid
  points that fall in a gap of a linearly interpolated signal as invalid.
* :class:`Predicate` objects (``threshold``, ``flag``, ``airborne``, combined with ``&``, ``|``, ``~``) map a
  :class:`Dataset` to a boolean mask; :func:`select_segments` keeps the maximal runs of True that last at
  least ``min_duration`` (after trimming ``trim`` seconds off each end).
* :func:`prepare` does both and returns a :class:`Dataset` whose ``report`` says what was done (native rates,
  grid, methods, gaps, segments kept/dropped and why, unit conversions, the log's warnings).

Segment convention: a run of True samples ``i0..i1`` gives the interval ``(t[i0], t[i1])``, duration
``t[i1] - t[i0]``; a single sample has duration 0.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Union

import numpy as np

from sixdof.identify.logs import FlightLog, MissingSignalsError, Signal, convert_units

__all__ = [
    "Dataset",
    "Predicate",
    "resample",
    "uniform_grid",
    "find_intervals",
    "select_segments",
    "prepare",
    "threshold",
    "flag",
    "all_of",
    "any_of",
    "airborne",
    "crazyflie_airborne",
    "px4_airborne",
]

Interval = tuple[float, float]


# ------------------------------------------------------------------------------------------- dataset
@dataclass(eq=False)
class Dataset:
    """Signals on a common time base ``t`` [s] (uniform grid), with usable ``segments`` [(t0, t1)].

    ``channels[name]`` has the grid length as first axis; ``valid`` is False at grid points inside a gap of a
    linearly interpolated signal; ``report`` records how the dataset was made.
    """

    t: np.ndarray
    channels: dict[str, np.ndarray]
    units: dict[str, str]
    segments: list[Interval] = field(default_factory=list)
    report: dict[str, Any] = field(default_factory=dict)
    valid: np.ndarray = None  # type: ignore[assignment]  # (N,) bool; None -> all True, set in __post_init__
    source: str | None = None
    vehicle: str | None = None

    def __post_init__(self) -> None:
        self.t = np.asarray(self.t, dtype=float)
        if self.valid is None:
            self.valid = np.ones(self.t.shape, dtype=bool)
        for k, v in self.channels.items():
            if np.shape(v)[0] != self.t.shape[0]:
                raise ValueError(f"channel {k!r} has {np.shape(v)[0]} samples, grid has {self.t.shape[0]}")

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.channels[name]
        except KeyError:
            raise MissingSignalsError(self.source, [name], self.channels) from None

    def __contains__(self, name: object) -> bool:
        return name in self.channels

    def names(self) -> list[str]:
        return list(self.channels)

    @property
    def dt(self) -> float:
        return float(self.t[1] - self.t[0]) if self.t.size > 1 else math.nan

    def segment_mask(self) -> np.ndarray:
        """Boolean mask over the grid: True inside any segment (ends included)."""
        m = np.zeros(self.t.shape, dtype=bool)
        for a, b in self.segments:
            m |= (self.t >= a) & (self.t <= b)
        return m

    def segment_slices(self) -> list[slice]:
        """Index slices of the grid, one per segment (ends included)."""
        out = []
        for a, b in self.segments:
            i0 = int(np.searchsorted(self.t, a, side="left"))
            i1 = int(np.searchsorted(self.t, b, side="right"))
            out.append(slice(i0, i1))
        return out

    def iter_segments(self) -> Iterator[Dataset]:
        """One sub-Dataset per segment (its own ``segments`` is the whole sub-span)."""
        for (a, b), sl in zip(self.segments, self.segment_slices()):
            yield Dataset(self.t[sl], {k: v[sl] for k, v in self.channels.items()}, dict(self.units),
                          [(a, b)], {"parent": self.source, "segment": (a, b)}, self.valid[sl],
                          self.source, self.vehicle)

    def with_segments(self, segments: Sequence[Interval], report_update: Mapping[str, Any] | None = None) -> Dataset:
        rep = dict(self.report)
        if report_update:
            rep.update(report_update)
        return replace(self, segments=list(segments), report=rep)


# ---------------------------------------------------------------------------------------- resampling
def uniform_grid(t0: float, t1: float, rate: float) -> np.ndarray:
    """t0, t0 + 1/rate, ... up to t1 (inclusive within 1e-9 of a step)."""
    if not (rate > 0 and math.isfinite(rate)):
        raise ValueError(f"rate must be positive and finite, got {rate!r}")
    if not t1 >= t0:
        raise ValueError(f"empty span: t1={t1!r} < t0={t0!r}")
    n = int(math.floor((t1 - t0) * rate + 1e-9)) + 1
    return t0 + np.arange(n) / rate


def _zoh(ts: np.ndarray, vs: np.ndarray, grid: np.ndarray) -> np.ndarray:
    # a grid point within rounding (1e-6 of the median interval) of a sample time takes that sample, so a
    # grid that equals the sample times (e.g. after a CSV round trip) reproduces the samples exactly
    tol = 1e-6 * float(np.median(np.diff(ts))) if ts.size > 1 else 0.0
    idx = np.searchsorted(ts, grid + tol, side="right") - 1
    return vs[np.clip(idx, 0, ts.size - 1)]


def _linear(ts: np.ndarray, vs: np.ndarray, grid: np.ndarray) -> np.ndarray:
    if vs.ndim == 1:
        return np.interp(grid, ts, vs)
    flat = vs.reshape(vs.shape[0], -1)
    out = np.stack([np.interp(grid, ts, flat[:, j]) for j in range(flat.shape[1])], axis=1)
    return out.reshape((grid.shape[0],) + vs.shape[1:])


def _signals(source: FlightLog | Mapping[str, Signal], names: Sequence[str]) -> dict[str, Signal]:
    if isinstance(source, FlightLog):
        source.require(names, use="resampling")
        return {n: source.signals[n] for n in names}
    miss = [n for n in names if n not in source]
    if miss:
        raise MissingSignalsError(None, miss, source, use="resampling")
    return {n: source[n] for n in names}


def resample(
    source: FlightLog | Mapping[str, Signal],
    names: Sequence[str] | None = None,
    *,
    rate: float | None = None,
    grid: np.ndarray | None = None,
    methods: str | Mapping[str, str] | None = None,
    t_start: float | None = None,
    t_end: float | None = None,
    max_gap: float | Mapping[str, float] | None = None,
    gap_factor: float = 5.0,
) -> Dataset:
    """Resample signals onto a common grid.

    ``names``: signals to take (default: all of the log). The grid is ``grid`` if given, else uniform at
    ``rate`` [Hz] (default: the highest native rate among the signals) over the intersection of the signals'
    spans, optionally narrowed by ``t_start``/``t_end``. A grid point outside a signal's span raises
    ValueError (no extrapolation). ``methods``: "linear" (default) or "zoh" (zero-order hold: the last
    sample at or before the grid time, for commands and discrete states), one for all or per name.
    Gaps: a linearly interpolated signal whose samples are further apart than ``max_gap`` [s] (default
    ``gap_factor`` x its median interval) makes the grid points strictly inside that gap invalid
    (``Dataset.valid``); zoh signals are not gap-checked unless ``max_gap`` names them.
    """
    if isinstance(source, FlightLog):
        names = list(names) if names is not None else source.names()
    else:
        names = list(names) if names is not None else list(source)
    if not names:
        raise ValueError("resample: no signals given")
    sigs = _signals(source, names)
    for n, s in sigs.items():
        if len(s) < 2:
            raise ValueError(f"resample: signal {n!r} has {len(s)} sample(s); need at least 2")
    meth: dict[str, str] = {}
    for n in names:
        m = methods if isinstance(methods, str) else (methods or {}).get(n, "linear")
        if m not in ("linear", "zoh"):
            raise ValueError(f"resample: method for {n!r} must be 'linear' or 'zoh', got {m!r}")
        meth[n] = m
    if isinstance(methods, Mapping):
        unknown = [n for n in methods if n not in sigs]
        if unknown:
            raise ValueError(f"resample: methods given for signals not resampled: {unknown}")
    native = {n: float(s.rate) for n, s in sigs.items()}
    lo = max(s.t[0] for s in sigs.values())
    hi = min(s.t[-1] for s in sigs.values())
    if grid is None:
        a = lo if t_start is None else float(t_start)
        b = hi if t_end is None else float(t_end)
        r = float(rate) if rate is not None else max(native.values())
        if a < lo - 1e-12 or b > hi + 1e-12:
            raise ValueError(f"resample: requested span [{a}, {b}] exceeds the common span [{lo}, {hi}] of the "
                             "signals; refusing to extrapolate")
        if b < a:
            raise ValueError(f"resample: the signals share no common time span (latest start {lo}, earliest "
                             f"end {hi})")
        g = uniform_grid(a, b, r)
    else:
        g = np.asarray(grid, dtype=float)
        if g.ndim != 1 or g.size == 0 or not np.all(np.isfinite(g)) or (g.size > 1 and not np.all(np.diff(g) > 0)):
            raise ValueError("resample: grid must be a non-empty, finite, strictly increasing 1-D array")
        r = float((g.size - 1) / (g[-1] - g[0])) if g.size > 1 else math.nan
    tol = 1e-9 * max(1.0, abs(g[-1]))
    for n, s in sigs.items():
        if g[0] < s.t[0] - tol or g[-1] > s.t[-1] + tol:
            raise ValueError(f"resample: grid [{g[0]}, {g[-1]}] extends beyond the samples of {n!r} "
                             f"[{s.t[0]}, {s.t[-1]}]; refusing to extrapolate")

    channels: dict[str, np.ndarray] = {}
    valid = np.ones(g.shape, dtype=bool)
    gaps: dict[str, list[Interval]] = {}
    for n, s in sigs.items():
        channels[n] = _linear(s.t, s.values, g) if meth[n] == "linear" else _zoh(s.t, s.values, g)
        if isinstance(max_gap, Mapping) and n in max_gap:
            mg = max_gap[n]
        elif meth[n] != "linear":
            mg = None
        elif isinstance(max_gap, (int, float)):
            mg = float(max_gap)
        else:
            mg = gap_factor * float(np.median(np.diff(s.t)))
        if mg is not None:
            d = np.diff(s.t)
            big = np.flatnonzero(d > mg)
            if big.size:
                gaps[n] = [(float(s.t[i]), float(s.t[i + 1])) for i in big]
                for a, b in gaps[n]:
                    valid &= ~((g > a) & (g < b))
    report = {
        "source": getattr(source, "source", None),
        "native_rates_hz": native,
        "grid": {"rate_hz": r, "t0": float(g[0]), "t1": float(g[-1]), "n": int(g.size),
                 "common_span": (float(lo), float(hi))},
        "resampling": meth,
        "gaps": gaps,
        "invalid_grid_points": int((~valid).sum()),
        "notes": [f"{n}: downsampled from {native[n]:.1f} Hz to {r:.1f} Hz by {meth[n]} interpolation without "
                  "anti-alias filtering" for n in names if math.isfinite(r) and native[n] > 2.0 * r],
    }
    units = {n: s.unit for n, s in sigs.items()}
    vehicle = source.vehicle if isinstance(source, FlightLog) else None
    return Dataset(g, channels, units, [(float(g[0]), float(g[-1]))], report, valid,
                   getattr(source, "source", None), vehicle)


# ----------------------------------------------------------------------------------------- predicates
MaskFn = Callable[[Dataset], np.ndarray]


class Predicate:
    """A named mask function Dataset -> bool[N]; combine with ``&``, ``|``, ``~``."""

    def __init__(self, fn: MaskFn, description: str, needs: Iterable[str] = ()):
        self.fn = fn
        self.description = description
        self.needs = tuple(needs)

    def __call__(self, ds: Dataset) -> np.ndarray:
        return np.asarray(self.fn(ds), dtype=bool)

    def __and__(self, other: PredicateLike) -> Predicate:
        return all_of(self, other)

    def __or__(self, other: PredicateLike) -> Predicate:
        return any_of(self, other)

    def __invert__(self) -> Predicate:
        return Predicate(lambda ds: ~self(ds), f"not ({self.description})", self.needs)

    def __repr__(self) -> str:
        return f"Predicate({self.description})"


PredicateLike = Union[Predicate, MaskFn]


def _as_pred(p: PredicateLike) -> Predicate:
    if isinstance(p, Predicate):
        return p
    if callable(p):
        return Predicate(p, getattr(p, "__name__", "custom predicate"))
    raise TypeError(f"predicate must be callable, got {type(p).__name__}")


def all_of(*preds: PredicateLike) -> Predicate:
    ps = [_as_pred(p) for p in preds]
    def fn(ds: Dataset) -> np.ndarray:
        m = np.ones(ds.t.shape, dtype=bool)
        for p in ps:
            m &= p(ds)
        return m
    return Predicate(fn, " and ".join(f"({p.description})" for p in ps), [n for p in ps for n in p.needs])


def any_of(*preds: PredicateLike) -> Predicate:
    ps = [_as_pred(p) for p in preds]
    def fn(ds: Dataset) -> np.ndarray:
        m = np.zeros(ds.t.shape, dtype=bool)
        for p in ps:
            m |= p(ds)
        return m
    return Predicate(fn, " or ".join(f"({p.description})" for p in ps), [n for p in ps for n in p.needs])


def threshold(name: str, above: float | None = None, below: float | None = None, *, scale: float = 1.0,
              optional: bool = False) -> Predicate:
    """``scale * ds[name]`` > ``above`` and/or < ``below`` (``scale=-1`` turns NED z into altitude).
    ``optional``: if the channel is absent the predicate is all True (and says so in its description)."""
    if above is None and below is None:
        raise ValueError("threshold: give above and/or below")
    parts = []
    lab = name if scale == 1.0 else f"{scale:g}*{name}"
    if above is not None:
        parts.append(f"{lab} > {above:g}")
    if below is not None:
        parts.append(f"{lab} < {below:g}")
    desc = " and ".join(parts)

    def fn(ds: Dataset) -> np.ndarray:
        if name not in ds.channels:
            if optional:
                return np.ones(ds.t.shape, dtype=bool)
            raise MissingSignalsError(ds.source, [name], ds.channels, use=f"predicate {desc!r}")
        v = scale * np.asarray(ds.channels[name], dtype=float)
        m = np.ones(v.shape, dtype=bool)
        if above is not None:
            m &= v > above
        if below is not None:
            m &= v < below
        return m
    return Predicate(fn, desc + (" (if logged)" if optional else ""), [name])


def flag(name: str, *, value: float | None = None, invert: bool = False, optional: bool = False) -> Predicate:
    """True where ``ds[name]`` is nonzero (> 0.5), or equals ``value`` if given; ``invert`` negates that.
    ``optional``: if the channel is absent the predicate is all True (and says so in its description)."""
    desc = f"{name} == {value:g}" if value is not None else f"{name} set"
    if invert:
        desc = f"not {desc}"

    def fn(ds: Dataset) -> np.ndarray:
        if name not in ds.channels:
            if optional:
                return np.ones(ds.t.shape, dtype=bool)
            raise MissingSignalsError(ds.source, [name], ds.channels, use=f"predicate {desc!r}")
        v = np.asarray(ds.channels[name], dtype=float)
        m = (v == value) if value is not None else (v > 0.5)
        return ~m if invert else m
    return Predicate(fn, desc + (" (if logged)" if optional else ""), [name])


def airborne(z: str, z_min: float, motors: Sequence[str], idle: float, *, z_scale: float = 1.0) -> Predicate:
    """Airborne: ``z_scale * ds[z] > z_min`` and every motor command in ``motors`` above ``idle``."""
    return all_of(threshold(z, above=z_min, scale=z_scale), *[threshold(m, above=idle) for m in motors])


def crazyflie_airborne(z_min: float = 0.1, idle: float = 0.1, *, normalized: bool = True) -> Predicate:
    """CrazyPAD motor logs: stateEstimate.z [m, up] > ``z_min`` and motor.mN_norm > ``idle`` (fraction of
    full scale; with ``normalized=False`` raw motor.mN is compared with ``idle`` in counts)."""
    motors = [f"motor.m{i}_norm" if normalized else f"motor.m{i}" for i in range(1, 5)]
    return airborne("stateEstimate.z", z_min, motors, idle)


def px4_airborne(z_min: float = 0.3, idle: float = 0.05, *, n_motors: int = 4) -> Predicate:
    """PX4: altitude -vehicle_local_position.z [NED] > ``z_min``, actuator_motors.control[i] > ``idle``,
    armed, not landed (if logged), estimator position valid (xy_valid and z_valid, if logged)."""
    return all_of(
        airborne("vehicle_local_position.z", z_min, [f"actuator_motors.control[{i}]" for i in range(n_motors)],
                 idle, z_scale=-1.0),
        flag("vehicle_status.armed"),
        flag("vehicle_land_detected.landed", invert=True, optional=True),
        flag("vehicle_local_position.xy_valid", optional=True),
        flag("vehicle_local_position.z_valid", optional=True),
    )


# ------------------------------------------------------------------------------------------- segments
def find_intervals(
    t: np.ndarray, mask: np.ndarray, *, min_duration: float = 0.0, trim: float = 0.0
) -> tuple[list[Interval], list[dict[str, Any]]]:
    """Maximal runs of True in ``mask`` over times ``t`` -> (kept intervals, dropped [{interval, reason}]).

    A run i0..i1 gives (t[i0], t[i1]); ``trim`` [s] is cut off both ends first (edge transients), then runs
    shorter than ``min_duration`` [s] are dropped.
    """
    t = np.asarray(t, dtype=float)
    mask = np.asarray(mask, dtype=bool)
    if t.shape != mask.shape or t.ndim != 1:
        raise ValueError(f"find_intervals: t {t.shape} and mask {mask.shape} must be equal 1-D shapes")
    if min_duration < 0 or trim < 0:
        raise ValueError("find_intervals: min_duration and trim must be >= 0")
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    kept: list[Interval] = []
    dropped: list[dict[str, Any]] = []
    for i0, i1 in zip(starts, ends):
        a, b = float(t[i0]), float(t[i1])
        if trim > 0:
            j0 = int(np.searchsorted(t, a + trim - 1e-12, side="left"))
            j1 = int(np.searchsorted(t, b - trim + 1e-12, side="right")) - 1
            if j1 < j0:
                dropped.append({"interval": (a, b), "reason": f"nothing left after trimming {trim:g} s per end"})
                continue
            a2, b2 = float(t[j0]), float(t[j1])
        else:
            a2, b2 = a, b
        if b2 - a2 < min_duration - 1e-12:
            dropped.append({"interval": (a, b),
                            "reason": f"shorter than min_duration ({b2 - a2:.3f} s < {min_duration:g} s)"})
            continue
        kept.append((a2, b2))
    return kept, dropped


def select_segments(
    ds: Dataset,
    predicate: PredicateLike,
    *,
    min_duration: float = 0.0,
    trim: float = 0.0,
    respect_valid: bool = True,
) -> Dataset:
    """A copy of ``ds`` whose ``segments`` are the runs where ``predicate(ds)`` holds (and the grid is valid,
    unless ``respect_valid=False``), at least ``min_duration`` s long after trimming ``trim`` s per end.
    ``report["segments"]`` lists kept and dropped intervals with reasons."""
    pred = _as_pred(predicate)
    mask = pred(ds)
    if mask.shape != ds.t.shape:
        raise ValueError(f"predicate {pred.description!r} returned shape {mask.shape}, grid is {ds.t.shape}")
    base = mask.copy()
    if respect_valid and ds.valid is not None:
        mask = mask & ds.valid
    kept, dropped = find_intervals(ds.t, mask, min_duration=min_duration, trim=trim)
    n_gap = int((base & ~ds.valid).sum()) if ds.valid is not None else 0
    seg_report = {
        "predicate": pred.description,
        "min_duration_s": min_duration,
        "trim_s": trim,
        "kept": kept,
        "dropped": dropped,
        "true_fraction": float(base.mean()) if base.size else 0.0,
        "grid_points_excluded_for_gaps": n_gap,
        "kept_duration_s": float(sum(b - a for a, b in kept)),
    }
    return ds.with_segments(kept, {"segments": seg_report})


# -------------------------------------------------------------------------------------------- prepare
def _is_discrete(v: np.ndarray, max_levels: int = 16) -> bool:
    """Integer-valued with at most ``max_levels`` distinct values (flags, arming/nav states)."""
    v = np.asarray(v, dtype=float)
    if v.size == 0 or not np.all(np.isfinite(v)) or not np.all(v == np.round(v)):
        return False
    return np.unique(v).size <= max_levels


def prepare(
    log: FlightLog,
    channels: Sequence[str],
    *,
    rate: float | None = None,
    methods: str | Mapping[str, str] | None = None,
    predicate: PredicateLike | None = None,
    predicate_channels: Sequence[str] = (),
    min_duration: float = 1.0,
    trim: float = 0.0,
    to_units: Mapping[str, str] | None = None,
    t_start: float | None = None,
    t_end: float | None = None,
) -> Dataset:
    """Resample ``channels`` (plus ``predicate_channels`` the predicate needs) of ``log`` onto one grid,
    convert units (``to_units`` name -> unit), and select segments with ``predicate`` (default: the whole
    common span). Channels the predicate reads are added automatically when the log has them.
    ``methods=None`` picks zero-order hold for discrete signals (integer-valued, <= 16 levels: flags,
    arming / nav states) and linear interpolation otherwise. Returns a :class:`Dataset` with a full
    ``report``."""
    needed = list(dict.fromkeys(list(channels) + list(predicate_channels)))
    pred = _as_pred(predicate) if predicate is not None else None
    if pred is not None:
        extra = [n for n in pred.needs if n in log.signals and n not in needed]
        needed += extra
    log.require(needed, use="prepare")
    if methods is None:  # auto: zero-order hold for discrete (flag / state) signals, linear otherwise
        methods = {n: ("zoh" if _is_discrete(log.signals[n].values) else "linear") for n in needed}
    ds = resample(log, needed, rate=rate, methods=methods, t_start=t_start, t_end=t_end)
    conversions = list(log.metadata.get("conversions", []))
    applied = []
    for name, unit in (to_units or {}).items():
        if name not in ds.channels:
            raise ValueError(f"prepare: to_units names {name!r}, which is not a prepared channel")
        old = ds.units[name]
        if old != unit:
            ds.channels[name] = convert_units(ds.channels[name], old, unit)
            ds.units[name] = unit
            applied.append(f"{name}: {old} -> {unit}")
    ds.report["unit_conversions"] = {"by_reader": conversions, "by_prepare": applied}
    ds.report["log_warnings"] = list(log.warnings)
    ds.report["log_rates_hz"] = dict(log.metadata.get("rates", {}))
    ds.report["format"] = log.metadata.get("format")
    if pred is not None:
        ds = select_segments(ds, pred, min_duration=min_duration, trim=trim)
    else:
        kept, dropped = find_intervals(ds.t, ds.valid, min_duration=min_duration, trim=trim)
        ds = ds.with_segments(kept, {"segments": {"predicate": "whole span (valid grid points)", "kept": kept,
                                                  "dropped": dropped, "min_duration_s": min_duration,
                                                  "trim_s": trim}})
    return ds

"""Data containers and parameter layout of the calibration loop: :class:`ParamSpec`, :class:`Effect`,
:class:`ModelData` (prepared measured channels + inputs + segments), the zero-phase low-pass and helpers.

Split from the former ``identify/effects.py``; the models themselves are in :mod:`.greybox`,
:mod:`.quad_model` and :mod:`.marine_model`, the log converters in :mod:`.quad_logs` / :mod:`.marine_logs`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

__all__ = ["UnusableDataError", "ParamSpec", "Effect", "ModelData", "concat_data", "guard_mask", "lowpass",
           "EQUIVALENT", "EFFECT_NAMES", "runs"]

G0 = 9.81  # m/s^2 (Crazyflie firmware GRAVITY, Fossen's marine value)

class UnusableDataError(ValueError):
    """A log cannot be used for a model (missing signals, no airborne segment, ...). ``reason`` is one line."""

    def __init__(self, source: str | None, reason: str):
        self.source = source or "<memory>"
        self.reason = reason
        super().__init__(f"{self.source}: {reason}")


# ----------------------------------------------------------------------------------------------- specs
@dataclass(frozen=True)
class ParamSpec:
    """One scalar parameter of the full vector: name, unit, neutral (nominal) value, bounds, typical scale.

    ``path`` is where the value lives in the vehicle's dynamics parameters (a dotted path of
    :func:`sixdof.dynamics.effects.get_path`, e.g. ``"mass"``, ``"effects.thrust_factor[2]"``); the vehicle
    parameter is ``offset + factor * value`` (unit conversions such as PX4's weight-normalised forces, or a
    sign between FRD and FLU). :func:`sixdof.identify.mapping.params_from_theta` is the one place that maps a
    fitted vector into vehicle parameters.
    """

    name: str
    unit: str
    neutral: float
    lower: float
    upper: float
    scale: float
    description: str = ""
    path: str = ""
    factor: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True)
class Effect:
    """A candidate physical effect: a set of parameters of the full vector and where it applies.

    ``key`` is unique within a model (``"rotor_thrust_loss@3"``); ``name`` is the library name
    (``"rotor_thrust_loss"``); ``location`` is e.g. ``{"rotor": 3}``, ``{"thruster": 5}``,
    ``{"offset_m": "fitted"}``; ``needs`` lists data inputs without which it is not a candidate.
    """

    key: str
    name: str
    params: tuple[str, ...]
    description: str
    location: dict = field(default_factory=dict)
    needs: tuple[str, ...] = ()
    prior: int = 0  # tie-break rank: among candidates within the loop's tie tolerance the lower rank wins


#: effects that the flights of these tests cannot tell apart reliably (same signature in hover: a constant
#: vertical force vs. a mass change, a constant roll/pitch torque vs. a CoM offset); the loop's tie-break
#: prefers the value (physical prior), the confusion study counts the pair as "equivalent"
EQUIVALENT = {"external_force": "mass_change", "external_torque@xy": "com_offset"}

#: library names by vehicle kind (the order is the report order of the confusion table)
EFFECT_NAMES = {
    "quad": ("battery_thrust", "rotor_thrust_loss", "com_offset", "mass_change", "linear_drag", "quadratic_drag",
             "motor_time_constant", "external_force", "external_torque", "ground_effect", "rotor_drag_moment"),
    "marine": ("ocean_current", "buoyancy_offset", "added_mass_mismatch", "linear_damping_mismatch",
               "quadratic_damping_mismatch", "actuator_dead_zone", "velocity_sensor_bias", "sensor_delay",
               "thruster_loss"),
}


# ------------------------------------------------------------------------------------------- filtering
def lowpass(x: np.ndarray, segments: Sequence[tuple[int, int]], fs: float, fc: float | None, order: int = 4) -> np.ndarray:
    """Zero-phase low-pass of ``x`` (first axis time), separately per segment.

    The gain is that of a forward-backward Butterworth filter of ``order``, |H(f)|^2 = 1 / (1 + (f/fc)^(2 order)),
    applied in the frequency domain after an odd (point-symmetric) extension of each segment by about
    3 / fc seconds (like ``scipy.signal.filtfilt``'s padding), which keeps the ends free of wrap-around.
    ``fc`` None or >= Nyquist returns ``x`` unchanged.
    """
    x = np.asarray(x, dtype=float)
    if fc is None or fc >= 0.5 * fs:
        return x
    out = np.array(x, copy=True)
    for i0, i1 in segments:
        n = i1 - i0
        if n < 8:
            continue
        seg = x[i0:i1]
        L = int(min(n - 1, max(8, round(3.0 * fs / fc))))
        head = 2.0 * seg[0] - seg[L:0:-1]
        tail = 2.0 * seg[-1] - seg[-2:-L - 2:-1]
        ext = np.concatenate([head, seg, tail], axis=0)
        m = _fft_len(ext.shape[0])
        f = np.fft.rfftfreq(m, 1.0 / fs)
        H = 1.0 / (1.0 + (f / fc) ** (2 * order))
        shape = (H.shape[0],) + (1,) * (ext.ndim - 1)
        y = np.fft.irfft(np.fft.rfft(ext, m, axis=0) * H.reshape(shape), m, axis=0)
        out[i0:i1] = y[L:L + n]
    return out


def _fft_len(n: int) -> int:
    """Smallest 2^a 3^b 5^c >= n (fast FFT sizes)."""
    best = 1 << (n - 1).bit_length()
    a = 1
    while a < best:
        b = a
        while b < best:
            c = b
            while c < n:
                c *= 5
            best = min(best, c)
            b *= 3
        a *= 2
    return best


# ------------------------------------------------------------------------------------------ model data
def _is_scalar(x: Any) -> bool:
    """``np.isscalar`` as a plain bool (its TypeGuard would narrow ``fc`` to types ``float()`` rejects)."""
    return bool(np.isscalar(x))


@dataclass(eq=False)
class ModelData:
    """Prepared data for a model: measured channels ``y`` (N, C, raw), inputs, segment bounds, metadata.

    ``segments`` are (i0, i1) index ranges into the concatenated samples (one per airborne / usable stretch);
    ``fs`` the sample rate [Hz]; ``fc`` the fit low-pass cutoff [Hz], one value or one per channel;
    ``inputs`` model-specific arrays (N, ...);
    ``regressors`` named 1-D signals (N,) for the residual cross-correlation; ``sources`` one dict per
    segment (file, t0, t1 [s]); ``groups`` (N,) int, the file index of each sample (cross-validation folds);
    ``use`` (N,) bool, the samples that enter costs and statistics (segments less a guard band at each end,
    where differentiation, the filter and the motor-lag initial state are unreliable).
    """

    y: np.ndarray
    inputs: dict[str, np.ndarray]
    segments: list[tuple[int, int]]
    fs: float
    fc: Any
    channels: tuple[str, ...]
    units: dict[str, str]
    t: np.ndarray
    regressors: dict[str, np.ndarray] = field(default_factory=dict)
    sources: list[dict] = field(default_factory=list)
    groups: np.ndarray = None  # type: ignore[assignment]  # (N,) int; None -> zeros, set in __post_init__
    meta: dict[str, Any] = field(default_factory=dict)
    use: np.ndarray = None  # type: ignore[assignment]  # (N,) bool; None -> the segments, set in __post_init__
    _yf: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.y = np.asarray(self.y, dtype=float)
        n = self.y.shape[0]
        if self.groups is None:
            self.groups = np.zeros(n, dtype=int)
        if self.use is None:
            self.use = np.zeros(n, dtype=bool)
            for a, b in self.segments:
                self.use[a:b] = True
        for k, v in self.inputs.items():
            if np.shape(v)[0] != n:
                raise ValueError(f"input {k!r} has {np.shape(v)[0]} samples, y has {n}")

    @property
    def n(self) -> int:
        return int(self.y.shape[0])

    @property
    def use_segments(self) -> list[tuple[int, int]]:
        """Runs of ``use`` (the guarded segments), for statistics that must not straddle gaps."""
        return runs(self.use)

    @property
    def duration(self) -> float:
        return float(sum(i1 - i0 for i0, i1 in self.segments) / self.fs)

    def fc_of(self, j: int) -> float | None:
        """Low-pass cutoff of channel ``j`` [Hz] (None: unfiltered)."""
        if self.fc is None or _is_scalar(self.fc):
            return None if self.fc is None else float(self.fc)
        f = self.fc[j]
        return None if f is None else float(f)

    @property
    def fc_max(self) -> float | None:
        if self.fc is None or _is_scalar(self.fc):
            return None if self.fc is None else float(self.fc)
        vals = [f for f in self.fc if f is not None]
        return max(vals) if len(vals) == len(self.fc) else None

    def filt(self, x: np.ndarray) -> np.ndarray:
        """Filter ``x`` (N, C, ...) channel by channel (time axis 0, channel axis 1)."""
        if self.fc is None or np.isscalar(self.fc):
            return lowpass(x, self.segments, self.fs, self.fc_of(0))
        x = np.asarray(x, dtype=float)
        return np.stack([lowpass(x[:, j], self.segments, self.fs, self.fc[j]) for j in range(x.shape[1])], axis=1)

    @property
    def y_filtered(self) -> np.ndarray:
        if self._yf is None:
            self._yf = self.filt(self.y)
        return self._yf

    def subset(self, seg_idx: Sequence[int]) -> ModelData:
        """A new ModelData holding only the segments ``seg_idx`` (re-indexed)."""
        idx = np.concatenate([np.arange(*self.segments[i]) for i in seg_idx])
        segs, k = [], 0
        for i in seg_idx:
            n = self.segments[i][1] - self.segments[i][0]
            segs.append((k, k + n))
            k += n
        return ModelData(self.y[idx], {k_: v[idx] for k_, v in self.inputs.items()}, segs, self.fs, self.fc,
                         self.channels, dict(self.units), self.t[idx],
                         {k_: v[idx] for k_, v in self.regressors.items()},
                         [self.sources[i] for i in seg_idx] if self.sources else [], self.groups[idx], dict(self.meta),
                         self.use[idx])


def concat_data(parts: Sequence[ModelData]) -> ModelData:
    """Concatenate ModelData of the same model (e.g. several baseline logs); ``groups`` become the part index
    unless a part already has several groups."""
    if len(parts) == 1:
        return parts[0]
    ys: list[np.ndarray] = []
    ins: dict[str, list[np.ndarray]] = {}
    regs: dict[str, list[np.ndarray]] = {}
    segs: list[tuple[int, int]] = []
    ts: list[np.ndarray] = []
    srcs: list[dict] = []
    grps: list[np.ndarray] = []
    uses: list[np.ndarray] = []
    off = 0
    gofs = 0
    for p in parts:
        ys.append(p.y)
        for k, v in p.inputs.items():
            ins.setdefault(k, []).append(v)
        for k, v in p.regressors.items():
            regs.setdefault(k, []).append(v)
        segs += [(a + off, b + off) for a, b in p.segments]
        ts.append(p.t)
        srcs += p.sources
        grps.append(p.groups + gofs)
        uses.append(p.use)
        gofs += int(p.groups.max()) + 1
        off += p.n
    p0 = parts[0]
    keys = set(p0.inputs)
    for p in parts[1:]:
        if set(p.inputs) != keys:
            raise ValueError("cannot concatenate data with different inputs: "
                             f"{sorted(keys)} vs {sorted(p.inputs)}")
    meta = dict(p0.meta)
    meta["parts"] = [p.meta for p in parts]
    rk = set.intersection(*[set(p.regressors) for p in parts])
    return ModelData(np.concatenate(ys), {k: np.concatenate(v) for k, v in ins.items()}, segs, p0.fs, p0.fc,
                     p0.channels, dict(p0.units), np.concatenate(ts), {k: np.concatenate(regs[k]) for k in rk},
                     srcs, np.concatenate(grps), meta, np.concatenate(uses))


def guard_mask(n: int, segments: Sequence[tuple[int, int]], guard: int) -> np.ndarray:
    """True inside the segments except ``guard`` samples at each end."""
    m = np.zeros(n, dtype=bool)
    for a, b in segments:
        if b - a > 2 * guard + 2:
            m[a + guard:b - guard] = True
    return m



def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]]).astype(np.int8)
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


"""Effect library and grey-box prediction models of the calibration loop.

An *effect* is a parameterised physical term the nominal model does not declare (a weak rotor, a shifted
centre of mass, an ocean current ...). Every effect parameter has a *neutral* value at which the term
vanishes, so one model function evaluated with a full parameter vector ``theta`` (nominal free parameters
followed by every effect's parameters) covers the nominal model (all effects neutral) and any combination of
effects (some parameters free). :mod:`.fit` frees the parameters of the active effects; :mod:`.loop` adds
effects one at a time.

Models (all equation-error / one-step-prediction formulations on measured states, see each class):

* :class:`QuadModel` -- multirotor thrust and torque balance from motor commands (Crazyflie CrazyPAD motor
  logs, PX4 ULog, or synthetic logs). Channels ``f_thrust`` (specific thrust along the thrust axis,
  m/s^2) and the commanded thrust centre ``thrust_center_x``, ``thrust_center_y`` and ``yaw_arm`` [m]
  (torque balance, see the class).
* :class:`MarineModel` -- Fossen 6-DoF AUV (REMUS 100) or ROV (BlueROV2 Heavy): body-frame acceleration
  ``nu_dot`` predicted from the measured state and controls (channels ``du``, ``dv``, ``dw``, ``dp``,
  ``dq``, ``dr``; m/s^2, rad/s^2), from measured arrays or marine logs (:func:`marine_log_data`).

Both compare low-pass filtered (zero-phase Butterworth, per segment) measured channels with the identically
filtered prediction; the filter removes the controller's sample-to-sample command jitter, which the motors
themselves filter out, and keeps the DC and low-frequency balance that carries mass, thrust and CoM offsets.

Frames: Crazyflie ENU world / FLU body; PX4 NED / FRD; marine NED / FRD. Rotor and thruster numbers in the
effects are 1-based in the vehicle's own numbering (Crazyflie M1..M4 = FR, BR, BL, FL; PX4 motor 1..4 =
CA_ROTOR0..3; BlueROV2 thrusters 1..8).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
from scipy.signal import lfilter

from sixdof.dynamics import quadcopter as qd
from sixdof.dynamics.mixer import rotor_positions

__all__ = [
    "ParamSpec",
    "Effect",
    "ModelData",
    "GreyBoxModel",
    "QuadModel",
    "MarineModel",
    "CF_PWM_TO_RPM",
    "CF_V_REF",
    "EFFECT_NAMES",
    "EQUIVALENT",
    "lowpass",
    "UnusableDataError",
]

# Förster 2015 (ETH BSc thesis, "System Identification of the Crazyflie 2.0 Nano Quadrocopter"), ch. 2:
# rpm = 0.2685 PWM + 4070.3 (PWM 0..65535), thrust = C_T rpm^2 with C_T = 3.1582e-10 N/rpm^2 (= QuadParams.k_T).
CF_PWM_TO_RPM = (0.2685, 4070.3)
#: reference battery voltage [V] of the battery-thrust effect: thrust ~ (V / V_ref)^beta. One LiPo cell at its
#: nominal 3.7 V (the voltage at which the nominal PWM->thrust map is assumed to hold; Förster does not say).
CF_V_REF = 3.7
#: Crazyflie rotor radius [m] for the ground effect (sim_cf crazyflie.xacro rotor radius 22.5 mm).
CF_ROTOR_RADIUS = 0.0225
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
    """One scalar parameter of the full vector: name, unit, neutral (nominal) value, bounds, typical scale."""

    name: str
    unit: str
    neutral: float
    lower: float
    upper: float
    scale: float
    description: str = ""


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
    groups: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)
    use: np.ndarray | None = None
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
        return _runs(self.use)

    @property
    def duration(self) -> float:
        return float(sum(i1 - i0 for i0, i1 in self.segments) / self.fs)

    def fc_of(self, j: int) -> float | None:
        """Low-pass cutoff of channel ``j`` [Hz] (None: unfiltered)."""
        if self.fc is None or np.isscalar(self.fc):
            return self.fc
        return self.fc[j]

    @property
    def fc_max(self) -> float | None:
        if self.fc is None or np.isscalar(self.fc):
            return self.fc
        vals = [f for f in self.fc if f is not None]
        return max(vals) if len(vals) == len(self.fc) else None

    def filt(self, x: np.ndarray) -> np.ndarray:
        """Filter ``x`` (N, C, ...) channel by channel (time axis 0, channel axis 1)."""
        if self.fc is None or np.isscalar(self.fc):
            return lowpass(x, self.segments, self.fs, self.fc)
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
    ys, ins, segs, ts, regs, srcs, grps, uses = [], {}, [], [], {}, [], [], []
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


# --------------------------------------------------------------------------------------------- models
class GreyBoxModel:
    """Base class: a full parameter layout, an effect library and a vectorised prediction function.

    Subclasses set ``vehicle`` ("quad", "auv", "rov"), ``body_frame``, ``channels``, ``units``, fill
    ``self.specs`` (list of :class:`ParamSpec`, the full layout), ``self.effects`` (dict key -> Effect),
    ``self.nominal_free`` (names fitted in step 1) and implement :meth:`predict` (raw, unfiltered, (N, C)).
    """

    vehicle: str = ""
    kind: str = ""
    body_frame: str = ""
    channels: tuple[str, ...] = ()
    units: dict[str, str] = {}

    def __init__(self) -> None:
        self.specs: list[ParamSpec] = []
        self.effects: dict[str, Effect] = {}
        self.nominal_free: list[str] = []

    # -- layout
    @property
    def names(self) -> list[str]:
        return [s.name for s in self.specs]

    def index(self, names: Sequence[str]) -> np.ndarray:
        pos = {s.name: i for i, s in enumerate(self.specs)}
        try:
            return np.array([pos[n] for n in names], dtype=int)
        except KeyError as exc:
            raise ValueError(f"unknown parameter {exc.args[0]!r}; known: {self.names}") from None

    def spec(self, name: str) -> ParamSpec:
        return self.specs[int(self.index([name])[0])]

    def neutral(self) -> np.ndarray:
        return np.array([s.neutral for s in self.specs], dtype=float)

    def bounds(self, names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
        idx = self.index(names)
        return (np.array([self.specs[i].lower for i in idx]), np.array([self.specs[i].upper for i in idx]))

    def scales(self, names: Sequence[str]) -> np.ndarray:
        return np.array([self.specs[i].scale for i in self.index(names)])

    def theta_dict(self, theta: np.ndarray) -> dict[str, float]:
        return {s.name: float(v) for s, v in zip(self.specs, theta)}

    def theta_from(self, values: dict[str, float] | None = None, base: np.ndarray | None = None) -> np.ndarray:
        th = self.neutral() if base is None else np.array(base, dtype=float)
        for k, v in (values or {}).items():
            th[self.index([k])[0]] = float(v)
        return th

    def candidates(self, data: ModelData, exclude: Sequence[str] = ()) -> list[Effect]:
        """Effects applicable to ``data`` (their ``needs`` present), except the keys in ``exclude``."""
        out = []
        for e in self.effects.values():
            if e.key in exclude:
                continue
            if any(n not in data.inputs or not data.meta.get(f"has_{n}", True) for n in e.needs):
                continue
            out.append(e)
        return out

    # -- evaluation
    def predict(self, theta: np.ndarray, data: ModelData) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def predict_filtered(self, theta: np.ndarray, data: ModelData) -> np.ndarray:
        return data.filt(self.predict(theta, data))

    def jacobian(self, theta: np.ndarray, data: ModelData, names: Sequence[str]) -> np.ndarray:
        """d(filtered prediction)/d(theta[names]) (N, C, p) by forward differences of ``predict``."""
        idx = self.index(names)
        base = self.predict(theta, data)
        cols = []
        for i in idx:
            s = self.specs[i]
            h = 1e-6 * max(abs(theta[i]), s.scale) if s.scale > 0 else 1e-7
            if theta[i] + h > s.upper:
                h = -h
            th = np.array(theta, dtype=float)
            th[i] += h
            cols.append((self.predict(th, data) - base) / h)
        if not cols:
            return np.zeros(base.shape + (0,))
        J = np.stack(cols, axis=-1)  # (N, C, p)
        return data.filt(J)

    def param_record(self, name: str, value: float, stderr: float | None) -> dict[str, Any]:
        s = self.spec(name)
        return {"name": name, "value": float(value), "unit": s.unit, "stderr": None if stderr is None else float(stderr),
                "nominal": float(s.neutral), "description": s.description}

    def describe(self) -> dict[str, Any]:
        return {"vehicle": self.vehicle, "kind": self.kind, "body_frame": self.body_frame,
                "channels": list(self.channels), "units": dict(self.units)}


# ------------------------------------------------------------------------------------------- quadcopter
class QuadModel(GreyBoxModel):
    """Multirotor thrust and torque balance from motor commands.

    Per rotor i (1..n, the vehicle's numbering) the nominal thrust ``F0_i`` [N] of the logged command
    (Crazyflie: Förster 2015, rpm = 0.2685 PWM + 4070.3, F0 = k_T w^2; PX4: F0_i / (m g) = u_i / (n u_hover),
    PX4's thrust-linear ``actuator_motors`` setpoints) becomes the true thrust::

        F_i = lag_tau_m( k_i (V / V_ref)^beta G(h) F0_i )    k_i per-rotor factor, battery exponent beta,
        G(h) = 1 / (1 - K_ge (R / 4h)^2)                     ground effect (Cheeseman & Bennett 1955 with a
                                                             scale K_ge; multirotors > 1, Sanchez-Cuevas et
                                                             al., ICUAS 2017); lag: first order, tau_m
                                                             (nominal QuadParams.motor_tau), exact for
                                                             commands held between samples

    Channel ``f_thrust`` [m/s^2] (equation error, filtered at 4 Hz): measured |dv/dt + g e_z| (estimator
    velocity differentiated; rotation invariant, so the unlogged pitch is not needed) against::

        (sum F_i - (k_dz sum w_i + c_lin) v_z - c_quad |v_z| v_z + F_ext,z) / (m + dm)

    (thrust axis taken as vertical in the drag and external-force projections: tilts of a few degrees).

    Channels ``thrust_center_x``, ``thrust_center_y`` [m] and ``yaw_arm`` [m] (output error on the commanded
    pattern, filtered at 2 Hz): measured ``sum F0_i r_i / sum F0_i`` (centre of the *commanded* thrust, from
    the logged commands) and ``sum F0_i kappa_i / sum F0_i`` (commanded yaw moment per newton, kappa_i the
    rotor's yaw torque per thrust, -s_i k_Q/k_T in FLU). At low frequency the attitude loop (with integrators)
    holds the *true* torques in balance, so the commands the model predicts solve, per sample, the linear
    system ``sum_i F0_i = T0`` (the logged collective), and::

        sum_i k_i F0_i (y_i - y_c) = -tau_x,ext / s     -sum_i k_i F0_i (x_i - x_c) = -tau_y,ext / s
        sum_i k_i F0_i kappa_i     = -tau_z,ext / s     (s = common battery/ground factor; FLU signs, FRD analogous)

    A rotor with factor k < 1 then needs ~1/k more commanded thrust (1/sqrt(k) more speed), a CoM offset
    (x_c, y_c) moves commanded thrust towards the nearer rotors without changing the yaw pattern, and a
    constant external torque shifts the pattern for every thrust, and the rotor drag moment
    ``k (v_y, -v_x, 0)`` (FLU body velocity; FRD ``k (-v_y, v_x, 0)``) shifts it in proportion to the
    horizontal speed (input ``v_body``: estimator velocity rotated by the logged yaw). The noise (controller transients, rotor
    aerodynamics) stays on the measured side, so the factors are not shrunk towards zero as they would be by
    regressing a zero torque on noisy commands.

    ``thrust_map`` "crazyflie" or "normalized" (PX4: forces in units of the hover weight m g, mass change as
    the fraction dm/m).
    """

    vehicle = "quad"
    kind = "quad"

    def __init__(self, params: qd.QuadParams | None = None, *, thrust_map: str = "crazyflie",
                 rotor_xy: np.ndarray | None = None, spin_km: np.ndarray | None = None, body_frame: str = "FLU",
                 hover_thrust: float = 0.5, rotor_radius: float = CF_ROTOR_RADIUS, name: str = "crazyflie",
                 v_ref: float = CF_V_REF):
        super().__init__()
        self.v_ref = float(v_ref)
        self.params = params if params is not None else qd.crazyflie()
        self.thrust_map = thrust_map
        self.body_frame = body_frame
        self.name = name
        self.hover_thrust = float(hover_thrust)
        self.rotor_radius = float(rotor_radius)
        p = self.params
        if rotor_xy is None:
            x, y = rotor_positions(p)
            rotor_xy = np.stack([np.asarray(x), np.asarray(y)], axis=1)
        self.rotor_xy = np.asarray(rotor_xy, dtype=float)
        self.n_rotors = self.rotor_xy.shape[0]
        if spin_km is None:  # yaw torque per newton of thrust, FLU: -s_i k_Q / k_T
            spin_km = -np.asarray(p.spin, dtype=float) * float(p.k_Q) / float(p.k_T)
        self.yaw_per_thrust = np.asarray(spin_km, dtype=float)
        normalized = thrust_map == "normalized"
        self.normalized = normalized
        self.channels = ("f_thrust", "thrust_center_x", "thrust_center_y", "yaw_arm")
        self.units = {"f_thrust": "m/s^2", "thrust_center_x": "m", "thrust_center_y": "m", "yaw_arm": "m"}
        t_unit = "1" if normalized else "N*m"
        self.torque_unit = t_unit
        L = float(np.mean(np.hypot(self.rotor_xy[:, 0], self.rotor_xy[:, 1])))
        self.arm = L
        weight = 1.0 if normalized else float(p.mass) * float(p.gravity)
        t_scale = weight * L
        nr = self.n_rotors
        S: list[ParamSpec] = []
        S.append(ParamSpec("battery_exponent", "1", 0.0, -3.0, 6.0, 1.0,
                           "thrust ~ (V_bat / V_ref)^beta (V_ref: model.v_ref)"))
        for i in range(1, nr + 1):
            S.append(ParamSpec(f"thrust_factor_{i}", "1", 1.0, 0.3, 1.5, 0.1, f"rotor {i} thrust relative to nominal"))
        S.append(ParamSpec("com_offset_x", "m", 0.0, -0.5 * L, 0.5 * L, 0.05 * L,
                           f"CoM offset along body x ({body_frame})"))
        S.append(ParamSpec("com_offset_y", "m", 0.0, -0.5 * L, 0.5 * L, 0.05 * L,
                           f"CoM offset along body y ({body_frame})"))
        if normalized:
            S.append(ParamSpec("mass_change", "1", 0.0, -0.5, 1.0, 0.05, "mass change as a fraction of the nominal mass"))
        else:
            S.append(ParamSpec("mass_change", "kg", 0.0, -0.5 * float(p.mass), 1.5 * float(p.mass), 0.05 * float(p.mass),
                               "mass change [kg]"))
        w_unit = "1/(m/s)" if normalized else "kg/s"
        q_unit = "1/(m/s)^2" if normalized else "kg/m"
        S.append(ParamSpec("drag_linear", w_unit, 0.0, -0.2 * weight, 2.0 * weight, 0.02 * weight,
                           "extra linear drag along the thrust axis"))
        S.append(ParamSpec("drag_quadratic", q_unit, 0.0, -0.2 * weight, 2.0 * weight, 0.02 * weight,
                           "quadratic drag along the thrust axis"))
        tau0 = float(p.motor_tau)
        S.append(ParamSpec("motor_tau", "s", tau0, 0.0, 0.5, 0.01, "first-order motor (thrust) time constant"))
        S.append(ParamSpec("external_force_z", "N" if not normalized else "1", 0.0, -0.5 * weight, 0.5 * weight,
                           0.02 * weight, "constant external force along the thrust axis (world up)"))
        for ax in "xyz":
            S.append(ParamSpec(f"external_torque_{ax}", t_unit, 0.0, -0.5 * t_scale, 0.5 * t_scale, 0.01 * t_scale,
                               f"constant external torque about body {ax} ({body_frame})"))
        S.append(ParamSpec("ground_effect_gain", "1", 0.0, 0.0, 30.0, 1.0,
                           "K_ge in G(h) = 1 / (1 - K_ge (R/4h)^2)"))
        S.append(ParamSpec("rotor_drag_moment", t_unit + "/(m/s)", 0.0, -0.5 * t_scale, 0.5 * t_scale,
                           0.01 * t_scale, "roll/pitch moment per horizontal body speed (blade flapping, rotor "
                           "drag above the CoM); > 0 tilts the vehicle back against its motion"))
        self.specs = S
        E: dict[str, Effect] = {}

        def add(e: Effect) -> None:
            E[e.key] = e

        add(Effect("battery_thrust", "battery_thrust", ("battery_exponent",),
                   "rotor thrust depends on the battery voltage", {}, ("vbat",)))
        for i in range(1, nr + 1):
            add(Effect(f"rotor_thrust_loss@{i}", "rotor_thrust_loss", (f"thrust_factor_{i}",),
                       f"rotor {i} produces a different thrust than nominal (damaged / obstructed propeller)",
                       {"rotor": i}))
        add(Effect("com_offset", "com_offset", ("com_offset_x", "com_offset_y"),
                   "centre of mass offset from the rotor centroid (z not observable, reported 0)", {"offset_m": True}))
        add(Effect("mass_change", "mass_change", ("mass_change",), "total mass differs from nominal"))
        add(Effect("linear_drag", "linear_drag", ("drag_linear",), "extra drag linear in the vertical airspeed",
                   {}, ("vz",)))
        add(Effect("quadratic_drag", "quadratic_drag", ("drag_quadratic",), "drag quadratic in the vertical airspeed",
                   {}, ("vz",)))
        add(Effect("motor_time_constant", "motor_time_constant", ("motor_tau",), "motor lag differs from nominal"))
        add(Effect("external_force", "external_force", ("external_force_z",),
                   "constant external vertical force (wind, tether, lift on the frame)", prior=1))
        add(Effect("external_torque@z", "external_torque", ("external_torque_z",),
                   "constant external / unmodelled yaw torque (rotor torque imbalance, motor tilt)", {"axis": "z"}))
        add(Effect("external_torque@xy", "external_torque", ("external_torque_x", "external_torque_y"),
                   "constant external roll/pitch torque", {"axis": "xy"}, prior=1))
        add(Effect("ground_effect", "ground_effect", ("ground_effect_gain",), "thrust gain close to the ground",
                   {}, ("h",)))
        add(Effect("rotor_drag_moment", "rotor_drag_moment", ("rotor_drag_moment",),
                   "roll/pitch moment proportional to the horizontal speed (blade flapping / rotor drag acting "
                   "above the CoM; Mahony, Kumar & Corke, IEEE RAM 2012, sec. 'rotor drag')", {}, ("v_body",)))
        self.effects = E
        self.nominal_free = []

    # -- nominal thrust map
    def nominal_thrust(self, cmd: np.ndarray) -> np.ndarray:
        """Per-rotor nominal thrust F0 (N, n_rotors): N (crazyflie) or units of m g (normalized)."""
        if self.normalized:
            return np.clip(cmd, 0.0, None) / (self.n_rotors * self.hover_thrust)
        a, b = CF_PWM_TO_RPM
        rpm = a * np.clip(cmd, 0.0, 65535.0) + b
        w = rpm * (2.0 * math.pi / 60.0)
        return float(self.params.k_T) * w * w

    def rotor_speed_sum(self, cmd: np.ndarray) -> np.ndarray:
        if self.normalized:
            return np.zeros(cmd.shape[0])
        a, b = CF_PWM_TO_RPM
        return ((a * np.clip(cmd, 0.0, 65535.0) + b) * (2.0 * math.pi / 60.0)).sum(axis=1)

    def pattern(self, F0: np.ndarray) -> np.ndarray:
        """Commanded-pattern channels (N, 3): centre of thrust x, y [m] and yaw moment arm [m]."""
        T0 = np.maximum(F0.sum(axis=1), 1e-12)
        return np.stack([F0 @ self.rotor_xy[:, 0], F0 @ self.rotor_xy[:, 1], F0 @ self.yaw_per_thrust], axis=1) / T0[:, None]

    def measured_channels(self, cmd: np.ndarray) -> np.ndarray:
        """The three pattern channels computed from logged commands (nominal map)."""
        return self.pattern(self.nominal_thrust(cmd))

    def _cache(self, data: ModelData) -> dict:
        c = data.meta.get("_quad_cache")
        if c is None or c.get("model") is not self or c.get("v_ref") != self.v_ref:
            cmd = data.inputs["cmd"]
            F0 = self.nominal_thrust(cmd)
            c = {"model": self, "F0": F0, "T0": F0.sum(axis=1), "wsum": self.rotor_speed_sum(cmd), "v_ref": self.v_ref}
            V = data.inputs.get("vbat")
            c["logV"] = np.log(np.clip(V, 0.5, None) / self.v_ref) if V is not None else None
            h = data.inputs.get("h")
            c["h"] = np.clip(h, 2.0 * self.rotor_radius, None) if h is not None else None
            data.meta["_quad_cache"] = c
        return c

    @staticmethod
    def _lag(x: np.ndarray, tau: float, data: ModelData) -> np.ndarray:
        """Thrust seen by the central-difference acceleration at sample k for commands held (zero-order
        hold) over [t_k, t_k+1) through a first-order lag tau: the mean thrust over [t_k-1, t_k+1], exact."""
        dt = 1.0 / data.fs
        out = np.empty_like(x)
        if tau <= 1e-6:
            a, c = 0.0, 0.0
        else:
            a = math.exp(-dt / tau)
            c = (tau / dt) * (1.0 - a)
        for i0, i1 in data.segments:
            seg = x[i0:i1]
            Fk = np.empty_like(seg)  # F(t_k), F(t_0) = x_0 (steady start), F(t_k+1) = a F(t_k) + (1 - a) x_k
            Fk[0] = seg[0]
            if seg.shape[0] > 1:
                zi = (a * seg[0])[None, ...] if seg.ndim > 1 else np.array([a * seg[0]])
                Fk[1:] = lfilter([1.0 - a], [1.0, -a], seg[:-1], axis=0, zi=zi)[0]
            Fbar = seg + (Fk - seg) * c  # mean over [t_k, t_k+1)
            prev = np.concatenate([Fbar[:1], Fbar[:-1]], axis=0)
            out[i0:i1] = 0.5 * (prev + Fbar)
        return out

    def balance_matrix(self, th: dict[str, float]) -> np.ndarray:
        """A with A F0 = [T0, -tau_ext / s]: collective row and the three torque-balance rows."""
        nr = self.n_rotors
        k = np.array([th[f"thrust_factor_{i}"] for i in range(1, nr + 1)])
        xr = self.rotor_xy[:, 0] - th["com_offset_x"]
        yr = self.rotor_xy[:, 1] - th["com_offset_y"]
        if self.body_frame == "FRD":  # thrust along -z: tau = r x (0, 0, -F) = (-y F, x F, 0)
            rows = [-k * yr, k * xr]
        else:  # FLU: tau = (y F, -x F, 0)
            rows = [k * yr, -k * xr]
        return np.stack([np.ones(nr)] + rows + [k * self.yaw_per_thrust])

    def predict(self, theta: np.ndarray, data: ModelData) -> np.ndarray:
        th = self.theta_dict(theta)
        c = self._cache(data)
        nr = self.n_rotors
        k = np.array([th[f"thrust_factor_{i}"] for i in range(1, nr + 1)])
        scale = np.ones(c["T0"].shape[0])
        if th["battery_exponent"] != 0.0 and c["logV"] is not None:
            scale = scale * np.exp(th["battery_exponent"] * c["logV"])
        if th["ground_effect_gain"] != 0.0 and c["h"] is not None:
            r = (self.rotor_radius / (4.0 * c["h"])) ** 2
            scale = scale / np.clip(1.0 - th["ground_effect_gain"] * r, 0.05, None)
        # vertical channel: sum of true thrusts through the motor lag
        Fsum = self._lag((c["F0"] @ k) * scale, th["motor_tau"], data)
        vz = data.inputs.get("vz")
        if vz is None:
            vz = np.zeros(Fsum.shape[0])
        if self.normalized:
            drag = -th["drag_linear"] * vz - th["drag_quadratic"] * np.abs(vz) * vz
            m = 1.0 + th["mass_change"]
            f = G0 * (Fsum + drag + th["external_force_z"]) / m
        else:
            kd = float(self.params.k_drag_z)
            drag = -(kd * c["wsum"] + th["drag_linear"]) * vz - th["drag_quadratic"] * np.abs(vz) * vz
            m = float(self.params.mass) + th["mass_change"]
            f = (Fsum + drag + th["external_force_z"]) / m
        # commanded pattern that balances the true torques
        A = self.balance_matrix(th)
        Ainv = np.linalg.inv(A)
        tau = np.array([th["external_torque_x"], th["external_torque_y"], th["external_torque_z"]])
        F0p = np.outer(c["T0"], Ainv[:, 0]) + np.outer(1.0 / scale, Ainv[:, 1:] @ (-tau))
        vb = data.inputs.get("v_body")
        if th["rotor_drag_moment"] != 0.0 and vb is not None:
            tau_v = th["rotor_drag_moment"] * self.drag_moment_direction(vb)  # (N, 3)
            F0p = F0p + ((-tau_v) @ Ainv[:, 1:].T) / scale[:, None]
        return np.concatenate([f[:, None], self.pattern(F0p)], axis=1)

    def drag_moment_direction(self, v_body: np.ndarray) -> np.ndarray:
        """(N, 3) moment per unit ``rotor_drag_moment`` for horizontal body velocities ``v_body`` (N, 2) [m/s]
        in the model's body frame: -e_up x v (FLU: (v_y, -v_x, 0); FRD: (-v_y, v_x, 0)), which pitches the nose
        up when flying forward (the rotor disks flap back)."""
        vx, vy = v_body[:, 0], v_body[:, 1]
        z = np.zeros_like(vx)
        if self.body_frame == "FRD":
            return np.stack([-vy, vx, z], axis=1)
        return np.stack([vy, -vx, z], axis=1)


# --------------------------------------------------------------------------------------------- marine
class MarineModel(GreyBoxModel):
    """Fossen 6-DoF marine model (``vehicle`` "auv" = REMUS 100, "rov" = BlueROV2 Heavy), equation error on
    the body acceleration: measured ``nu_dot`` (smoothed derivative of the measured body velocity) vs
    ``nu_dot`` of :func:`sixdof.dynamics.auv.auv_derivative` / :func:`sixdof.dynamics.rov.rov_derivative` at the
    measured state with the effects applied (NED world, FRD body; channels du, dv, dw [m/s^2], dp, dq, dr
    [rad/s^2]). Evaluated with JAX (``jax.vmap`` over samples, one ``jit`` per model and data length).

    Effects (each neutral at 0 or 1): ``ocean_current`` (NED north/east current [m/s]), ``buoyancy_offset``
    (Delta B [N]), ``added_mass_mismatch`` (scale of M_A), ``linear_damping_mismatch`` /
    ``quadratic_damping_mismatch`` (scales of the linear / quadratic hull damping), ``actuator_dead_zone``
    (ROV: thruster force dead band [N]; AUV: fin dead band [rad]), ``velocity_sensor_bias`` (body-frame
    DVL bias [m/s] on u, v, w), ``sensor_delay`` (state measurements lag the controls [s]), ``thruster_loss``
    (ROV: thrust factor of thruster i, 1-based; AUV: propeller thrust factor).
    """

    kind = "marine"
    body_frame = "FRD"
    channels = ("du", "dv", "dw", "dp", "dq", "dr")
    units = {"du": "m/s^2", "dv": "m/s^2", "dw": "m/s^2", "dp": "rad/s^2", "dq": "rad/s^2", "dr": "rad/s^2"}

    def __init__(self, vehicle: str = "rov", params: Any = None):
        super().__init__()
        from sixdof.dynamics import auv as _auv
        from sixdof.dynamics import rov as _rov
        from sixdof.dynamics.marine_effects import SENSOR_DELAY_MAX

        if vehicle not in ("auv", "rov"):
            raise ValueError(f"vehicle must be 'auv' or 'rov', got {vehicle!r}")
        self.vehicle = vehicle
        self.params = params if params is not None else (_auv.remus100() if vehicle == "auv" else _rov.bluerov2_heavy())
        self._mod = _auv if vehicle == "auv" else _rov
        S: list[ParamSpec] = []
        S.append(ParamSpec("current_n", "m/s", 0.0, -2.0, 2.0, 0.05, "ocean current, north (NED x)"))
        S.append(ParamSpec("current_e", "m/s", 0.0, -2.0, 2.0, 0.05, "ocean current, east (NED y)"))
        W = float(self.params.mass) * 9.81
        S.append(ParamSpec("buoyancy_offset", "N", 0.0, -0.5 * W, 0.5 * W, 0.01 * W, "buoyancy change Delta B"))
        S.append(ParamSpec("added_mass_scale", "1", 1.0, 0.1, 5.0, 0.1, "added-mass matrix scale"))
        S.append(ParamSpec("damping_linear_scale", "1", 1.0, 0.0, 10.0, 0.1, "linear damping scale"))
        S.append(ParamSpec("damping_quadratic_scale", "1", 1.0, 0.0, 10.0, 0.1, "quadratic damping scale"))
        if vehicle == "rov":
            S.append(ParamSpec("dead_zone", "N", 0.0, 0.0, 20.0, 0.5, "thruster force dead band"))
        else:
            S.append(ParamSpec("dead_zone", "rad", 0.0, 0.0, 0.2, 0.005, "fin deflection dead band"))
        for ax in "uvw":
            S.append(ParamSpec(f"velocity_bias_{ax}", "m/s", 0.0, -0.5, 0.5, 0.01, f"velocity sensor bias on {ax}"))
        S.append(ParamSpec("sensor_delay", "s", 0.0, 0.0, SENSOR_DELAY_MAX, 0.01, "measurement delay relative to the controls"))
        n_thr = 8 if vehicle == "rov" else 1
        self.n_thrusters = n_thr
        for i in range(1, n_thr + 1):
            S.append(ParamSpec(f"thrust_factor_{i}", "1", 1.0, 0.0, 1.6, 0.1,
                               f"thruster {i} thrust relative to nominal" if vehicle == "rov" else "propeller thrust factor"))
        self.specs = S
        E: dict[str, Effect] = {}
        E["ocean_current"] = Effect("ocean_current", "ocean_current", ("current_n", "current_e"),
                                    "constant horizontal ocean current (NED)")
        E["buoyancy_offset"] = Effect("buoyancy_offset", "buoyancy_offset", ("buoyancy_offset",),
                                      "buoyancy differs from nominal (ballast, trapped air, water density)")
        E["added_mass_mismatch"] = Effect("added_mass_mismatch", "added_mass_mismatch", ("added_mass_scale",),
                                          "added mass differs from nominal")
        E["linear_damping_mismatch"] = Effect("linear_damping_mismatch", "linear_damping_mismatch",
                                              ("damping_linear_scale",), "linear damping differs from nominal")
        E["quadratic_damping_mismatch"] = Effect("quadratic_damping_mismatch", "quadratic_damping_mismatch",
                                                 ("damping_quadratic_scale",), "quadratic damping differs from nominal")
        E["actuator_dead_zone"] = Effect("actuator_dead_zone", "actuator_dead_zone", ("dead_zone",),
                                         "actuator dead band" + (" (thrusters)" if vehicle == "rov" else " (fins)"))
        E["velocity_sensor_bias"] = Effect("velocity_sensor_bias", "velocity_sensor_bias",
                                           ("velocity_bias_u", "velocity_bias_v", "velocity_bias_w"),
                                           "constant bias of the body-velocity sensor (DVL)")
        E["sensor_delay"] = Effect("sensor_delay", "sensor_delay", ("sensor_delay",),
                                   "state measurements delayed relative to the control inputs")
        for i in range(1, n_thr + 1):
            key = f"thruster_loss@{i}" if vehicle == "rov" else "thruster_loss"
            E[key] = Effect(key, "thruster_loss", (f"thrust_factor_{i}",),
                            f"thruster {i} produces a different thrust" if vehicle == "rov" else "propeller thrust loss",
                            {"thruster": i} if vehicle == "rov" else {"thruster": 1})
        self.effects = E
        self.nominal_free = []
        self._compiled: dict[int, Any] = {}

    # -- JAX model
    def _build(self, n: int):
        import jax
        import jax.numpy as jnp

        from sixdof.dynamics.marine_effects import auv_control_effects, rov_thrust_effects

        mod = self._mod
        base = self.params
        names = self.names
        vehicle = self.vehicle
        n_thr = self.n_thrusters

        def one(theta, x, u_now, u_prev_frac):
            th = {k: theta[i] for i, k in enumerate(names)}
            # delayed controls are interpolated outside; here u is the (already delayed) control
            u = u_now
            bias = jnp.stack([th["velocity_bias_u"], th["velocity_bias_v"], th["velocity_bias_w"]])
            nu = x[7:13] - jnp.concatenate([bias, jnp.zeros(3)])
            xs = jnp.concatenate([x[:7], nu])
            vc = jnp.stack([th["current_n"], th["current_e"], 0.0 * th["current_n"]])
            dz = th["dead_zone"]
            if vehicle == "rov":
                k = jnp.stack([th[f"thrust_factor_{i}"] for i in range(1, n_thr + 1)])
                ud = rov_thrust_effects(u, dz, k)
                p = dataclasses.replace(
                    base,
                    B=base.B + th["buoyancy_offset"],
                    added_mass=jnp.asarray(base.added_mass) * th["added_mass_scale"],
                    damping_linear=jnp.asarray(base.damping_linear) * th["damping_linear_scale"],
                    damping_quadratic=jnp.asarray(base.damping_quadratic) * th["damping_quadratic_scale"],
                )
                d = mod.rov_derivative(xs, ud, p, vc)
            else:
                ud = auv_control_effects(u, dz, th["thrust_factor_1"])  # fin dead band, sqrt(k) shaft speed
                rho_g = base.rho * base.gravity
                p = dataclasses.replace(
                    base,
                    volume=base.volume + th["buoyancy_offset"] / rho_g,
                    M_A=jnp.asarray(base.M_A) * th["added_mass_scale"],
                    D_lin=jnp.asarray(base.D_lin) * th["damping_linear_scale"],
                    D_quad=jnp.asarray(base.D_quad) * th["damping_quadratic_scale"],
                    crossflow_cd=base.crossflow_cd * th["damping_quadratic_scale"],
                    hull_cd0=base.hull_cd0 * th["damping_quadratic_scale"],
                )
                d = mod.auv_derivative(xs, ud, p, vc)
            return d[7:13]

        def pred(theta, X, U, t_rel):
            # sensor delay d: the measured state at t belongs to true time t - d, so pair it with u(t - d)
            d = theta[names.index("sensor_delay")]
            Ud = _shift(U, t_rel, d)
            return jax.vmap(one, in_axes=(None, 0, 0, None))(theta, X, Ud, 0.0)

        def _shift(U, t_rel, d):
            # linear interpolation of U (N, m) at t - d along the sample grid (t_rel: sample index * dt)
            dt = t_rel[1] - t_rel[0]
            # + half a sample: controls are held over [t_k, t_k+1) while the measured nu_dot at t_k is a
            # central difference over [t_k-1, t_k+1], i.e. it sees the mean of u_k-1 and u_k
            s = d / dt + 0.5
            i = jnp.floor(s)
            f = s - i
            idx = jnp.arange(U.shape[0]) - i.astype(jnp.int32)
            i0 = jnp.clip(idx, 0, U.shape[0] - 1)
            i1 = jnp.clip(idx - 1, 0, U.shape[0] - 1)
            return (1.0 - f) * U[i0] + f * U[i1]

        f = jax.jit(pred)
        jac = jax.jit(jax.jacfwd(pred))

        def jvp_cols(theta, X, U, t_rel, V):
            fun = lambda th: pred(th, X, U, t_rel)  # noqa: E731
            return jax.vmap(lambda v: jax.jvp(fun, (theta,), (v,))[1], in_axes=1, out_axes=-1)(V)

        return f, jac, jax.jit(jvp_cols)

    def _fns(self, data: ModelData):
        n = data.n
        if n not in self._compiled:
            self._compiled[n] = self._build(n)
        return self._compiled[n]

    def predict(self, theta: np.ndarray, data: ModelData) -> np.ndarray:
        import jax.numpy as jnp

        f = self._fns(data)[0]
        return np.asarray(f(jnp.asarray(theta), data.inputs["x"], data.inputs["u"], data.inputs["t_rel"]))

    #: Jacobians of at most this many parameters use one compiled batch of forward-mode JVPs (padded)
    JVP_COLUMNS = 8

    def jacobian(self, theta: np.ndarray, data: ModelData, names: Sequence[str]) -> np.ndarray:
        import jax.numpy as jnp

        _, jac, jvp_cols = self._fns(data)
        idx = self.index(names)
        args = (jnp.asarray(theta), data.inputs["x"], data.inputs["u"], data.inputs["t_rel"])
        if 0 < len(idx) <= self.JVP_COLUMNS:
            V = np.zeros((len(self.specs), self.JVP_COLUMNS))
            V[idx, np.arange(len(idx))] = 1.0
            J = np.asarray(jvp_cols(*args, jnp.asarray(V)))[:, :, : len(idx)]
        else:
            J = np.asarray(jac(*args))[:, :, idx]  # (N, C, p)
        if J.shape[2] == 0:
            return J
        return data.filt(J)


# ------------------------------------------------------------------------------------ data preparation
def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]]).astype(np.int8)
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


def crazyflie_data(
    log: Any,
    *,
    params: qd.QuadParams | None = None,
    fc: Any = (4.0, 2.0, 2.0, 2.0),
    rate: float = 100.0,
    h_min: float = 0.05,
    idle: float = 0.1,
    trim: float = 0.3,
    min_duration: float = 1.0,
    guard: float = 0.25,
) -> ModelData:
    """:class:`ModelData` of :class:`QuadModel` from a Crazyflie motor log (CrazyPAD layout) or a synthetic one.

    Inputs: ``cmd`` (N, 4) PWM (``pwm.mN_pwm``, else ``motor.mN``), ``vbat`` [V], ``vz`` [m/s, up], ``h`` height
    above the ground the run took off from [m]. Airborne segments: every motor above ``idle`` x 65535 and
    h > ``h_min``, ``trim`` s cut from each end, at least ``min_duration`` s. Measured channels (raw; the fit
    low-pass filters them at ``fc`` Hz, per channel: 4 Hz for the thrust, 2 Hz for the commanded pattern,
    below which the attitude loop's dynamic torques J omega_dot stay under ~0.1 mm of thrust-centre shift for
    the degree-level attitude motion of these flights, so the unlogged pitch rate does not matter, and above
    the 0.63 Hz of a 63 cm pendulum): f_thrust = |dv/dt + g e_z| and the commanded
    thrust centre / yaw arm of :meth:`QuadModel.measured_channels`. Raises :class:`UnusableDataError` (one-line reason) when the log lacks what the
    model needs (e.g. controller-type records misfiled as a motor log) or has no airborne segment.
    """
    from sixdof.identify.prepare import find_intervals, prepare

    p = params if params is not None else qd.crazyflie()
    src = getattr(log, "source", None)
    names = set(log.names())
    cmd_names = [f"pwm.m{i}_pwm" for i in range(1, 5)]
    cmd_kind = "pwm"
    if not all(n in names for n in cmd_names):
        cmd_names = [f"motor.m{i}" for i in range(1, 5)]
        cmd_kind = "motor"
    need = cmd_names + ["stateEstimate.z", "stateEstimate.vx", "stateEstimate.vy", "stateEstimate.vz"]
    miss = [n for n in need if n not in names]
    if miss:
        kind = log.metadata.get("kind")
        what = f"its records are {kind}-type" if kind and kind != "motor" else "it is not a motor log"
        raise UnusableDataError(src, f"unusable for the motor model: {what}; missing {', '.join(miss)}")
    opt = [n for n in ("pm.vbat", "stateEstimate.roll", "stateEstimate.yaw") if n in names]
    if "pm.vbat" not in names and "pm.vbatMV" in names:
        opt.append("pm.vbatMV")
    chans = need + opt
    ds = prepare(log, chans, rate=rate, methods={n: ("zoh" if n in cmd_names else "linear") for n in chans},
                 min_duration=0.0)
    t = ds.t
    dt = 1.0 / rate
    cmd = np.stack([ds[n] for n in cmd_names], axis=1)
    z = ds["stateEstimate.z"]
    on = np.all(cmd > idle * 65535.0, axis=1) & ds.valid
    h = np.full(t.shape, -1.0)
    for a, b in _runs(on):
        j0 = max(a - 3, 0)
        zg = float(np.median(z[j0:a + 1]))
        h[a:b] = z[a:b] - zg
    air = on & (h > h_min)
    kept, dropped = find_intervals(t, air, min_duration=min_duration, trim=trim)
    if not kept:
        raise UnusableDataError(src, f"no airborne segment (all motors > {idle:g} of full scale and height > "
                                     f"{h_min:g} m for >= {min_duration:g} s)")
    J = np.asarray(p.inertia)
    g = float(p.gravity)
    has_yaw = "stateEstimate.yaw" in ds
    in_keys = ("cmd", "vbat", "vz", "h") + (("v_body",) if has_yaw else ())
    parts_y, parts_in, segs, srcs, ts = [], {k: [] for k in in_keys}, [], [], []
    regs: dict[str, list] = {}
    off = 0
    has_v = "pm.vbat" in ds or "pm.vbatMV" in ds
    for a, b in kept:
        i0 = int(np.searchsorted(t, a - 1e-9))
        i1 = int(np.searchsorted(t, b + 1e-9))
        sl = slice(i0, i1)
        v = np.stack([ds["stateEstimate.vx"][sl], ds["stateEstimate.vy"][sl], ds["stateEstimate.vz"][sl]], axis=1)
        acc = np.gradient(v, dt, axis=0)
        f = np.sqrt(acc[:, 0] ** 2 + acc[:, 1] ** 2 + (acc[:, 2] + g) ** 2)
        pat = QuadModel(p).measured_channels(cmd[sl])
        parts_y.append(np.concatenate([f[:, None], pat], axis=1))
        parts_in["cmd"].append(cmd[sl])
        if "pm.vbat" in ds:
            parts_in["vbat"].append(ds["pm.vbat"][sl])
        elif "pm.vbatMV" in ds:
            parts_in["vbat"].append(ds["pm.vbatMV"][sl] / 1000.0)
        else:
            parts_in["vbat"].append(np.full(i1 - i0, CF_V_REF))
        parts_in["vz"].append(v[:, 2])
        parts_in["h"].append(h[sl])
        if has_yaw:  # world ENU -> body FLU horizontal velocity (tilt of a few degrees neglected)
            psi = np.deg2rad(ds["stateEstimate.yaw"][sl])
            c_, s_ = np.cos(psi), np.sin(psi)
            parts_in["v_body"].append(np.stack([c_ * v[:, 0] + s_ * v[:, 1], -s_ * v[:, 0] + c_ * v[:, 1]], axis=1))
        for j in range(4):
            regs.setdefault(f"cmd_m{j + 1}", []).append(cmd[sl, j])
        regs.setdefault("vbat", []).append(parts_in["vbat"][-1])
        regs.setdefault("vx", []).append(v[:, 0])
        regs.setdefault("vy", []).append(v[:, 1])
        regs.setdefault("vz", []).append(v[:, 2])
        regs.setdefault("height", []).append(h[sl])
        n = i1 - i0
        segs.append((off, off + n))
        off += n
        ts.append(t[sl])
        srcs.append({"file": src, "t0": float(t[i0]), "t1": float(t[i1 - 1]), "duration_s": float(n * dt)})
    meta = {"model": "crazyflie", "command_signal": cmd_kind, "warnings": list(getattr(log, "warnings", [])),
            "drone": log.metadata.get("drone"), "condition": log.metadata.get("condition"), "has_vbat": has_v,
            "segments_dropped": dropped, "rate_hz": rate, "source": src,
            "has_h": True, "has_vz": True}
    if not has_yaw:
        meta["warnings"].append("stateEstimate.yaw not logged: rotor_drag_moment is not a candidate")
    if not has_v:
        meta["warnings"].append("battery voltage not logged: battery_thrust is not a candidate")
    if cmd_kind == "motor":
        meta["warnings"].append("pwm.mN_pwm not logged: using motor.mN (after any firmware battery compensation)")
    units = QuadModel(p).units
    meta["guard_s"] = guard
    return ModelData(np.concatenate(parts_y), {k: np.concatenate(v) for k, v in parts_in.items()}, segs, rate, fc,
                     QuadModel(p).channels, units, np.concatenate(ts),
                     {k: np.concatenate(v) for k, v in regs.items()}, srcs, None, meta,
                     guard_mask(off, segs, int(round(guard * rate))))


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
                     [{"file": source, "t0": 0.0, "t1": float(t[-1]), "duration_s": float(n * dt)}], None,
                     {"model": vehicle, "source": source, "warnings": []},
                     guard_mask(n, [(0, n)], int(round(guard / dt))))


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
                    guard: float = 1.0) -> ModelData:
    """:class:`ModelData` of :class:`MarineModel` from a marine log (:func:`marine_log` schema, e.g. a CSV in
    the project schema): states resampled linearly and controls held (zero-order) onto a uniform grid at
    ``rate`` [Hz] (default: the log's own rate), units converted to SI. Raises :class:`UnusableDataError`
    naming every missing column, or when the grid has gaps or fewer than 50 samples."""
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
    if not np.all(ds.valid):
        raise UnusableDataError(src, f"{int(np.sum(~ds.valid))} grid samples fall in gaps of the state signals")
    X = np.stack([ds[n] for n in states], axis=1)
    qn = np.linalg.norm(X[:, 3:7], axis=1)
    if np.any(qn < 0.5) or not np.all(np.isfinite(X)):
        raise UnusableDataError(src, "attitude quaternion (qw, qx, qy, qz) is not a unit quaternion")
    X[:, 3:7] /= qn[:, None]
    U = np.stack([ds[n] for n, _ in ctrls], axis=1)  # in the units of marine_control_columns (AUV shaft: rpm)
    dt = float(ds.t[1] - ds.t[0])
    md = marine_data(X, U, dt, vehicle, fc=fc, source=src, guard=guard)
    md.meta["prepare"] = ds.report
    md.meta["warnings"] = list(getattr(log, "warnings", []))
    return md


def px4_model(log: Any) -> QuadModel:
    """:class:`QuadModel` of a PX4 multirotor from its ULog parameters: rotor geometry CA_ROTORi_PX/PY [m,
    FRD], yaw moment coefficients CA_ROTORi_KM (PX4's sign convention), nominal hover thrust MPC_THR_HOVER,
    thrust-linear ``actuator_motors`` (PX4 >= 1.13 maps thrust to the output with THR_MDL_FAC after the
    allocation). Motor numbers 1..n are CA_ROTOR0..n-1 (PX4's motor 1..n)."""
    prm = log.metadata.get("parameters", {}) or {}
    src = getattr(log, "source", None)
    n = int(prm.get("CA_ROTOR_COUNT", 0) or 0)
    if n < 3:
        raise UnusableDataError(src, f"CA_ROTOR_COUNT = {n}: not a multirotor with control-allocation geometry")
    try:
        xy = np.array([[float(prm[f"CA_ROTOR{i}_PX"]), float(prm[f"CA_ROTOR{i}_PY"])] for i in range(n)])
        km = np.array([float(prm[f"CA_ROTOR{i}_KM"]) for i in range(n)])
    except KeyError as exc:
        raise UnusableDataError(src, f"rotor geometry parameter {exc.args[0]} missing") from None
    hover = float(prm.get("MPC_THR_HOVER", 0.5) or 0.5)
    p = qd.iris()
    name = f"px4-{log.metadata.get('sys_autostart', 'quad')}"
    m = QuadModel(p, thrust_map="normalized", rotor_xy=xy, spin_km=km, body_frame="FRD", hover_thrust=hover,
                  rotor_radius=0.12, name=name)
    # the nominal hover thrust of a PX4 airframe is a tuning value: allow a wide mass / thrust ratio
    i = m.index(["mass_change"])[0]
    s = m.specs[i]
    m.specs[i] = dataclasses.replace(s, lower=-0.9, upper=3.0, description="mass change as a fraction of the mass "
                                     "implied by MPC_THR_HOVER (equivalently a thrust-scale error)")
    return m


def px4_data(log: Any, *, model: QuadModel | None = None, fc: Any = (2.0, 1.0, 1.0, 1.0), rate: float = 10.0,
             h_min: float = 0.3, trim: float = 1.0, min_duration: float = 3.0, guard: float = 0.5) -> ModelData:
    """:class:`ModelData` of :class:`QuadModel` (normalized thrust map, FRD) from a PX4 ULog FlightLog.

    Grid: ``rate`` Hz (the ``actuator_motors`` rate). ``cmd``: actuator_motors.control[i] (zero-order hold);
    measured f_thrust: |specific force| from ``sensor_combined`` (200 Hz accelerometer vector averaged over
    each grid interval, then its magnitude; rotation invariant); ``vz``: up velocity (-vehicle_local_position.vz); ``h``: height above the take-off
    point; ``vbat``: battery_status.voltage_v (absent when the log says it was not measured). Airborne:
    armed, not landed, all motors > 0.05, height > ``h_min``. Raises :class:`UnusableDataError`.
    """
    from sixdof.identify.prepare import find_intervals, resample

    src = getattr(log, "source", None)
    mdl = model or px4_model(log)
    n = mdl.n_rotors
    names = set(log.names())
    cmd_names = [f"actuator_motors.control[{i}]" for i in range(n)]
    need = cmd_names + ["vehicle_local_position.z", "vehicle_local_position.vz", "vehicle_status.armed"]
    acc_names = [f"sensor_combined.accelerometer_m_s2[{i}]" for i in range(3)]
    miss = [c for c in need + acc_names if c not in names]
    if miss:
        raise UnusableDataError(src, f"unusable for the multirotor model: missing {', '.join(miss)}")
    has_v = "battery_status.voltage_v" in names
    chans = need + (["battery_status.voltage_v"] if has_v else [])
    opt = [c for c in ("vehicle_land_detected.landed",) if c in names]
    meth = {c: "zoh" for c in cmd_names + ["vehicle_status.armed"] + opt}
    vb_names = ["vehicle_local_position.vx", "vehicle_local_position.vy"] + [f"vehicle_attitude.q[{i}]" for i in range(4)]
    has_vb = all(c in names for c in vb_names)
    if has_vb:
        chans = chans + vb_names
    ds = resample(log, chans + opt, rate=rate, methods={c: meth.get(c, "linear") for c in chans + opt})
    t = ds.t
    acc = np.stack([log[c].values for c in acc_names], axis=1)
    ta = log[acc_names[0]].t
    # average the 200 Hz specific-force vector over each grid interval (anti-alias, and vibration averages out
    # before the magnitude is taken), by cumulative sums
    cs = np.concatenate([np.zeros((1, 3)), np.cumsum(acc, axis=0)])
    lo = np.searchsorted(ta, t - 0.5 / rate)
    hi = np.searchsorted(ta, t + 0.5 / rate)
    cnt = np.maximum(hi - lo, 1)
    f_meas = np.linalg.norm((cs[hi] - cs[lo]) / cnt[:, None], axis=1)
    cmd = np.stack([ds[c] for c in cmd_names], axis=1)
    z_up = -ds["vehicle_local_position.z"]
    armed = ds["vehicle_status.armed"] > 0.5
    landed = ds["vehicle_land_detected.landed"] > 0.5 if opt else np.zeros(t.shape, bool)
    on = armed & np.all(cmd > 0.05, axis=1) & (hi - lo > 0) & ds.valid
    h = np.full(t.shape, -1.0)
    for a, b in _runs(armed):
        j0 = a
        zg = float(np.median(z_up[j0:min(j0 + max(int(rate), 3), b)]))
        h[a:b] = z_up[a:b] - zg
    air = on & ~landed & (h > h_min)
    kept, dropped = find_intervals(t, air, min_duration=min_duration, trim=trim)
    if not kept:
        raise UnusableDataError(src, f"no airborne segment (armed, not landed, motors > 0.05, height > {h_min:g} m, "
                                     f">= {min_duration:g} s)")
    ys, ins, segs, srcs, ts = [], {k: [] for k in ("cmd", "vbat", "vz", "h") + (("v_body",) if has_vb else ())}, [], [], []
    regs: dict[str, list] = {}
    off = 0
    for a, b in kept:
        i0 = int(np.searchsorted(t, a - 1e-9))
        i1 = int(np.searchsorted(t, b + 1e-9))
        sl = slice(i0, i1)
        ys.append(np.concatenate([f_meas[sl, None], mdl.measured_channels(cmd[sl])], axis=1))
        ins["cmd"].append(cmd[sl])
        ins["vbat"].append(ds["battery_status.voltage_v"][sl] if has_v else np.full(i1 - i0, 1.0))
        ins["vz"].append(-ds["vehicle_local_position.vz"][sl])
        ins["h"].append(h[sl])
        if has_vb:  # NED -> body FRD horizontal velocity through the yaw of vehicle_attitude.q (w, x, y, z)
            qw, qx, qy, qz = (ds[f"vehicle_attitude.q[{i}]"][sl] for i in range(4))
            psi = np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
            vn, ve = ds["vehicle_local_position.vx"][sl], ds["vehicle_local_position.vy"][sl]
            c_, s_ = np.cos(psi), np.sin(psi)
            ins["v_body"].append(np.stack([c_ * vn + s_ * ve, -s_ * vn + c_ * ve], axis=1))
        for j in range(n):
            regs.setdefault(f"cmd_m{j + 1}", []).append(cmd[sl, j])
        if has_v:
            regs.setdefault("vbat", []).append(ins["vbat"][-1])
        regs.setdefault("vz", []).append(ins["vz"][-1])
        regs.setdefault("height", []).append(h[sl])
        k = i1 - i0
        segs.append((off, off + k))
        off += k
        ts.append(t[sl])
        srcs.append({"file": src, "t0": float(t[i0]), "t1": float(t[i1 - 1]), "duration_s": float(k / rate)})
    warns = list(getattr(log, "warnings", []))
    if not has_v:
        warns.append("battery voltage not measured: battery_thrust is not a candidate")
    if not has_vb:
        warns.append("horizontal velocity / attitude not logged: rotor_drag_moment is not a candidate")
    meta = {"model": "px4", "warnings": warns, "has_vbat": has_v, "segments_dropped": dropped, "rate_hz": rate,
            "source": src, "hover_thrust": mdl.hover_thrust, "sys_autostart": log.metadata.get("sys_autostart"),
            "command_signal": "actuator_motors.control"}
    return ModelData(np.concatenate(ys), {k: np.concatenate(v) for k, v in ins.items()}, segs, rate, fc,
                     mdl.channels, dict(mdl.units), np.concatenate(ts), {k: np.concatenate(v) for k, v in regs.items()},
                     srcs, None, meta, guard_mask(off, segs, int(round(guard * rate))))

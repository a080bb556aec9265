"""Discrete-time PID building block (numpy, host side) used by every cascaded baseline controller.

Parallel form with set-point weighting, derivative on the measurement through a first-order filter, output
saturation and anti-windup, exactly the algorithm of Åström & Murray, *Feedback Systems* (2008), Sec. 10.5
"Implementation" (computer code of the PID with filtered derivative and tracking), sampling period ``h``::

    e_k   = r_k - y_k
    P_k   = kp (b r_k - y_k)                                     (set-point weight b, default 1)
    D_k   = a_d D_{k-1} - b_d (y_k - y_{k-1}),   a_d = tf / (tf + h),   b_d = kd / (tf + h)
    v_k   = P_k + I_k + D_k + ff_k                               (ff: feedforward, e.g. hover thrust)
    u_k   = clip(v_k, u_min, u_max)                              (the returned output)
    I_k+1 = I_k + ki h e_k + (h / tt) (u_k - v_k)                ("backcalc": back-calculation / tracking)
    I_k+1 = I_k + ki h e_k   unless v_k > u_max and ki e_k > 0,
                             or     v_k < u_min and ki e_k < 0   ("clamp": conditional integration)

* ``D`` is the backward-difference discretisation of ``-kd s / (tf s + 1) y``: only the measurement is
  differentiated, so a set-point step gives no derivative kick. For a ramp ``y_k = s h k`` it converges to
  ``-kd s`` geometrically with ratio ``a_d`` per sample (time constant ``-h / ln a_d ~ tf``). ``tf = 0`` is
  the unfiltered backward difference ``-kd (y_k - y_{k-1}) / h``.
* Back-calculation unwinds the integrator at rate ``(h / tt)`` times the saturation excess per sample;
  Åström & Hägglund recommend ``tt ~ sqrt(Ti Td)`` (``Ti = kp/ki``, ``Td = kd/kp``), the default here
  (``tt = Ti`` without derivative action).
* Bumpless reset / transfer: :meth:`PID.reset` with ``u, r, y`` sets ``I`` so that the next output equals
  ``u`` (e.g. the actuator value of a previous controller) and primes ``y_{k-1} = y`` (no derivative kick);
  :meth:`PID.set_gains` changes gains without a jump in the output (``I`` absorbs the change of ``P``).
  Without ``y`` the first update primes ``y_{k-1} = y_k``, so the first derivative term is zero.

All quantities broadcast elementwise (numpy), so one :class:`PID` can run several axes (vector gains) and a
batch of environments (leading batch dimensions); the state takes the broadcast shape at the first update.
This block runs on the host at the environment's control rate; it is not part of the jitted physics.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["PID", "ANTI_WINDUP"]

ANTI_WINDUP = ("clamp", "backcalc", "none")


def _arr(x: Any) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


class PID:
    """Discrete PID with filtered derivative on the measurement, saturation and anti-windup (see module doc).

    Args:
        kp, ki, kd: proportional [u/y], integral [u/(y s)] and derivative [u s/y] gains (scalars or arrays).
        dt: sampling period h [s] (the env's control period).
        tf: derivative filter time constant [s] (0: no filter).
        u_min, u_max: output saturation limits (``-inf``/``inf`` for none).
        anti_windup: "clamp" (conditional integration), "backcalc" (back-calculation) or "none".
        tt: tracking time constant [s] of back-calculation (default sqrt(Ti Td), or Ti without D).
        b: set-point weight of the proportional term (1: error feedback).
    """

    # Controller state, None until primed (see reset/update); numpy arrays of the broadcast shape otherwise.
    # Annotation only (no class attribute): Any, because the None/array state is narrowed at run time.
    I: Any
    D: Any
    P: Any
    v: Any
    u: Any
    y_prev: Any
    _reprime: Any

    def __init__(
        self,
        kp: Any,
        ki: Any = 0.0,
        kd: Any = 0.0,
        dt: float = 0.01,
        tf: Any = 0.0,
        u_min: Any = -np.inf,
        u_max: Any = np.inf,
        anti_windup: str = "clamp",
        tt: Any = None,
        b: Any = 1.0,
    ):
        if anti_windup not in ANTI_WINDUP:
            raise ValueError(f"anti_windup must be one of {ANTI_WINDUP}, got {anti_windup!r}")
        if not (float(dt) > 0.0 and np.isfinite(dt)):
            raise ValueError(f"dt must be a positive sampling period [s], got {dt}")
        self.dt = float(dt)
        self.anti_windup = anti_windup
        self.u_min, self.u_max = _arr(u_min), _arr(u_max)
        if np.any(self.u_min > self.u_max):
            raise ValueError(f"u_min must not exceed u_max, got u_min={u_min}, u_max={u_max}")
        self._tt_user = tt
        self._set(kp, ki, kd, tf, b)
        self.reset()

    # ---- gains --------------------------------------------------------------------------------
    def _set(self, kp: Any, ki: Any, kd: Any, tf: Any, b: Any) -> None:
        kp, ki, kd, tf, b = _arr(kp), _arr(ki), _arr(kd), _arr(tf), _arr(b)
        for name, v in (("kd", kd), ("tf", tf)):
            if np.any(v < 0) or not np.all(np.isfinite(v)):
                raise ValueError(f"{name} must be finite and >= 0, got {v}")
        for name, v in (("kp", kp), ("ki", ki), ("b", b)):
            if not np.all(np.isfinite(v)):
                raise ValueError(f"{name} must be finite, got {v}")
        self.kp, self.ki, self.kd, self.tf, self.b = kp, ki, kd, tf, b
        h = self.dt
        self.a_d = tf / (tf + h)
        self.b_d = kd / (tf + h)
        if self._tt_user is not None:
            tt = _arr(self._tt_user)
            if np.any(tt <= 0):
                raise ValueError(f"tt must be > 0 [s], got {tt}")
        else:
            with np.errstate(divide="ignore", invalid="ignore"):
                ti = np.where(ki != 0, np.abs(kp / np.where(ki != 0, ki, 1.0)), np.inf)
                td = np.where(kp != 0, kd / np.where(kp != 0, np.abs(kp), 1.0), 0.0)
                tt = np.where(td > 0, np.sqrt(ti * td), ti)
            tt = np.where(np.isfinite(tt) & (tt > 0), tt, 10.0 * h)  # no integral action: any finite value
        self.tt = np.maximum(tt, h)  # h / tt <= 1: one sample at most removes the whole excess
        self.a_o = h / self.tt

    def set_gains(self, r: Any = None, y: Any = None, **gains: Any) -> None:
        """Change any of kp, ki, kd, tf, b; with ``r`` and ``y`` the output does not jump (bumpless).

        Åström & Murray Sec. 10.5: ``I <- I + kp_old (b_old r - y) - kp_new (b_new r - y)``.
        """
        unknown = set(gains) - {"kp", "ki", "kd", "tf", "b"}
        if unknown:
            raise ValueError(f"unknown gains {sorted(unknown)}; expected kp, ki, kd, tf, b")
        old_p = None
        if r is not None and y is not None:
            old_p = self.kp * (self.b * _arr(r) - _arr(y))
        d_old = None if self.D is None else self.D * 1.0
        new = {k: gains.get(k, getattr(self, k)) for k in ("kp", "ki", "kd", "tf", "b")}
        self._set(**new)
        if old_p is not None:
            new_p = self.kp * (self.b * _arr(r) - _arr(y))
            self.I = (0.0 if self.I is None else self.I) + old_p - new_p
        self.D = d_old

    # ---- state --------------------------------------------------------------------------------
    def reset(self, u: Any = None, r: Any = None, y: Any = None, ff: Any = 0.0, mask: Any = None) -> None:
        """Clear the state (bumpless when ``u``, ``r``, ``y`` are given: the next output is ``u``).

        ``mask`` (boolean, batch shape) resets only the selected entries of a batched controller.
        """
        if u is not None and (r is None or y is None):
            raise ValueError("bumpless reset needs the set-point r and measurement y along with u")
        if u is not None:
            i0 = _arr(u) - _arr(ff) - self.kp * (self.b * _arr(r) - _arr(y))
        else:
            i0 = 0.0
        y0 = None if y is None else _arr(y)
        if mask is None or getattr(self, "I", None) is None:
            shape = np.broadcast(i0, y0 if y0 is not None else 0.0).shape
            self.I = None if (u is None and y is None) else np.zeros(shape) + i0
            self.D = None if self.I is None else np.zeros_like(self.I)
            self.y_prev = y0
            self.v = self.u = None
            self._reprime = None
            return
        m = np.asarray(mask, dtype=bool)
        m = m.reshape(m.shape + (1,) * (np.ndim(self.I) - m.ndim))
        self.I = np.where(m, i0, self.I)
        self.D = np.where(m, 0.0, self.D)
        if self.y_prev is not None:
            self.y_prev = np.where(m, self.y_prev if y0 is None else y0, self.y_prev)
            if y0 is None:  # re-prime the masked entries on the next update
                self._reprime = m if getattr(self, "_reprime", None) is None else (self._reprime | m)

    # ---- update -------------------------------------------------------------------------------
    def update(self, r: Any, y: Any, ff: Any = 0.0, u_applied: Any = None) -> np.ndarray:
        """One sample: set-point ``r``, measurement ``y``, feedforward ``ff`` -> saturated output ``u_k``.

        ``u_applied`` (optional) is the value the actuator really received, when something downstream
        limited it further; back-calculation and clamping then use it instead of the own saturation.
        """
        r, y, ff = _arr(r), _arr(y), _arr(ff)
        shape = np.broadcast(r, y, ff, self.kp, self.ki, self.kd).shape
        if self.I is None:
            self.I = np.zeros(shape)
            self.D = np.zeros(shape)
        if self.y_prev is None:
            self.y_prev = y * 1.0
        rp = getattr(self, "_reprime", None)
        if rp is not None:
            self.y_prev = np.where(rp, y, self.y_prev)
            self._reprime = None
        e = r - y
        P = self.kp * (self.b * r - y)
        D = self.a_d * self.D - self.b_d * (y - self.y_prev)
        v = P + self.I + D + ff
        u = np.clip(v, self.u_min, self.u_max)
        u_act = u if u_applied is None else _arr(u_applied)
        dI = self.ki * self.dt * e
        if self.anti_windup == "backcalc":
            I_next = self.I + dI + self.a_o * (u_act - v)
        elif self.anti_windup == "clamp":
            hi = (v > self.u_max) | ((u_applied is not None) & (u_act < v))
            lo = (v < self.u_min) | ((u_applied is not None) & (u_act > v))
            frozen = (hi & (dI > 0)) | (lo & (dI < 0))
            I_next = self.I + np.where(frozen, 0.0, dI)
        else:
            I_next = self.I + dI
        self.P, self.D, self.v, self.u = P, D, v, u
        self.I = I_next
        self.y_prev = y * 1.0
        return u

    __call__ = update

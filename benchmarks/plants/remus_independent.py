"""An independent REMUS 100-class AUV simulator: a plant that is structurally different from sixdof's model.

Purpose: identification must be tested on data it could not have generated itself. This module writes
logs in the project schema (13-state NED/FRD + commanded fins and rpm) from equations written here, not
from :mod:`sixdof.dynamics.auv` (it imports neither ``sixdof.dynamics.auv``, ``.marine`` nor
``.marine_effects``; the log writer :func:`write_log` uses :mod:`sixdof.identify.marine_logs` and
:mod:`sixdof.identify.csvlog` only to format the file).

Frames and state as in sixdof: NED world, FRD body, origin at the centre of buoyancy (CB), state
``[x, y, z (m NED), qw, qx, qy, qz (scalar first, v_world = R(q) v_body), u, v, w (m/s body, earth-
relative), p, q, r (rad/s body)]``; controls ``[rudder (rad), stern (rad), propeller (rpm)]`` with sixdof's
signs (positive rudder turns to starboard, positive stern plane pitches the nose down, positive rpm thrusts
forward).

Structural differences from sixdof's model (``sixdof/dynamics/auv.py``, Fossen 2021 + Prestero fins):

1. **Fin lift law.** sixdof: ``C_L = 3.12 sin(a) cos(a)`` on ``a = atan2(c_f, u_f) + delta``, dynamic
   pressure on the full local speed ``U_f^2``, lift perpendicular to the local flow, drag
   ``C_D2 sin^2 a``. Here: small-angle flow angle ``a = delta + c_f / sqrt(u_f^2 + 0.2^2)``, stall by
   ``C_L = C_Lmax tanh(C_La a / C_Lmax)`` with a smaller slope ``C_La = 2.4 /rad`` (Whicker-Fehlner for an
   effective aspect ratio ~2) and ``C_Lmax = 0.9``, dynamic pressure on the *axial* speed only
   (``1/2 rho u_f^2``), lift perpendicular to the *body x axis*, parasitic + induced drag
   ``C_D0 + C_L^2 / (pi e AR)`` along -x. Fins at x = -0.70 m (sixdof: -0.81 m), 0.0068 m^2 per fin.
2. **No Munk moment.** sixdof keeps the full added-mass Coriolis C_A(nu_r) nu_r (Munk moment
   v_r x (A11 v_r + A12 omega)). Here the added-mass Coriolis keeps only ``[omega x p1; omega x p2]``; the
   destabilising ``v_r x p1`` moment is dropped. No hull lift moment either.
3. **Added mass.** sixdof: diagonal Lamb k-factors of a spheroid (30.3 kg sway, 3.59 kg m^2 pitch). Here:
   Prestero 2001's REMUS derivatives scaled from his 1.33 m hull to 1.6 m, *with* the sway-yaw / heave-pitch
   couplings ``Y_rdot = -Z_qdot = 2.8 kg m`` (sixdof has none) and 42.7 kg / 8.5 kg m^2 on the diagonal.
4. **Damping.** sixdof: faded linear damping + hull lift/drag at the CO + cross-flow drag integral along
   the hull. Here: per-axis linear + quadratic ``-(D_l nu_r + D_q |nu_r| nu_r)`` (Prestero's quadratic
   coefficients scaled to 1.6 m) plus a speed-proportional body-lift *force* ``-Y_uv |u_r| v_r``,
   ``-Z_uw |u_r| w_r`` without a moment; no cross-flow integral, no exponential fade.
5. **Propeller.** sixdof: Wageningen K_T(J) with thrust deduction and wake fraction, ``(1-t) rho D^4 K_T``.
   Here ``T = k_T n|n| - k_Tu |n| u_r`` (n in rev/s), k_T set so that the straight cruise at 1500 rpm is
   1.50 m/s with the speed term 35 % of the static thrust there; roll reaction torque ``-k_Q n|n|``
   (0.15 N m at 1500 rpm, opposite sign to sixdof's Fossen torque).
6. **Actuators.** sixdof: fins and shaft follow the command instantly (saturation only). Here: first-order
   lags with rate limits (fins tau 0.15 s, 35 deg/s, |delta| <= 20 deg; shaft tau 0.4 s, 800 rpm/s). The
   log records the *commands*, as a real log does.
7. **Inertia.** mass 31.0 kg (sixdof 31.93 kg), I_yy = I_zz = 5.0 kg m^2 (Prestero 3.45 scaled by
   (1.6/1.33)^2; sixdof's uniform spheroid 4.22), I_xx 0.18 kg m^2, z_g = 1.96 cm, rho = 1025 kg/m^3.
8. **Integrator.** own fixed-step RK4 at 100 Hz (2 substeps per 50 Hz sample), pure-Python scalar code.

Scenario options (all undeclared to the identification): ``current_ned`` (N, E) constant horizontal
current [m/s]; ``buoyancy_excess`` Delta B [N] = B - W, positive = lighter than neutral (the vehicle rises),
the same sign and meaning as sixdof's ``buoyancy_offset`` effect (B -> B + Delta B, W = B at neutral), so a
fitted ``buoyancy_offset`` compares directly; ``fin_damage`` {"rudder": f, "stern": f}, the fraction of
lift lost by that pair (0.4: the pair gives 60 % of its lift; compare sixdof's ``fin_effectiveness`` with
``truth["fin_lift_factor"]``); sensor noise (white: position 2 cm, attitude 0.3 deg per axis, DVL 5 mm/s,
rates 0.005 rad/s); ``seed``.

Manoeuvres: an autopilot of its own (heading PID -> rudder; depth PI+D -> pitch command -> pitch PID ->
stern planes; speed as a propeller rpm setpoint, as REMUS missions specify it) follows a seeded random
sequence of heading changes (+-30..90 deg), depth targets (2..15 m) and rpm setpoints (1000..1500 rpm),
with a multisine dither on both fin commands (``dither_deg`` 2 deg: six components each, ~1.4 deg RMS) and
on the rpm (25 rpm), computed from the *measured* (noisy) state at the log rate.

CLI: ``python -m sixdof.benchmarks.plants.remus_independent --out DIR [--seed S] [--count K]
[--current N,E] [--buoyancy-excess X] [--fin-damage rudder=0.4[,stern=0.2]] [--no-noise] [--figures]``.

References: T. Prestero, "Verification of a six-degree of freedom simulation model for the REMUS
autonomous underwater vehicle", MSc thesis, MIT/WHOI 2001 (added mass, quadratic damping, z_g, K_p|p|);
S. F. Hoerner / L. F. Whicker and L. F. Fehlner, DTMB report 933 (1958) (low-aspect-ratio fin lift slope).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

__all__ = ["PlantParams", "NOISE_DEFAULT", "FINS", "simulate", "open_loop", "write_log", "steady_speed",
           "plant_figures", "main"]

FINS = ("rudder", "stern")
#: default white measurement noise (1 sigma): position [m], attitude [deg per axis], DVL [m/s], rates [rad/s]
NOISE_DEFAULT = {"position": 0.02, "attitude_deg": 0.3, "dvl": 0.005, "rates": 0.005}
_U_EPS = 0.2  # m/s, regularises the fin flow angle c_f / u_f at low axial speed


@dataclasses.dataclass(frozen=True)
class PlantParams:
    """Constants of the independent REMUS plant (SI units; body FRD, origin at the CB)."""

    length: float = 1.6  # m
    diameter: float = 0.19  # m
    mass: float = 31.0  # kg
    gravity: float = 9.81  # m/s^2
    rho: float = 1025.0  # kg/m^3
    inertia: tuple[float, float, float] = (0.18, 5.0, 5.0)  # kg m^2 about the CG (Prestero scaled)
    r_g: tuple[float, float, float] = (0.0, 0.0, 0.0196)  # m, CG below the CB (Prestero z_g)
    # added mass (positive matrix entries), Prestero 2001 scaled from 1.33 m to 1.6 m
    added_diag: tuple[float, ...] = (1.1, 42.7, 42.7, 0.07, 8.5, 8.5)  # kg, kg m^2
    added_sway_yaw: float = -2.8  # kg m, M_A[1,5] = M_A[5,1] = -Y_rdot
    added_heave_pitch: float = 2.8  # kg m, M_A[2,4] = M_A[4,2] = -Z_qdot
    # damping: -(D_lin nu_r + D_quad |nu_r| nu_r) per axis, plus the speed-proportional body-lift force
    damping_linear: tuple[float, ...] = (1.0, 10.0, 10.0, 0.3, 3.0, 3.0)  # N s/m, N m s/rad
    damping_quadratic: tuple[float, ...] = (4.5, 157.0, 157.0, 0.13, 16.3, 16.3)  # kg/m, kg m^2
    body_lift: float = 35.0  # kg/m, Y = -Y_uv |u_r| v_r, Z = -Z_uw |u_r| w_r (no moment)
    # fins (pairs)
    fin_area: float = 0.0068  # m^2 per fin (two per pair)
    fin_x: float = -0.70  # m, fin centre of pressure
    fin_cl_alpha: float = 2.4  # 1/rad
    fin_cl_max: float = 0.9  # -, tanh stall
    fin_cd0: float = 0.03  # -, on the fin area
    fin_induced: float = 0.177  # -, 1 / (pi e AR), e = 0.9, AR = 2
    fin_max: float = math.radians(20.0)  # rad, mechanical limit
    fin_tau: float = 0.15  # s, first-order fin servo lag
    fin_rate: float = math.radians(35.0)  # rad/s, fin rate limit
    # propeller
    rpm_max: float = 1525.0  # rpm
    rpm_tau: float = 0.4  # s, shaft speed lag
    rpm_rate: float = 800.0  # rpm/s
    design_rpm: float = 1500.0  # rpm, cruise design point ...
    design_speed: float = 1.50  # m/s ... reached there in straight flight (sets k_T)
    speed_term: float = 0.35  # -, k_Tu |n| u / (k_T n^2) at the design point
    roll_torque: float = 0.15  # N m at the design rpm, reaction torque -k_Q n|n|
    internal_rate: float = 100.0  # Hz, RK4 step

    def added_mass(self) -> np.ndarray:
        """M_A (6x6) [kg, kg m, kg m^2]."""
        A = np.diag(np.asarray(self.added_diag, dtype=float))
        A[1, 5] = A[5, 1] = self.added_sway_yaw
        A[2, 4] = A[4, 2] = self.added_heave_pitch
        return A

    def rigid_mass(self) -> np.ndarray:
        """M_RB (6x6) about the CB origin with the CG at r_g."""
        m = self.mass
        rg = np.asarray(self.r_g, dtype=float)
        S = np.array([[0.0, -rg[2], rg[1]], [rg[2], 0.0, -rg[0]], [-rg[1], rg[0], 0.0]])
        Io = np.diag(self.inertia) - m * S @ S
        return np.block([[m * np.eye(3), -m * S], [m * S, Io]])

    def fin_drag_coef(self) -> float:
        """Straight-flight drag of both fin pairs per u^2 [kg/m] (delta = 0)."""
        return 0.5 * self.rho * 2 * (2 * self.fin_area) * self.fin_cd0

    def thrust_coefs(self) -> tuple[float, float, float]:
        """(k_T [N/(rev/s)^2], k_Tu [N s/m /(rev/s)], k_Q [N m/(rev/s)^2]) from the design point."""
        n0, u0 = self.design_rpm / 60.0, self.design_speed
        drag = self.damping_linear[0] * u0 + (self.damping_quadratic[0] + self.fin_drag_coef()) * u0 * u0
        kT = drag / ((1.0 - self.speed_term) * n0 * n0)
        kTu = self.speed_term * kT * n0 / u0
        return kT, kTu, self.roll_torque / (n0 * n0)


# ------------------------------------------------------------------------------------------- validation
def _finite(name: str, value: Any) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return v


def _scenario(current_ned: Any, buoyancy_excess: Any, fin_damage: Any) -> tuple[float, float, float, float, float]:
    """(c_N, c_E [m/s], Delta B [N], rudder lift factor, stern lift factor); ValueError naming a bad value."""
    try:
        c = [float(v) for v in current_ned]
    except (TypeError, ValueError):
        raise ValueError(f"current_ned must be (north, east) in m/s, got {current_ned!r}") from None
    if len(c) == 3 and c[2] == 0.0:
        c = c[:2]
    if len(c) != 2:
        raise ValueError(f"current_ned must be a horizontal current (north, east) in m/s, got {current_ned!r}")
    if not all(math.isfinite(v) for v in c):
        raise ValueError(f"current_ned must be finite, got {current_ned!r}")
    if math.hypot(*c) > 3.0:
        raise ValueError(f"current_ned {current_ned!r} exceeds 3 m/s (a REMUS cannot make way against it)")
    dB = _finite("buoyancy_excess", buoyancy_excess)
    if abs(dB) > 100.0:
        raise ValueError(f"buoyancy_excess must be within +-100 N, got {buoyancy_excess!r}")
    lift = {"rudder": 1.0, "stern": 1.0}
    if fin_damage is not None:
        if not isinstance(fin_damage, Mapping):
            raise ValueError(f"fin_damage must be a mapping like {{'rudder': 0.4}}, got {fin_damage!r}")
        for k, v in fin_damage.items():
            if k not in lift:
                raise ValueError(f"fin_damage: unknown fin pair {k!r} (known: {', '.join(FINS)})")
            f = _finite(f"fin_damage[{k!r}]", v)
            if not 0.0 <= f <= 1.0:
                raise ValueError(f"fin_damage[{k!r}] must be a lift fraction lost in [0, 1], got {v!r}")
            lift[k] = 1.0 - f
    return c[0], c[1], dB, lift["rudder"], lift["stern"]


def _noise_sigmas(noise: Any) -> dict[str, float]:
    if noise is True:
        return dict(NOISE_DEFAULT)
    if noise is False or noise is None:
        return {k: 0.0 for k in NOISE_DEFAULT}
    if isinstance(noise, Mapping):
        out = dict(NOISE_DEFAULT)
        for k, v in noise.items():
            if k not in out:
                raise ValueError(f"noise: unknown sensor {k!r} (known: {', '.join(NOISE_DEFAULT)})")
            s = _finite(f"noise[{k!r}]", v)
            if s < 0:
                raise ValueError(f"noise[{k!r}] must be >= 0, got {v!r}")
            out[k] = s
        return out
    raise ValueError(f"noise must be True, False or a mapping of sigmas, got {noise!r}")


def _timing(duration: Any, rate: Any) -> tuple[float, float, int]:
    T = _finite("duration", duration)
    fs = _finite("rate", rate)
    if T <= 0:
        raise ValueError(f"duration must be > 0 s, got {duration!r}")
    if fs <= 0 or fs > 1000:
        raise ValueError(f"rate must be in (0, 1000] Hz, got {rate!r}")
    n = int(round(T * fs))
    if n < 2:
        raise ValueError(f"duration {duration!r} s at {rate!r} Hz gives fewer than 2 samples")
    return T, fs, n


# ------------------------------------------------------------------------------------------- dynamics
def _make_rhs(P: PlantParams, cN: float, cE: float, dB: float, kr: float, ks: float) -> Callable[..., list]:
    """The 16-state derivative f(s, dr_cmd, ds_cmd, n_cmd): 13-state + actual rudder, stern [rad], rpm."""
    m = P.mass
    W = m * P.gravity
    B = W + dB
    xg, yg, zg = P.r_g
    Io = P.rigid_mass()[3:, 3:]
    I00, I01, I02, I11, I12, I22 = (float(Io[0, 0]), float(Io[0, 1]), float(Io[0, 2]), float(Io[1, 1]),
                                    float(Io[1, 2]), float(Io[2, 2]))
    a0, a1, a2, a3, a4, a5 = (float(a) for a in P.added_diag)
    a15, a24 = P.added_sway_yaw, P.added_heave_pitch
    Mi = np.linalg.inv(P.rigid_mass() + P.added_mass())
    Minv = tuple(tuple(float(v) for v in row) for row in Mi)
    dl0, dl1, dl2, dl3, dl4, dl5 = (float(v) for v in P.damping_linear)
    dq0, dq1, dq2, dq3, dq4, dq5 = (float(v) for v in P.damping_quadratic)
    ylift = P.body_lift
    hr = 0.5 * P.rho
    Af = 2.0 * P.fin_area  # m^2 per pair
    xf, cla, clmax, cd0, kind = P.fin_x, P.fin_cl_alpha, P.fin_cl_max, P.fin_cd0, P.fin_induced
    ueps2 = _U_EPS * _U_EPS
    kT, kTu, kQ = P.thrust_coefs()
    tf, rf, tn, rn = P.fin_tau, P.fin_rate, P.rpm_tau, P.rpm_rate
    sqrt, tanh = math.sqrt, math.tanh
    M0, M1, M2, M3, M4, M5 = Minv

    def f(s: Sequence[float], dr_c: float, ds_c: float, n_c: float) -> list:
        _, _, _, qw, qx, qy, qz, u, v, w, p, q, r, dr, ds, n = s
        # rotation body -> NED
        R00 = 1 - 2 * (qy * qy + qz * qz)
        R01 = 2 * (qx * qy - qz * qw)
        R02 = 2 * (qx * qz + qy * qw)
        R10 = 2 * (qx * qy + qz * qw)
        R11 = 1 - 2 * (qx * qx + qz * qz)
        R12 = 2 * (qy * qz - qx * qw)
        R20 = 2 * (qx * qz - qy * qw)
        R21 = 2 * (qy * qz + qx * qw)
        R22 = 1 - 2 * (qx * qx + qy * qy)
        # water-relative velocity (constant, horizontal current)
        uc = R00 * cN + R10 * cE
        vc = R01 * cN + R11 * cE
        wc = R02 * cN + R12 * cE
        ur, vr, wr = u - uc, v - vc, w - wc
        # fins: small-angle local flow angle, axial dynamic pressure, lift normal to the body axis, tanh stall
        ue = sqrt(ur * ur + ueps2)
        cl_r = kr * clmax * tanh(cla * (dr + (vr + xf * r) / ue) / clmax)
        cl_s = ks * clmax * tanh(cla * (ds + (wr - xf * q) / ue) / clmax)
        qA = hr * ur * ur * Af
        Yf = -qA * cl_r
        Zf = -qA * cl_s
        Xf = -qA * (2.0 * cd0 + kind * (cl_r * cl_r + cl_s * cl_s))
        # propeller
        nr = n / 60.0
        an = abs(nr)
        T = kT * nr * an - kTu * an * ur
        Kp = -kQ * nr * an
        # per-axis damping + body-lift force
        aur = abs(ur)
        X = Xf + T - (dl0 + dq0 * aur) * ur
        Y = Yf - (dl1 + dq1 * abs(vr) + ylift * aur) * vr
        Z = Zf - (dl2 + dq2 * abs(wr) + ylift * aur) * wr
        K = Kp - (dl3 + dq3 * abs(p)) * p
        Mm = -xf * Zf - (dl4 + dq4 * abs(q)) * q
        N = xf * Yf - (dl5 + dq5 * abs(r)) * r
        # restoring: weight at r_g, buoyancy at the origin
        net = W - B
        X += net * R20
        Y += net * R21
        Z += net * R22
        K += W * (yg * R22 - zg * R21)
        Mm += W * (zg * R20 - xg * R22)
        N += W * (xg * R21 - yg * R20)
        # rigid-body Coriolis/centripetal (Newton-Euler about the origin, earth-relative velocity)
        wxv0, wxv1, wxv2 = q * w - r * v, r * u - p * w, p * v - q * u
        wg0, wg1, wg2 = q * zg - r * yg, r * xg - p * zg, p * yg - q * xg
        X -= m * (wxv0 + q * wg2 - r * wg1)
        Y -= m * (wxv1 + r * wg0 - p * wg2)
        Z -= m * (wxv2 + p * wg1 - q * wg0)
        h0 = I00 * p + I01 * q + I02 * r
        h1 = I01 * p + I11 * q + I12 * r
        h2 = I02 * p + I12 * q + I22 * r
        K -= q * h2 - r * h1 + m * (yg * wxv2 - zg * wxv1)
        Mm -= r * h0 - p * h2 + m * (zg * wxv0 - xg * wxv2)
        N -= p * h1 - q * h0 + m * (xg * wxv1 - yg * wxv0)
        # added-mass Coriolis without the Munk moment: [omega x p1; omega x p2]
        p10, p11, p12 = a0 * ur, a1 * vr + a15 * r, a2 * wr + a24 * q
        p20, p21, p22 = a3 * p, a4 * q + a24 * wr, a5 * r + a15 * vr
        X -= q * p12 - r * p11
        Y -= r * p10 - p * p12
        Z -= p * p11 - q * p10
        K -= q * p22 - r * p21
        Mm -= r * p20 - p * p22
        N -= p * p21 - q * p20
        # M_A nu_r_dot = M_A (nu_dot + [omega x v_c; 0]): move the current term to the right-hand side
        c0, c1, c2 = q * wc - r * vc, r * uc - p * wc, p * vc - q * uc
        X -= a0 * c0
        Y -= a1 * c1
        Z -= a2 * c2
        Mm -= a24 * c2
        N -= a15 * c1
        acc = [Mr[0] * X + Mr[1] * Y + Mr[2] * Z + Mr[3] * K + Mr[4] * Mm + Mr[5] * N for Mr in (M0, M1, M2, M3, M4, M5)]
        # actuators: first-order lag with a rate limit
        ddr = (dr_c - dr) / tf
        dds = (ds_c - ds) / tf
        dn = (n_c - n) / tn
        ddr = rf if ddr > rf else (-rf if ddr < -rf else ddr)
        dds = rf if dds > rf else (-rf if dds < -rf else dds)
        dn = rn if dn > rn else (-rn if dn < -rn else dn)
        return [R00 * u + R01 * v + R02 * w, R10 * u + R11 * v + R12 * w, R20 * u + R21 * v + R22 * w,
                0.5 * (-qx * p - qy * q - qz * r), 0.5 * (qw * p + qy * r - qz * q),
                0.5 * (qw * q - qx * r + qz * p), 0.5 * (qw * r + qx * q - qy * p),
                acc[0], acc[1], acc[2], acc[3], acc[4], acc[5], ddr, dds, dn]

    return f


def _rk4(f: Callable[..., list], s: list, h: float, c: tuple[float, float, float], k: int) -> list:
    """k RK4 steps of size h with commands c held; quaternion renormalised after each step."""
    for _ in range(k):
        k1 = f(s, *c)
        k2 = f([a + 0.5 * h * b for a, b in zip(s, k1)], *c)
        k3 = f([a + 0.5 * h * b for a, b in zip(s, k2)], *c)
        k4 = f([a + h * b for a, b in zip(s, k3)], *c)
        h6 = h / 6.0
        s = [a + h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4) for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4)]
        qn = math.sqrt(s[3] * s[3] + s[4] * s[4] + s[5] * s[5] + s[6] * s[6])
        s[3], s[4], s[5], s[6] = s[3] / qn, s[4] / qn, s[5] / qn, s[6] / qn
    return s


def _quat(phi: float, theta: float, psi: float) -> list:
    cr, sr = math.cos(phi / 2), math.sin(phi / 2)
    cp, sp = math.cos(theta / 2), math.sin(theta / 2)
    cy, sy = math.cos(psi / 2), math.sin(psi / 2)
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy]


def _euler(q: Sequence[float]) -> tuple[float, float, float]:
    w, x, y, z = q
    return (math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)),
            math.asin(max(-1.0, min(1.0, 2 * (w * y - x * z)))),
            math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def steady_speed(rpm: float, params: PlantParams | None = None) -> float:
    """Straight-flight steady speed [m/s] in still water at ``rpm`` (fins at zero): the positive root of
    k_T n^2 - k_Tu n u = D_l u + (D_q + fin drag) u^2."""
    P = params or PlantParams()
    kT, kTu, _ = P.thrust_coefs()
    n = abs(float(rpm)) / 60.0
    a = P.damping_quadratic[0] + P.fin_drag_coef()
    b = P.damping_linear[0] + kTu * n
    c = -kT * n * n
    return float((-b + math.sqrt(b * b - 4 * a * c)) / (2 * a))


def _initial(x0: Any, depth: float = 0.0, heading: float = 0.0, speed: float = 0.0, rpm: float = 0.0) -> list:
    if x0 is not None:
        x = [float(v) for v in np.asarray(x0, dtype=float).ravel()]
        if len(x) != 13 or not all(math.isfinite(v) for v in x):
            raise ValueError(f"x0 must be 13 finite numbers (NED/FRD state), got {x0!r}")
        return x + [0.0, 0.0, rpm]
    return [0.0, 0.0, depth] + _quat(0.0, 0.0, heading) + [speed, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, rpm]


def open_loop(u_cmd: Any, duration: float, rate: float = 50.0, *, x0: Any = None, actuators0: Any = None,
              current_ned: Sequence[float] = (0.0, 0.0), buoyancy_excess: float = 0.0,
              fin_damage: Mapping[str, float] | None = None, params: PlantParams | None = None) -> dict[str, Any]:
    """Open-loop run (no autopilot, no noise): true states ``X`` (N, 13), actual actuators ``A`` (N, 3:
    rudder, stern [rad], rpm) and time ``t`` [s] at ``rate`` [Hz].

    ``u_cmd``: constant commands (3,) [rad, rad, rpm], or a callable t -> (3,). ``x0`` (13,) defaults to rest
    at the origin; ``actuators0`` (3,) the initial actual fins/rpm (default: the first command)."""
    P = params or PlantParams()
    cN, cE, dB, kr, ks = _scenario(current_ned, buoyancy_excess, fin_damage)
    T, fs, N = _timing(duration, rate)
    cmd = u_cmd if callable(u_cmd) else (lambda t, c=tuple(float(v) for v in u_cmd): c)
    c0 = _clip_cmd(cmd(0.0), P)
    s = _initial(x0)
    s[13:16] = list(c0) if actuators0 is None else [float(v) for v in actuators0]
    f = _make_rhs(P, cN, cE, dB, kr, ks)
    dt = 1.0 / fs
    sub = max(1, int(math.ceil(P.internal_rate / fs - 1e-9)))
    X = np.empty((N, 13))
    A = np.empty((N, 3))
    for k in range(N):
        X[k] = s[:13]
        A[k] = s[13:]
        s = _rk4(f, s, dt / sub, _clip_cmd(cmd(k * dt), P), sub)
    return {"t": np.arange(N) * dt, "X": X, "A": A, "dt": dt}


def _clip_cmd(c: Sequence[float], P: PlantParams) -> tuple[float, float, float]:
    d = P.fin_max
    return (min(d, max(-d, float(c[0]))), min(d, max(-d, float(c[1]))),
            min(P.rpm_max, max(-P.rpm_max, float(c[2]))))


# ------------------------------------------------------------------------------------------- autopilot
@dataclasses.dataclass(frozen=True)
class Autopilot:
    """Gains of the plant's own autopilot (rad, m, s)."""

    k_psi: float = 1.2  # rad rudder / rad heading error
    ki_psi: float = 0.02  # 1/s
    kd_r: float = 1.5  # rad rudder / (rad/s) yaw rate
    rudder_max: float = math.radians(15.0)
    k_z: float = 0.12  # rad pitch / m depth error
    ki_z: float = 0.004  # rad / (m s)
    kd_z: float = 0.35  # rad / (m/s) depth rate
    pitch_max: float = math.radians(20.0)
    k_theta: float = 1.6  # rad stern / rad pitch error
    ki_theta: float = 0.15  # 1/s
    kd_q: float = 1.4  # rad stern / (rad/s)
    stern_max: float = math.radians(15.0)


def _schedule(rng: np.random.Generator, duration: float) -> tuple[dict[str, float], list[tuple[float, str, float]]]:
    """Seeded manoeuvre plan: initial (heading rad, depth m, rpm) and events (t [s], kind, value)."""
    init = {"heading": float(rng.uniform(-math.pi, math.pi)), "depth": float(rng.uniform(4.0, 12.0)),
            "rpm": float(rng.uniform(1200.0, 1500.0))}
    ev: list[tuple[float, str, float]] = []
    t = float(rng.uniform(8.0, 15.0))
    psi, z = init["heading"], init["depth"]
    while t < duration:
        kind = str(rng.choice(["heading", "depth", "rpm"], p=[0.40, 0.30, 0.30]))
        if kind == "heading":
            psi = psi + float(rng.choice([-1.0, 1.0])) * math.radians(float(rng.uniform(30.0, 90.0)))
            ev.append((t, kind, psi))
        elif kind == "depth":
            znew = z
            while abs(znew - z) < 2.0:
                znew = float(rng.uniform(2.0, 15.0))
            z = znew
            ev.append((t, kind, z))
        else:
            ev.append((t, kind, float(rng.uniform(1000.0, 1500.0))))
        t += float(rng.uniform(18.0, 35.0))
    return init, ev


def _multisine(rng: np.random.Generator, freqs: Sequence[float], amp: float) -> Callable[[float], float]:
    ph = rng.uniform(0.0, 2 * math.pi, len(freqs))
    w = [2 * math.pi * fr for fr in freqs]
    a = amp / math.sqrt(len(freqs))

    def d(t: float) -> float:
        return a * sum(math.sin(wi * t + pi) for wi, pi in zip(w, ph))

    return d


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def simulate(duration: float = 300.0, rate: float = 50.0, seed: int = 0, current_ned: Sequence[float] = (0.0, 0.0),
             buoyancy_excess: float = 0.0, fin_damage: Mapping[str, float] | None = None, noise: Any = True, *,
             dither_deg: float = 2.0, rpm_dither: float = 25.0,
             initial: Mapping[str, float] | None = None, events: Sequence[tuple[float, str, float]] | None = None,
             params: PlantParams | None = None, autopilot: Autopilot | None = None) -> dict[str, Any]:
    """Closed-loop REMUS run with the seeded manoeuvre plan: a log of ``duration`` [s] at ``rate`` [Hz].

    Returns ``X`` (N, 13) measured NED/FRD state (the columns of
    :data:`sixdof.identify.marine_logs.MARINE_STATE_COLUMNS`), ``U`` (N, 3) *commanded* rudder [rad], stern
    [rad], propeller [rpm] (``U[k]`` is held over [t_k, t_k+1)), ``t`` [s], ``dt`` [s] and ``truth``: true
    states ``X``, actual actuators ``actuators`` (N, 3), ``setpoints`` (N, 3: heading rad, depth m, rpm), the
    plan (``initial``, ``events``), the scenario (``current_ned`` (3,), ``buoyancy_excess`` = sixdof's
    ``buoyancy_offset`` [N], ``fin_damage``, ``fin_lift_factor`` [rudder, stern] = sixdof's
    ``fin_effectiveness`` relative to a clean plant), ``noise`` sigmas, ``seed`` and ``params``.

    ``initial`` {"heading" rad, "depth" m, "rpm"} and ``events`` [(t s, "heading" rad | "depth" m | "rpm",
    value)] replace the seeded plan; ``dither_deg`` / ``rpm_dither`` scale the excitation (0: none).
    """
    P = params or PlantParams()
    ap = autopilot or Autopilot()
    cN, cE, dB, kr, ks = _scenario(current_ned, buoyancy_excess, fin_damage)
    T, fs, N = _timing(duration, rate)
    sig = _noise_sigmas(noise)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"seed must be an int, got {seed!r}")
    dith = _finite("dither_deg", dither_deg)
    rdith = _finite("rpm_dither", rpm_dither)
    ss = np.random.SeedSequence(int(seed))
    r_plan, r_dither, r_noise = (np.random.default_rng(s) for s in ss.spawn(3))
    init, ev = _schedule(r_plan, T)
    if initial is not None:
        init = {**init, **{k: float(v) for k, v in initial.items()}}
    if events is not None:
        ev = sorted((float(t), str(k), float(v)) for t, k, v in events)
        for _, kind, _ in ev:
            if kind not in ("heading", "depth", "rpm"):
                raise ValueError(f"events: unknown kind {kind!r} (heading, depth, rpm)")
    d_r = _multisine(r_dither, (0.061, 0.127, 0.233, 0.389, 0.61, 0.97), math.radians(dith))
    d_s = _multisine(r_dither, (0.083, 0.151, 0.271, 0.443, 0.71, 1.09), math.radians(dith))
    d_n = _multisine(r_dither, (0.037, 0.19), rdith)
    # pre-drawn white noise (its own stream: the plan does not depend on the noise switch)
    npos = r_noise.standard_normal((N, 3)) * sig["position"]
    natt = r_noise.standard_normal((N, 3)) * math.radians(sig["attitude_deg"])
    ndvl = r_noise.standard_normal((N, 3)) * sig["dvl"]
    nrat = r_noise.standard_normal((N, 3)) * sig["rates"]

    f = _make_rhs(P, cN, cE, dB, kr, ks)
    dt = 1.0 / fs
    sub = max(1, int(math.ceil(P.internal_rate / fs - 1e-9)))
    h = dt / sub
    u0 = steady_speed(init["rpm"], P)
    s = _initial(None, init["depth"], init["heading"], u0, init["rpm"])
    cpsi, spsi = math.cos(init["heading"]), math.sin(init["heading"])
    s[7] += cpsi * cN + spsi * cE  # start at cruise through the water: earth-relative = relative + current
    s[8] += -spsi * cN + cpsi * cE
    psi_c, z_c, n_c = init["heading"], init["depth"], init["rpm"]
    I_psi = I_z = I_th = 0.0
    X = np.empty((N, 13))
    Xt = np.empty((N, 13))
    U = np.empty((N, 3))
    Aact = np.empty((N, 3))
    SP = np.empty((N, 3))
    j = 0
    for k in range(N):
        t = k * dt
        while j < len(ev) and ev[j][0] <= t:
            _, kind, val = ev[j]
            if kind == "heading":
                psi_c = val
            elif kind == "depth":
                z_c = val
            else:
                n_c = val
            j += 1
        # measurement
        qw, qx, qy, qz = s[3:7]
        ex, ey, ez = natt[k]
        mq = [qw - 0.5 * (qx * ex + qy * ey + qz * ez), qx + 0.5 * (qw * ex + qy * ez - qz * ey),
              qy + 0.5 * (qw * ey - qx * ez + qz * ex), qz + 0.5 * (qw * ez + qx * ey - qy * ex)]
        qn = math.sqrt(sum(c * c for c in mq))
        mq = [c / qn for c in mq]
        meas = [s[0] + npos[k, 0], s[1] + npos[k, 1], s[2] + npos[k, 2], *mq,
                s[7] + ndvl[k, 0], s[8] + ndvl[k, 1], s[9] + ndvl[k, 2],
                s[10] + nrat[k, 0], s[11] + nrat[k, 1], s[12] + nrat[k, 2]]
        X[k] = meas
        Xt[k] = s[:13]
        Aact[k] = s[13:]
        SP[k] = (psi_c, z_c, n_c)
        # autopilot on the measured state
        phi, th, psi = _euler(mq)
        mw, mx, my, mz = mq
        zdot = (2 * (mx * mz - my * mw) * meas[7] + 2 * (my * mz + mx * mw) * meas[8]
                + (1 - 2 * (mx * mx + my * my)) * meas[9])
        e_psi = _wrap(psi_c - psi)
        dr_pid = ap.k_psi * e_psi + ap.ki_psi * I_psi - ap.kd_r * meas[12]
        if abs(dr_pid) < ap.rudder_max:
            I_psi = max(-0.3, min(0.3, I_psi + e_psi * dt))
        dr_pid = max(-ap.rudder_max, min(ap.rudder_max, dr_pid))
        e_z = z_c - meas[2]
        th_c = -(ap.k_z * e_z + ap.ki_z * I_z) + ap.kd_z * zdot
        if abs(th_c) < ap.pitch_max:
            I_z = max(-20.0, min(20.0, I_z + e_z * dt))
        th_c = max(-ap.pitch_max, min(ap.pitch_max, th_c))
        e_th = th - th_c
        ds_pid = ap.k_theta * e_th + ap.ki_theta * I_th + ap.kd_q * meas[11]
        if abs(ds_pid) < ap.stern_max:
            I_th = max(-0.5, min(0.5, I_th + e_th * dt))
        ds_pid = max(-ap.stern_max, min(ap.stern_max, ds_pid))
        c = _clip_cmd((dr_pid + d_r(t), ds_pid + d_s(t), n_c + d_n(t)), P)
        U[k] = c
        s = _rk4(f, s, h, c, sub)
    truth = {
        "X": Xt, "actuators": Aact, "setpoints": SP, "initial": init, "events": ev,
        "current_ned": [cN, cE, 0.0], "buoyancy_excess": dB, "buoyancy_offset": dB,
        "fin_damage": dict(fin_damage or {}), "fin_lift_factor": [kr, ks], "noise": sig, "seed": int(seed),
        "params": dataclasses.asdict(P), "autopilot": dataclasses.asdict(ap),
        "dither_deg": dith, "rpm_dither": rdith,
    }
    return {"X": X, "U": U, "t": np.arange(N) * dt, "dt": dt, "truth": truth}


# ------------------------------------------------------------------------------------------- logs
def _jsonable(o: Any) -> Any:
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    return o


def write_log(path: str | Path, *, truth_file: bool = True, **simulate_kwargs: Any) -> Path:
    """Simulate (:func:`simulate` keyword arguments) and write the log at ``path`` (.csv or .parquet) in the
    project schema (:func:`sixdof.identify.marine_logs.marine_log` + :func:`sixdof.identify.csvlog.write_csv_log`;
    sidecar ``<file>.json`` with units and vehicle "auv" only). The truth (scenario, parameters, plan; no
    arrays) goes to ``<stem>.truth.json`` unless ``truth_file`` is False (not read by the identification).
    Returns the log path."""
    from sixdof.identify.csvlog import write_csv_log
    from sixdof.identify.marine_logs import marine_log

    p = Path(path)
    res = simulate(**simulate_kwargs)
    log = marine_log(res["X"], res["U"], res["dt"], "auv", source=p.name)
    write_csv_log(log, p)
    if truth_file:
        tr = {k: v for k, v in res["truth"].items() if k not in ("X", "actuators", "setpoints")}
        tr["plant"] = __name__
        tr["duration_s"] = float(len(res["t"]) * res["dt"])
        tr["rate_hz"] = 1.0 / res["dt"]
        p.with_name(p.stem + ".truth.json").write_text(json.dumps(_jsonable(tr), indent=2))
    return p


# ------------------------------------------------------------------------------------------- figures
def plant_figures(params: PlantParams | None = None, rate: float = 50.0) -> dict[str, float]:
    """Open-loop figures of the plant: straight speed at 1500 rpm [m/s], steady turning diameter at 10 deg
    rudder and 1500 rpm [m], steady and extreme pitch [deg] after a +5 deg stern-plane step from cruise
    (positive stern = nose down, so both are negative), and the steady roll at 1500 rpm [deg]."""
    P = params or PlantParams()
    u0 = steady_speed(1500.0, P)
    x0 = [0.0, 0.0, 50.0, 1.0, 0.0, 0.0, 0.0, u0, 0.0, 0.0, 0.0, 0.0, 0.0]
    st = open_loop((0.0, 0.0, 1500.0), 60.0, rate, x0=x0, params=P)
    turn = open_loop((math.radians(10.0), 0.0, 1500.0), 150.0, rate, x0=x0, params=P)
    xe = turn["X"][-1]
    V = math.hypot(xe[7], xe[8])
    pitch = open_loop((0.0, math.radians(5.0), 1500.0), 40.0, rate, x0=[0, 0, 200.0] + x0[3:], params=P)
    th = np.array([_euler(x[3:7])[1] for x in pitch["X"]])
    return {"speed_1500rpm_mps": float(st["X"][-1, 7]), "steady_speed_formula_mps": u0,
            "turn_diameter_10deg_m": float(2.0 * V / xe[12]), "turn_rate_10deg_degps": math.degrees(xe[12]),
            "turn_speed_mps": V, "pitch_5deg_stern_steady_deg": math.degrees(float(np.mean(th[-250:]))),
            "pitch_5deg_stern_extreme_deg": math.degrees(float(th.min())),
            "roll_1500rpm_deg": math.degrees(_euler(st["X"][-1, 3:7])[0])}


# ------------------------------------------------------------------------------------------- CLI
def _parse_damage(text: str) -> dict[str, float]:
    out = {}
    for part in text.split(","):
        if not part.strip():
            continue
        if "=" not in part:
            raise ValueError(f"--fin-damage: expected PAIR=FRACTION (e.g. rudder=0.4), got {part!r}")
        k, v = part.split("=", 1)
        out[k.strip()] = float(v)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sixdof.benchmarks.plants.remus_independent",
                                 description="Write REMUS logs from the independent plant (project CSV schema).")
    ap.add_argument("--out", required=True, help="output directory")
    ap.add_argument("--seed", type=int, default=0, help="first seed (default 0)")
    ap.add_argument("--count", type=int, default=1, help="number of logs, seeds seed..seed+count-1")
    ap.add_argument("--duration", type=float, default=300.0, help="s (default 300)")
    ap.add_argument("--rate", type=float, default=50.0, help="Hz (default 50)")
    ap.add_argument("--current", default="0,0", help="N,E current in m/s (default 0,0)")
    ap.add_argument("--buoyancy-excess", type=float, default=0.0, help="Delta B = B - W [N], + = rises")
    ap.add_argument("--fin-damage", default="", help="e.g. rudder=0.4,stern=0.2 (fraction of lift lost)")
    ap.add_argument("--no-noise", action="store_true", help="no sensor noise")
    ap.add_argument("--name", default="remus", help="file name prefix (default remus)")
    ap.add_argument("--figures", action="store_true", help="also print the open-loop plant figures")
    a = ap.parse_args(argv)
    try:
        cur = tuple(float(v) for v in a.current.split(","))
        dmg = _parse_damage(a.fin_damage) or None
        if a.count < 1:
            raise ValueError(f"--count must be >= 1, got {a.count}")
        out = Path(a.out)
        out.mkdir(parents=True, exist_ok=True)
        for s in range(a.seed, a.seed + a.count):
            t0 = time.perf_counter()
            p = write_log(out / f"{a.name}_s{s}.csv", duration=a.duration, rate=a.rate, seed=s, current_ned=cur,
                          buoyancy_excess=a.buoyancy_excess, fin_damage=dmg, noise=not a.no_noise)
            print(f"{p}  ({time.perf_counter() - t0:.1f} s)")
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if a.figures:
        for k, v in plant_figures().items():
            print(f"{k}: {v:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

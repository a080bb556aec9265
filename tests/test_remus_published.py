"""REMUS 100 open-loop manoeuvres (sixdof.dynamics.auv, JAX backend) against published REMUS figures.

Sources (what each test compares with):

* Prestero, T. (2001), "Verification of a six-degree of freedom simulation model for the REMUS autonomous
  underwater vehicle", MSc thesis MIT/WHOI: sea trial at the cruise speed 1.54 m/s (Table 8.1), rudder
  step 4 deg, yaw rate "approximately 10 degrees/second" (Sec. 7.5.1). The thesis text itself could not be
  read here; the figures are as quoted in public code (robomodel, validation/remus100.py). They agree with
  Prestero's own field-tuned coefficient set (Table 8.2 / App. C, as published in Hall & Anstee 2011 and
  the public REMUS.m ports), which gives 10.05 deg/s in that manoeuvre (checked below). His vehicle is the
  1.33 m, 0.191 m REMUS; our default is Fossen's 1.6 m, 0.19 m REMUS 100, so the turn is compared (a) with
  the same model built on Prestero's hull (:func:`sixdof.dynamics.auv.hull_params`) and (b) for the
  default hull in hull lengths (r L / U, the usual non-dimensional turn rate).
* Sgarioto (2006, DSTO) linear REMUS coefficients, "revised values of some linear coefficients are due to
  Fodrea" (Fodrea 2002, NPS thesis, identified from REMUS field data), as published in Hall & Anstee (2011,
  "Trim calculation methods for a dynamical model of the REMUS 100 AUV", DSTO) and public code: small-rudder
  yaw-rate gain and the steady pitch under a stern-plane step.
* Fossen, MSS remus100.m (calibrated to Allen, Vorus & Prestero 2000): 2.5 m/s at 1525 rpm.

Not found: a measured open-loop stern-plane step (pitch/depth rate) of the real vehicle; the pitch test
compares with the two published field-derived models instead, with a wide band (they disagree with each
other on the sign of the heave-velocity pitch moment M_w). Also not found: the propeller rpm of Prestero's
1.54 m/s trials (his model uses a fixed thrust); our propeller (Fossen/Allen) needs about 925 rpm for 1.54
m/s, and 1500 rpm gives 2.5 m/s, so the manoeuvres below run at the rpm that gives the published speed.

Findings: with the full Munk moment the model turns like the sea trial (-15 % on Prestero's hull);
without it (``munk_moment_scale`` 0, i.e. Fossen's C_A) it turns 2-3x too slowly, so a simulator that turns
4x wider than ours at 10 deg rudder is the outlier, not ours. In pitch our model is at the stiff end
(about 1.8x the field-derived models' steady pitch at 1.54 m/s).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os

import numpy as np
import pytest

os.environ.setdefault("JAX_ENABLE_X64", "1")
jax = pytest.importorskip("jax")
jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402
from scipy.optimize import brentq  # noqa: E402

from sixdof.dynamics import auv, marine  # noqa: E402
from sixdof.dynamics.rotations import quat_to_euler, quat_to_rotmat  # noqa: E402

U_TRIAL = 1.54  # m/s, Prestero 2001 Table 8.1 (sea-trial cruise speed)
RUDDER_TRIAL = math.radians(4.0)  # rad, Prestero 2001 Sec. 7.5.1
R_TRIAL = math.radians(10.0)  # rad/s, "approximately 10 degrees/second", Prestero 2001 Sec. 7.5.1
L_PRESTERO, D_PRESTERO = 1.33, 0.191  # m, Prestero's REMUS hull (Sgarioto's file: L = 1.3327, d = 0.191)
DT, SAMPLE, N_SAMPLES = 0.05, 20, 90  # s, steps per 1 s sample, 90 s runs


# ----------------------------------------------------------------------------------------------- helpers
@jax.jit
def _run(x0, u, params):
    """States every 1 s (N_SAMPLES, 13) over 90 s, controls held (one compiled scan; params traced)."""
    c = auv.auv_constants(params)

    def inner(x, _):
        return auv.auv_step(x, u, params, DT, consts=c, check=False), None

    def outer(x, _):
        x = jax.lax.scan(inner, x, None, length=SAMPLE)[0]
        return x, x

    return jax.lax.scan(outer, x0, None, length=N_SAMPLES)[1]


def cruise_rpm(p: auv.AUVParams, speed: float = U_TRIAL) -> float:
    """Propeller rpm whose thrust balances the drag at ``speed`` straight and level (surge row of the model)."""
    x = marine.make_state((0, 0, 20.0), nu=(speed, 0, 0, 0, 0, 0))
    return brentq(lambda n: float(auv.auv_derivative(x, np.array([0.0, 0.0, n]), p)[7]), 1.0, p.n_max, xtol=1e-9)


@functools.lru_cache(maxsize=None)
def manoeuvre(hull: str, rudder: float, stern: float, munk: float | None = None, max_rpm: bool = False):
    """Open-loop step from straight flight at the trial speed (or n_max from 2.5 m/s): (params, states every
    1 s over 90 s)."""
    p = auv.remus100() if hull == "default" else auv.hull_params(L_PRESTERO, D_PRESTERO)
    if munk is not None:
        p = dataclasses.replace(p, effects={"munk_moment_scale": munk})
    n, speed = (p.n_max, 2.5) if max_rpm else (cruise_rpm(p), U_TRIAL)
    x0 = marine.make_state((0, 0, 20.0), nu=(speed, 0, 0, 0, 0, 0))
    xs = np.asarray(_run(jnp.asarray(x0), jnp.array([rudder, stern, n]), p))
    return p, xs


def steady_turn(hull: str, rudder: float, munk: float | None = None) -> tuple[float, float, float]:
    """(|r| rad/s, speed m/s, lateral extent of the track in the last 30 s m: the turning diameter when those
    30 s cover at least half a circle) in steady turning (r steady within 1 % over the last 30 s)."""
    _, xs = manoeuvre(hull, rudder, 0.0, munk)
    r = xs[-30:, 12]
    assert np.ptp(r) < 0.01 * abs(r[-1]), "turn not steady"
    U = float(np.linalg.norm(xs[-1, 7:10]))
    diameter = float(np.ptp(xs[-30:, 1]))  # 30 s cover more than half a circle at these rates
    return abs(float(r[-1])), U, diameter


def pitch_deg(xs: np.ndarray) -> np.ndarray:
    return np.degrees([float(quat_to_euler(x[3:7])[1]) for x in xs])


# --- Prestero's field-tuned coefficients (kg, m, s; Prestero 2001 Tables 4.2/4.3/8.2, App. C; delta_r > 0
# turns to port in his signs, magnitudes compared) and Sgarioto/Fodrea's linear coefficients at U0 = 1.54 m/s
P_M, P_IZZ = 299.0 / 9.81, 3.45  # kg (W = 299 N), kg m^2
P_YVDOT, P_YRDOT, P_NVDOT, P_NRDOT = -35.5, 1.93, 1.93, -4.88
P_Y = dict(vv=-1310.0, rr=0.632, uv=-28.6, ur=5.22, uudr=9.64)  # Y_v|v| ... Y_uu delta_r
P_N = dict(vv=-3.18, rr=-94.0, uv=-24.0, ur=-2.0, uudr=-6.15)  # N_v|v| ... N_uu delta_r
RHO_S, CLA_S, SFIN_S, XFIN_S, D_S, CYDB_S, ZG_S = 1030.0, 3.12, 0.00665, -0.6827, 0.191, 1.2, 0.0196


def prestero_turn_rate(rudder: float, U: float = U_TRIAL) -> float:
    """Steady |r| [rad/s] of Prestero's sway-yaw equations at constant surge speed U."""
    A = np.array([[P_M - P_YVDOT, -P_YRDOT], [-P_NVDOT, P_IZZ - P_NRDOT]])

    def f(_t, s):
        v, r = s
        Y = P_Y["vv"] * v * abs(v) + P_Y["rr"] * r * abs(r) + P_Y["uv"] * U * v + (P_Y["ur"] - P_M) * U * r \
            + P_Y["uudr"] * U * U * rudder
        N = P_N["vv"] * v * abs(v) + P_N["rr"] * r * abs(r) + P_N["uv"] * U * v + P_N["ur"] * U * r \
            + P_N["uudr"] * U * U * rudder
        return np.linalg.solve(A, [Y, N])

    sol = solve_ivp(f, (0.0, 60.0), [0.0, 0.0], max_step=0.05, rtol=1e-8)
    return abs(float(sol.y[1, -1]))


def sgarioto_linear(U0: float = U_TRIAL) -> dict[str, float]:
    """Sgarioto (2006) linear steering and diving derivatives at U0 [SI] (Fodrea's revised N_v, Y_r, M_w,
    rudder = stern-plane formula / 3.5; Hall & Anstee 2011)."""
    k = RHO_S * CLA_S * SFIN_S
    Zw = -15.7 - 0.5 * RHO_S * D_S**2 * CYDB_S * U0 - 0.5 * k * U0  # cross-flow + body lift + fin lift
    Mq = -2.16 + 1.93 * U0 - 0.5 * k * XFIN_S**2 * U0
    return dict(Yv=Zw, Yr=2.2, Nv=-4.47, Nr=Mq, Ydr=k * U0**2 / 3.5, Ndr=k * XFIN_S * U0**2 / 3.5,
                Zw=Zw, Mw=-9.3, Zds=-k * U0**2, Mds=k * XFIN_S * U0**2, m=P_M, U0=U0)


# ----------------------------------------------------------------------------------------------- speed
def test_speed_at_max_rpm_matches_fossen_allen_calibration():
    """Fossen MSS remus100.m (Allen et al. 2000 data): 2.5 m/s at 1525 rpm; tolerance 0.1 m/s (4 %)."""
    p = auv.remus100()

    def surge(U):
        x = marine.make_state((0, 0, 20.0), nu=(U, 0, 0, 0, 0, 0))
        return float(auv.auv_derivative(x, np.array([0.0, 0.0, 1525.0]), p)[7])

    assert brentq(surge, 0.5, 5.0) == pytest.approx(2.5, abs=0.1)
    # the trial speed 1.54 m/s needs well below 1500 rpm with this propeller (see the module docstring)
    assert cruise_rpm(p) < 0.8 * 1500.0


# ----------------------------------------------------------------------------------------------- turning
def test_prestero_coefficients_reproduce_the_quoted_sea_trial_turn_rate():
    """Consistency of the quoted field figure: Prestero's field-tuned model gives it within 10 %."""
    assert prestero_turn_rate(RUDDER_TRIAL) == pytest.approx(R_TRIAL, rel=0.10)


def test_turn_rate_at_4deg_rudder_matches_prestero_sea_trial():
    """Our model on Prestero's 1.33 m hull at 1.54 m/s, 4 deg rudder: |r| and the turning diameter 2 U / r
    (17.6 m) within 25 % of the sea trial (figure read from a time series, 'approximately')."""
    r, U, diameter = steady_turn("prestero", RUDDER_TRIAL)
    assert r == pytest.approx(R_TRIAL, rel=0.25)
    assert diameter == pytest.approx(2 * U_TRIAL / R_TRIAL, rel=0.25)
    assert diameter == pytest.approx(2 * U / r, rel=0.02)  # the track is the circle of the steady rates


def test_default_remus100_turn_rate_in_hull_lengths():
    """The default 1.6 m REMUS 100 (Fossen's geometry): the non-dimensional turn rate r L / U at 4 deg rudder
    within 30 % of the sea trial's (25 % field figure + the longer hull with the same fins, which is not
    geometrically similar)."""
    p = auv.remus100()
    r, U, _ = steady_turn("default", RUDDER_TRIAL)
    assert r * p.length / U == pytest.approx(R_TRIAL * L_PRESTERO / U_TRIAL, rel=0.30)


def test_without_the_munk_moment_the_turn_is_far_below_the_sea_trial():
    """munk_moment_scale 0 (Fossen's C_A, the simplified models): less than half the measured turn rate;
    the turn rate grows monotonically with the Munk moment (it reduces the directional stability)."""
    rates = [steady_turn("prestero", RUDDER_TRIAL, munk)[0] for munk in (0.0, 0.5)]
    rates.append(steady_turn("prestero", RUDDER_TRIAL)[0])
    assert rates[0] < 0.5 * R_TRIAL
    assert rates[0] < rates[1] < rates[2]


def test_small_rudder_yaw_rate_gain_matches_field_identified_linear_model():
    """Steady r / delta_r at 1 deg rudder, 1.54 m/s, Prestero's hull, within 30 % of Sgarioto/Fodrea's linear
    model (identified from field data; ours is nonlinear and the hull a spheroid)."""
    c = sgarioto_linear()
    Yr = c["Yr"] - c["m"] * c["U0"]  # Y_v v + (Y_r - m U0) r = -Y_dr delta,  N_v v + N_r r = -N_dr delta
    gain = abs((c["Nv"] * c["Ydr"] - c["Yv"] * c["Ndr"]) / (c["Yv"] * c["Nr"] - Yr * c["Nv"]))
    d = math.radians(1.0)
    r, _, _ = steady_turn("prestero", d)
    assert r / d == pytest.approx(gain, rel=0.30)


# ----------------------------------------------------------------------------------------------- pitch
def test_stern_plane_step_pitch_at_trial_speed():
    """5 deg stern planes at 1.54 m/s, default REMUS 100: the vehicle settles nose-down in a steady dive
    (no loop), diving at U sin(-gamma) with gamma the flight-path angle; the steady pitch is within a
    factor 2 of Sgarioto/Fodrea's linear model (straight dive: Z_w w + Z_ds delta = 0, z_g W sin(theta) =
    M_w w + M_ds delta), the only published field-derived figure found (no measured step)."""
    _, xs = manoeuvre("default", 0.0, math.radians(5.0))
    theta = pitch_deg(xs)
    assert np.ptp(theta[-10:]) < 0.05 and theta[-1] < 0.0 and abs(theta[-1]) < 60.0
    zdot = np.diff(xs[-11:, 2]).mean()  # m/s, 1 s samples
    assert zdot > 0.0  # dives
    assert zdot == pytest.approx((np.asarray(quat_to_rotmat(xs[-1, 3:7])) @ xs[-1, 7:10])[2], rel=0.01)
    c = sgarioto_linear()
    d = math.radians(5.0)
    w = -c["Zds"] * d / c["Zw"]
    theta_lin = math.degrees(math.asin((c["Mw"] * w + c["Mds"] * d) / (ZG_S * P_M * 9.81)))
    assert theta_lin < 0.0
    assert 0.5 < theta[-1] / theta_lin < 2.0


def test_stern_plane_step_at_max_speed_has_no_pitch_equilibrium():
    """At 2.5 m/s the published stern-plane moment (Prestero eq. 4.45 / Sgarioto M_ds = rho c_La S_fin x_fin
    U^2) for 5 deg, reduced by Fodrea's stabilising M_w w (scaled with U), exceeds the largest hydrostatic
    moment z_g W (by 5 %; with M_w held at its 1.54 m/s value by 17 %): no
    pitch equilibrium exists, so the vehicle pitches past 60 deg (a model settling near 15 deg there has a
    much weaker stern plane). Ours does the same at n_max."""
    c = sgarioto_linear(2.5)
    d = math.radians(5.0)
    w = -c["Zds"] * d / c["Zw"]
    assert abs(c["Mw"] * 2.5 / U_TRIAL * w + c["Mds"] * d) > ZG_S * P_M * 9.81
    _, xs = manoeuvre("default", 0.0, math.radians(5.0), max_rpm=True)
    assert np.min(pitch_deg(xs[:30])) < -60.0

"""REMUS 100 AUV: 6-DoF Fossen model of a torpedo-shaped vehicle with rudder, stern planes and propeller.

NED world, FRD body, origin CO at the hull centre (centre of buoyancy CB). Equations of motion (Fossen 2021,
eq. 10.1 with eq. 3.63, 6.43 and 4.6), assembled by :func:`sixdof.dynamics.marine.marine_derivative`::

    M_RB nu_dot + C_RB(nu) nu + M_A nu_r_dot + C_A(nu_r) nu_r + D(nu_r) nu_r + g(eta) = tau_fins + tau_prop
    nu_r = nu - [R(q)^T v_c^n, 0, 0, 0]

* ``M_RB``: spheroid of mass m about the CO with the CG at ``r_g`` (Fossen eq. 3.44); ``M_A``: Lamb's
  k-factors for a prolate spheroid (Fossen 2021 Sec. 8.4.2, Imlay 1961); ``C_A`` from Theorem 3.2 keeps the
  full (destabilising) Munk moment. Fossen's remus100 zeroes those C_A entries and uses calibrated fin lift
  coefficients 0.5/0.7 per rad; with the Munk moment kept we use Prestero's fin lift slope 3.12 per rad
  and the local angle of attack, which damp it: the straight cruise is dynamically stable (see below).
  The Munk part of C_A (:func:`munk_coupling`) is scaled by the ``munk_moment_scale`` effect (1 = full, 0 =
  Fossen's remus100). Checked against the published REMUS field figures in tests/test_remus_published.py
  (Prestero 2001 sea trial: about 10 deg/s at 4 deg rudder and 1.54 m/s; this model with Prestero's 1.33 m
  hull: 8.5 deg/s, the default 1.6 m hull: 6.6 deg/s; without the Munk moment it turns 2-3x slower).
* ``D(nu_r) nu_r`` (hull, all dissipative or work-free by construction):
  low-speed linear damping ``D_lin`` (Fossen's time constants; surge/sway/heave fade as exp(-3 U_r)),
  quadratic roll damping (Prestero), hull lift and drag at the centre of pressure (Fossen's forceLiftDrag,
  Beard & McLain 2012: parasitic C_D0 calibrated to Allen et al. 2000, lift perpendicular to the local
  relative velocity) and the cross-flow drag integral ``-1/2 rho C_dc D |v_perp(x)| v_perp(x) dx`` along
  the hull with the local cross velocity ``v_perp(x) = (v_r + x r, w_r - x q)`` (Fossen's crossFlowDrag in
  both planes, Hoerner's 2-D cylinder C_dc).
* Fins: rudder pair and stern-plane pair at ``r_rudder``/``r_stern``. Each sees the local relative velocity
  ``v_r + omega x r_fin``; effective angle of attack ``alpha_e = atan2(c_f, u_f) + delta`` (c_f = v_f for
  the rudder, w_f for the stern planes); lift ``1/2 rho A U_f^2 C_L`` perpendicular to the local flow with
  ``C_L = C_L_alpha sin(alpha_e) cos(alpha_e)`` (slope C_L_alpha at small angles, smooth for any flow
  direction) and drag ``C_D = C_D0 + C_D2 sin^2(alpha_e)`` along it; moments are ``r_fin x F``. At
  ``delta = 0`` the fin force does no work on the vehicle (lift) or dissipates (drag).
* Propeller (Fossen's MSS remus100.m, Allen et al. 2000): Wageningen B-series K_T, K_Q linear in the advance
  number J_a = V_a / (n D_p), V_a = (1 - w) u_r; thrust ``(1 - t) rho D^4 K_T |n| n``; the roll moment is
  Fossen's scaled torque ``0.1 rho D^5 K_Q |n| n`` (braking n < 0 uses K_T0, K_Q0).
* Restoring ``g(eta)`` from W = m g at ``r_g`` and B = rho g V at ``r_b`` (W != B allowed).

Controls ``u = [delta_r (rad), delta_s (rad), n (rpm)]`` (:data:`CONTROL_SIZE` = 3), saturated inside the
model to ``|delta| <= delta_max`` and ``|n| <= n_max``. Sign conventions (Fossen's MSS remus100.m):

* positive rudder ``delta_r`` (trailing edge to starboard) pushes the tail to port (Y < 0 at x_r < 0) and
  gives a positive yaw moment N: the vehicle turns to starboard (r > 0, heading increases);
* positive stern plane ``delta_s`` (trailing edge down) pushes the tail up (Z < 0 at x_s < 0) and gives a
  negative pitch moment M: the nose goes down (q < 0, pitch angle decreases, the vehicle dives);
* positive ``n`` gives forward thrust (+x).

Identifiable effects: ``AUVParams.effects`` (name -> array, :data:`~sixdof.dynamics.marine_effects.AUV_EFFECTS`,
absent = neutral and free), applied here: constants (buoyancy_offset, cg/cb_offset, added_mass_scale,
damping_*_scale, hull_lift_scale, fin_effectiveness, munk_moment_scale) in :func:`auv_constants`, the controls
(saturation, then fin dead_band and propeller_factor as sqrt(k) n) in :func:`control_inputs`, current_ned added
to the caller's current. :func:`auv_step` computes the constants once per call (or takes ``consts``) for all
stages/substeps.

State (13): ``[x_n, y_n, z_n (m, NED), q_w, q_x, q_y, q_z, u, v, w (m/s, body, earth-relative), p, q, r
(rad/s, body)]``. Ocean current: NED velocity ``v_c_n`` [m/s] and its time derivative ``a_c_n`` [m/s^2]
(irrotational, Fossen eq. 10.11 via :func:`sixdof.dynamics.marine.current_in_body`).

Default time step ``DEFAULT_DT = 0.02 s`` (RK4). Eigenvalues of the 9x9 Jacobian (velocities and attitude
error) at the steady cruise at n_max (u = 2.54 m/s, default parameters; tests/test_auv.py recomputes them):
the fastest are the fin/cross-flow damped sway-yaw and heave-pitch modes, -6.4 and -6.1 1/s, and the roll
oscillation, |lambda| = 6.3 1/s (omega_n = sqrt(W BG / (I_x + A_44)), zeta 0.32); then surge -1.7 1/s; one
zero (heading); all Re(lambda) < 0, so the cruise is stable despite the Munk moment. At lower speeds the
fin terms shrink (|lambda| <= 6.3 1/s at 300-1000 rpm). Hence |lambda| dt <= 0.13 at dt = 0.02 s, far inside
RK4's stability limit (|lambda dt| < 2.78, i.e. dt < 0.4 s) with local error ~ (lambda dt)^5 / 120 < 1e-6.
Measured against a 1.25 ms reference over 20 s manoeuvres from cruise (up to full rudder and stern plane):
velocity errors 1e-7 at 0.02 s, 4e-6 at 0.05 s, 8e-5 at 0.1 s (fourth-order convergence), so 0.02 s is
conservative; use ``substeps`` to keep the step <= 0.05 s for longer control periods.

References:
  T. Prestero, "Verification of a six-degree of freedom simulation model for the REMUS autonomous underwater
  vehicle", MSc thesis, MIT/WHOI 2001 (fin lift slope c_L_alpha = 3.12 /rad, fin area 6.65e-3 m^2,
  roll damping K_p|p| = -0.130 kg m^2, z_g = 1.96 cm).
  T. I. Fossen, Handbook of Marine Craft Hydrodynamics and Motion Control, 2nd ed., Wiley 2021, Sec. 8.4.2,
  and the MSS toolbox remus100.m / Python Vehicle Simulator remus100.py (Fossen & Perez 2004): geometry,
  mass 31.9 kg, spheroid inertia and added mass, damping time constants, propeller, 2.5 m/s at 1525 rpm.
  B. Allen, W. S. Vorus, T. Prestero, "Propulsion system performance enhancements on REMUS AUVs",
  OCEANS 2000, doi:10.1109/OCEANS.2000.882209 (hull drag C_d = 0.42, wake 0.944, propeller).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping, NamedTuple

import numpy as np

from sixdof.dynamics import marine
from sixdof.dynamics.backend import materialize, namespace, stack
from sixdof.dynamics.effects import make_effects
from sixdof.dynamics.rotations import cross
from sixdof.dynamics.marine_effects import (
    AUV_EFFECTS,
    apply_actuator_effects,
    check_marine_effects,
    effects_of,
    with_current_offset,
)
from sixdof.dynamics.params import (
    array_field,
    params_dataclass,
    require_nonnegative,
    require_positive,
    require_spd,
    static_field,
)

Array = Any

__all__ = [
    "STATE_SIZE",
    "CONTROL_SIZE",
    "DEFAULT_DT",
    "AUVParams",
    "AUVConstants",
    "AUV_EFFECTS",
    "REMUS100Params",
    "remus100",
    "hull_params",
    "spheroid_added_mass",
    "rigid_body_mass_matrix",
    "added_mass_matrix",
    "mass_matrix",
    "saturate",
    "auv_constants",
    "munk_coupling",
    "control_inputs",
    "auv_forces",
    "auv_derivative",
    "auv_step",
]

STATE_SIZE = marine.STATE_SIZE
CONTROL_SIZE = 3
DEFAULT_DT = 0.02  # s, RK4, see the module docstring

_EPS_SPEED = 1e-9  # m/s, regularises |v| in denominators/norms (smooth, NaN-free gradients at rest)

# --- REMUS 100 default data ----------------------------------------------------------------------------------
# Fossen MSS remus100.m (2024-02 calibration) / Python Vehicle Simulator remus100.py; Fossen (2021) Sec. 8.4.2.
RHO = marine.RHO_SEAWATER  # kg/m^3, sea water (Fossen)
G = marine.GRAVITY  # m/s^2
LENGTH = 1.6  # m, hull length L
DIAMETER = 0.19  # m, hull diameter D
_SCALE = 1.0096  # Fossen: spheroid semi-axes scaled by 1.0096 so that rho * volume = 31.9 kg
SEMI_A = _SCALE * LENGTH / 2  # m, spheroid semi-axis a (along x)
SEMI_B = _SCALE * DIAMETER / 2  # m, spheroid semi-axes b = c
VOLUME = 4.0 / 3.0 * math.pi * SEMI_A * SEMI_B**2  # m^3, displaced volume (spheroid), 0.03112 m^3
MASS = RHO * VOLUME  # kg, 31.93 kg (neutrally buoyant, W = B, as in Fossen's model)
INERTIA_DIAG = (  # kg m^2 about the CG: uniform solid spheroid (Fossen): I_x = 2/5 m b^2, I_y = I_z = m (a^2+b^2)/5
    0.4 * MASS * SEMI_B**2,
    0.2 * MASS * (SEMI_A**2 + SEMI_B**2),
    0.2 * MASS * (SEMI_A**2 + SEMI_B**2),
)
R_G = (0.0, 0.0, 0.02)  # m, CG 2 cm below the CO (Fossen; Prestero z_g = 1.96 cm)
R_B = (0.0, 0.0, 0.0)  # m, CB at the CO
R44 = 0.3  # -, roll added inertia A_44 = 0.3 I_x (Fossen)

# Hull lift/drag as a low-aspect-ratio "wing" (Fossen forceLiftDrag, Beard & McLain 2012)
HULL_AREA = 0.7 * LENGTH * DIAMETER  # m^2, planform S = 70 % of L x D
HULL_CD0 = 0.42 * math.pi * SEMI_B**2 / HULL_AREA  # -, C_d = 0.42 on the frontal area (Allen et al. 2000)
_AR_HULL = DIAMETER**2 / HULL_AREA  # -, aspect ratio b^2 / S
HULL_CL_ALPHA = math.pi * _AR_HULL / (1.0 + math.sqrt(1.0 + (_AR_HULL / 2.0) ** 2))  # 1/rad (Beard & McLain)
OSWALD = 0.7  # -, Oswald efficiency e (Fossen)
HULL_CDI = 1.0 / (math.pi * OSWALD * _AR_HULL)  # -, induced drag factor: C_D = C_D0 + HULL_CDI C_L^2
CROSSFLOW_CD = 1.1977  # -, Hoerner 2-D cross-flow C_d of a circular section (B/2T = 0.5; Fossen's Hoerner table)

# Fins: four REMUS fins, S_fin = 0.00665 m^2 each (Prestero 2001 Table; Fossen MSS), pairs for rudder/stern
FIN_AREA = 0.00665  # m^2 per fin
FIN_CL_ALPHA = 3.12  # 1/rad, fin lift slope (Prestero 2001, Hoerner/Whicker-Fehlner for the REMUS fins)
X_FIN = -SEMI_A  # m, fins at the tail x = -a (Fossen)
DELTA_MAX = math.radians(20.0)  # rad, rudder and stern-plane limit (Fossen MSS remus100.m)

# Propeller (Fossen MSS remus100.m; Allen et al. 2000): 3 blades, blade-area ratio 0.718, Wageningen B
N_MAX = 1525.0  # rpm
PROP_DIAMETER = 0.14  # m (5.5 in)
THRUST_DEDUCTION = 0.1  # -, t
WAKE_FRACTION = 0.056  # -, w: V_a = (1 - w) u_r = 0.944 u_r
JA_MAX = 0.6632  # -, 0.944 * 2.5 / (0.14 * 1525 / 60)
KT_0, KQ_0 = 0.4566, 0.0700  # -, Wageningen K_T, K_Q at J = 0
KT_MAX, KQ_MAX = 0.1798, 0.0312  # -, at J = JA_MAX
PROP_TORQUE_SCALE = 0.1  # -, Fossen scales the roll moment by 1/10 "to match experimental results"

# Linear (low-speed) damping, Fossen's Dmtrx: surge/sway/heave time constants 20 s, yaw 1 s, roll/pitch
# damping ratios 0.3/0.8 at the restoring frequencies; evaluated once for the default data (below).
T_SURGE, T_SWAY, T_YAW = 20.0, 20.0, 1.0  # s
ZETA_ROLL, ZETA_PITCH = 0.3, 0.8  # -
LIN_DAMPING_FADE = 3.0  # s/m: D_lin[0:3] * exp(-3 U_r) (Fossen; fades where quadratic drag and lift dominate)
ROLL_QUADRATIC = 0.130  # kg m^2 (N m s^2/rad^2), Prestero 2001: K_p|p| = -1.30e-1


def spheroid_added_mass(rho: float, a: float, b: float, r44: float = R44) -> np.ndarray:
    """Diagonal added-mass matrix of a prolate spheroid (semi-axes a > b) by Lamb's k-factors (Fossen 2021,
    Sec. 8.4.2; Imlay 1961) [kg, kg m^2]: diag(m k1, m k2, m k2, r44 I_x, k' I_y, k' I_y) with the displaced
    fluid mass m and its spheroid inertias I_x = 2/5 m b^2, I_y = m (a^2 + b^2)/5."""
    m = rho * 4.0 / 3.0 * math.pi * a * b * b
    ix = 0.4 * m * b * b
    iy = 0.2 * m * (a * a + b * b)
    e = math.sqrt(1.0 - (b / a) ** 2)
    log = math.log((1.0 + e) / (1.0 - e))
    alpha0 = 2.0 * (1.0 - e * e) / e**3 * (0.5 * log - e)
    beta0 = 1.0 / e**2 - (1.0 - e * e) / (2.0 * e**3) * log
    k1 = alpha0 / (2.0 - alpha0)
    k2 = beta0 / (2.0 - beta0)
    kp = e**4 * (beta0 - alpha0) / ((2.0 - e * e) * (2.0 * e * e - (2.0 - e * e) * (beta0 - alpha0)))
    return np.diag([m * k1, m * k2, m * k2, r44 * ix, kp * iy, kp * iy])


ADDED_MASS = spheroid_added_mass(RHO, SEMI_A, SEMI_B)  # 6x6; diag ~ (0.86, 30.3, 30.3, 0.035, 3.59, 3.59)


def _default_linear_damping(mass: float = MASS, inertia_diag: Any = INERTIA_DIAG,
                            added_mass: np.ndarray = ADDED_MASS) -> np.ndarray:
    M = np.asarray(marine.rigid_body_mass_matrix(mass, np.array(R_G), np.diag(inertia_diag))) + added_mass
    W_bg = mass * G * (R_G[2] - R_B[2])  # N m, metacentric restoring W (z_g - z_b)
    w4 = math.sqrt(W_bg / M[3, 3])  # rad/s, roll natural frequency
    w5 = math.sqrt(W_bg / M[4, 4])  # rad/s, pitch natural frequency
    return np.array(
        [
            M[0, 0] / T_SURGE,  # N s/m
            M[1, 1] / T_SWAY,  # N s/m
            M[2, 2] / T_SWAY,  # N s/m (heave = sway, axisymmetric hull)
            2.0 * ZETA_ROLL * w4 * M[3, 3],  # N m s/rad
            2.0 * ZETA_PITCH * w5 * M[4, 4],  # N m s/rad
            M[5, 5] / T_YAW,  # N m s/rad
        ]
    )


LINEAR_DAMPING = _default_linear_damping()  # ~ (1.64, 3.11, 3.11, 0.61, 11.2, 7.82)


@params_dataclass
class AUVParams:
    """REMUS 100 parameters (defaults: Fossen's MSS remus100.m / Python Vehicle Simulator with Prestero's fins).

    Body FRD, origin CO at the hull centre; positions in m. Diagonal vectors are ordered (surge, sway, heave,
    roll, pitch, yaw). ``remus100()`` returns the defaults.
    """

    # mass and hydrostatics
    mass: float = MASS  # kg, 31.93 (Fossen: 31.9 kg)
    volume: float = VOLUME  # m^3, displaced volume; B = rho g volume (default W = B, neutral)
    I_g: Any = array_field(np.diag(INERTIA_DIAG))  # 3x3 kg m^2 about the CG, ~diag(0.117, 4.22, 4.22)
    r_g: Any = array_field(R_G)  # m, CG in body axes
    r_b: Any = array_field(R_B)  # m, CB in body axes
    rho: float = RHO  # kg/m^3, water density
    gravity: float = G  # m/s^2
    M_A: Any = array_field(ADDED_MASS)  # 6x6 added mass about the CO [kg, kg m, kg m^2], symmetric PSD
    # hull geometry and hydrodynamics
    length: float = LENGTH  # m, hull length (cross-flow integral from -L/2 to L/2)
    diameter: float = DIAMETER  # m, hull diameter (cross-flow strip width)
    D_lin: Any = array_field(LINEAR_DAMPING)  # 6, N s/m (surge..heave), N m s/rad (roll..yaw); >= 0
    lin_damping_fade: float = LIN_DAMPING_FADE  # s/m, D_lin[0:3] scaled by exp(-fade * U_r)
    D_quad: Any = array_field((0.0, 0.0, 0.0, ROLL_QUADRATIC, 0.0, 0.0))  # 6, quadratic |nu_r| nu_r damping
    hull_area: float = HULL_AREA  # m^2, hull planform S for lift/drag
    hull_cd0: float = HULL_CD0  # -, parasitic drag on S (0.42 pi b^2 / S = 0.0570)
    hull_cl_alpha: float = HULL_CL_ALPHA  # 1/rad, hull lift slope (0.27)
    hull_cd_induced: float = HULL_CDI  # -, C_D = C_D0 + hull_cd_induced C_L^2
    r_cp: Any = array_field((0.0, 0.0, 0.0))  # m, hull lift/drag centre of pressure (Fossen: at the CO)
    crossflow_cd: float = CROSSFLOW_CD  # -, 2-D cross-flow drag coefficient of the hull sections
    n_strips: int = static_field(20)  # strips of the cross-flow integral (midpoint rule)
    # fins (pairs)
    rudder_area: float = 2 * FIN_AREA  # m^2, two rudder fins
    stern_area: float = 2 * FIN_AREA  # m^2, two stern planes
    fin_cl_alpha: float = FIN_CL_ALPHA  # 1/rad
    fin_cd0: float = 0.0  # -, parasitic fin drag (Fossen: included in the hull C_d = 0.42)
    fin_cd2: float = FIN_CL_ALPHA  # -, C_D = fin_cd0 + fin_cd2 sin^2(alpha_e) (Fossen's X_s ~ C_L delta^2 term)
    r_rudder: Any = array_field((X_FIN, 0.0, 0.0))  # m, rudder centre of pressure
    r_stern: Any = array_field((X_FIN, 0.0, 0.0))  # m, stern-plane centre of pressure
    delta_max: float = DELTA_MAX  # rad, max |delta_r|, |delta_s| (20 deg)
    # propeller
    n_max: float = N_MAX  # rpm, max |n|
    prop_diameter: float = PROP_DIAMETER  # m
    thrust_deduction: float = THRUST_DEDUCTION  # -, t
    wake_fraction: float = WAKE_FRACTION  # -, w
    Ja_max: float = JA_MAX  # -, advance number of the K_T/K_Q line fit
    KT_0: float = KT_0  # -
    KT_max: float = KT_MAX  # -
    KQ_0: float = KQ_0  # -
    KQ_max: float = KQ_MAX  # -
    prop_torque_scale: float = PROP_TORQUE_SCALE  # -, roll moment = scale * rho D^5 K_Q |n| n
    # identifiable effects, name -> array (absent = neutral): see sixdof.dynamics.marine_effects.AUV_EFFECTS
    effects: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        if isinstance(self.effects, Mapping):
            object.__setattr__(self, "effects", make_effects(AUV_EFFECTS, self.effects))

    @property
    def W(self) -> Any:
        """Weight m g [N]."""
        return self.mass * self.gravity

    @property
    def B(self) -> Any:
        """Buoyancy rho g V [N]."""
        return self.rho * self.gravity * self.volume

    def validate(self) -> None:
        if isinstance(self.effects, Mapping):
            check_marine_effects(AUV_EFFECTS, self.effects)
        for name, unit in (
            ("mass", "kg"),
            ("volume", "m^3"),
            ("rho", "kg/m^3"),
            ("gravity", "m/s^2"),
            ("length", "m"),
            ("diameter", "m"),
            ("hull_area", "m^2"),
            ("delta_max", "rad"),
            ("n_max", "rpm"),
            ("prop_diameter", "m"),
            ("Ja_max", ""),
        ):
            require_positive(name, getattr(self, name), unit)
        for name in (
            "lin_damping_fade", "hull_cd0", "hull_cl_alpha", "hull_cd_induced", "crossflow_cd", "rudder_area",
            "stern_area", "fin_cl_alpha", "fin_cd0", "fin_cd2", "KT_0", "KQ_0", "prop_torque_scale",
        ):
            require_nonnegative(name, getattr(self, name))
        for name, shape in (("I_g", (3, 3)), ("r_g", (3,)), ("r_b", (3,)), ("M_A", (6, 6)), ("D_lin", (6,)),
                            ("D_quad", (6,)), ("r_cp", (3,)), ("r_rudder", (3,)), ("r_stern", (3,))):
            _require_shape(name, getattr(self, name), shape)
        require_nonnegative("D_lin", self.D_lin)
        require_nonnegative("D_quad", self.D_quad)
        if float(self.delta_max) > math.pi / 2:
            raise ValueError(f"parameter delta_max must be <= pi/2 rad, got {float(self.delta_max):g}")
        for name in ("thrust_deduction", "wake_fraction"):
            v = float(getattr(self, name))
            if not 0.0 <= v < 1.0:
                raise ValueError(f"parameter {name} must be in [0, 1), got {v:g}")
        if int(self.n_strips) < 1:
            raise ValueError(f"parameter n_strips must be >= 1, got {self.n_strips}")
        for name in ("I_g", "M_A"):
            a = np.asarray(getattr(self, name), dtype=np.float64)
            if not np.allclose(a, a.T, rtol=0.0, atol=1e-12 * max(1.0, np.abs(a).max())):
                raise ValueError(f"parameter {name} must be symmetric, got {a.tolist()}")
        require_spd("I_g", self.I_g)
        eig_a = np.linalg.eigvalsh(np.asarray(self.M_A, dtype=np.float64))
        if eig_a[0] < -1e-12 * max(1.0, abs(eig_a[-1])):
            raise ValueError(f"parameter M_A must be positive semi-definite, smallest eigenvalue {eig_a[0]:.6g}")
        try:
            require_spd("mass matrix M = M_RB + M_A (mass, I_g, r_g, M_A)", np.asarray(mass_matrix(self)), 1e-6)
        except ValueError as exc:
            raise ValueError(f"parameters give an invalid {exc}") from None


REMUS100Params = AUVParams  # the REMUS 100 parameter set is the default of AUVParams


def _require_shape(name: str, value: Any, shape: tuple[int, ...]) -> None:
    a = np.asarray(value, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f"parameter {name} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"parameter {name} must be finite, got {a.tolist()}")


def remus100() -> AUVParams:
    """The default REMUS 100 parameter set (equal to ``AUVParams()``)."""
    return AUVParams()


def hull_params(length: float, diameter: float, params: AUVParams | None = None) -> AUVParams:
    """``params`` (default: REMUS 100) with the hull of another length L and diameter D [m], every hull term
    derived from (L, D) exactly as the defaults are from (1.6 m, 0.19 m): Fossen's spheroid (semi-axes scaled
    by 1.0096), neutral buoyancy m = rho V, uniform-spheroid inertia, Lamb's added mass, the time-constant
    linear damping, planform S = 0.7 L D with its lift slope, C_D0 and induced drag, fins at x = -a.
    Fins, propeller, CG height and effects are kept. ``hull_params(1.6, 0.19)`` equals ``remus100()``; used to
    compare with REMUS data of other lengths (Prestero 2001: L = 1.33 m, D = 0.191 m)."""
    p = AUVParams() if params is None else params
    a, b = _SCALE * length / 2, _SCALE * diameter / 2
    volume = 4.0 / 3.0 * math.pi * a * b**2
    mass = p.rho * volume
    inertia = (0.4 * mass * b**2, 0.2 * mass * (a**2 + b**2), 0.2 * mass * (a**2 + b**2))
    M_A = spheroid_added_mass(p.rho, a, b)
    area = 0.7 * length * diameter
    ar = diameter**2 / area
    return dataclasses.replace(  # type: ignore[type-var]  # AUVParams is a params dataclass
        p, mass=mass, volume=volume, I_g=np.diag(inertia), M_A=M_A, length=length, diameter=diameter,
        D_lin=_default_linear_damping(mass, inertia, M_A), hull_area=area,
        hull_cd0=0.42 * math.pi * b**2 / area,
        hull_cl_alpha=math.pi * ar / (1.0 + math.sqrt(1.0 + (ar / 2.0) ** 2)),
        hull_cd_induced=1.0 / (math.pi * OSWALD * ar),
        r_rudder=np.array([-a, 0.0, 0.0]), r_stern=np.array([-a, 0.0, 0.0]))


# --- model terms ---------------------------------------------------------------------------------------------


def _mass_terms(params: Any, xp: Any) -> tuple[Array, Array, Array, Array]:
    """(M_RB, M_A, r_g, r_b) with the cg_offset, cb_offset and added_mass_scale effects applied."""
    return marine.effective_mass_terms(params.mass, params.r_g, params.r_b, params.I_g, params.M_A, effects_of(params), xp,
                                       symmetrize=False)


def rigid_body_mass_matrix(params: AUVParams) -> Array:
    """M_RB (6x6) about the CO (Fossen eq. 3.44) [kg, kg m, kg m^2] (cg_offset effect applied)."""
    return _mass_terms(params, namespace(params))[0]


def added_mass_matrix(params: AUVParams) -> Array:
    """M_A (6x6) about the CO [kg, kg m, kg m^2] (added_mass_scale effect applied)."""
    return _mass_terms(params, namespace(params))[1]


def mass_matrix(params: AUVParams) -> Array:
    """Total mass matrix M = M_RB + M_A (6x6) about the CO (:func:`sixdof.dynamics.marine.mass_matrix`)."""
    M_RB, M_A, _, _ = _mass_terms(params, namespace(params))
    return M_RB + M_A


class AUVConstants(NamedTuple):
    """State-independent terms of the AUV model for one parameter set, effects applied (:func:`auv_constants`;
    computed once per :func:`auv_step` call and reused in every RK4 stage and substep)."""

    M_RB: Array  # (6, 6)
    M_A: Array  # (6, 6)
    M_inv: Array  # (6, 6) (M_RB + M_A)^-1
    W: Array  # N
    B: Array  # N
    r_g: Array  # (3,) m
    r_b: Array  # (3,) m
    D_lin: Array  # (6,)
    D_quad: Array  # (6,)
    crossflow_cd: Array  # -
    hull_cd0: Array  # -
    hull_cl_alpha: Array  # 1/rad
    fin_lift: Any  # None or (2,) lift scales of the rudder and stern-plane pairs
    munk: Any = None  # None or () scale s of the Munk part of C_A (munk_moment_scale; None = 1, free)


def auv_constants(params: AUVParams, xp: Any = None) -> AUVConstants:
    """M, M^-1, W, B, r_g, r_b and the hull coefficients of ``params`` with the effects of ``params.effects``
    (buoyancy_offset, cg/cb_offset, added_mass_scale, damping_*_scale, hull_lift_scale, fin_effectiveness,
    munk_moment_scale)."""
    xp = namespace(params) if xp is None else xp
    eff = effects_of(params)
    M_RB, M_A, r_g, r_b = _mass_terms(params, xp)
    D_lin, D_quad = xp.asarray(params.D_lin), xp.asarray(params.D_quad)
    cd_c, cd0, cla = params.crossflow_cd, params.hull_cd0, params.hull_cl_alpha
    if "damping_linear_scale" in eff:
        D_lin = D_lin * eff["damping_linear_scale"]
    if "damping_quadratic_scale" in eff:
        s = eff["damping_quadratic_scale"]
        D_quad, cd_c, cd0 = D_quad * s, cd_c * s, cd0 * s
    if "hull_lift_scale" in eff:
        cla = cla * eff["hull_lift_scale"]
    B = params.B
    if "buoyancy_offset" in eff:
        B = B + eff["buoyancy_offset"]
    fin = xp.asarray(eff["fin_effectiveness"]) if "fin_effectiveness" in eff else None
    munk = eff["munk_moment_scale"] if "munk_moment_scale" in eff else None
    return AUVConstants(M_RB, M_A, xp.linalg.inv(M_RB + M_A), params.W, B, r_g, r_b, D_lin, D_quad, cd_c, cd0,
                        cla, fin, munk)


def munk_coupling(M_A: Array, nu_r: Array) -> Array:
    """The Munk part of C_A(nu_r) nu_r [N, N m] (Fossen 2021 Theorem 3.2, eq. 3.63, left-hand side sign).

    With a = M_A11 v_r + M_A12 omega_r (M_A symmetrised) Theorem 3.2 gives C_A = [[0, -S(a)], [-S(a), -S(b)]].
    The Munk part is the pitch and yaw rows of the lower-left -S(a) (moments from the linear relative
    velocity) and, so that C_A stays skew-symmetric, their transposes: the pitch/yaw columns of the
    upper-right -S(a) (forces from q and r)::

        munk = [omega' x a ; 0, (v_r x a)_y, (v_r x a)_z],   omega' = (0, q, r)

    For a diagonal M_A = diag(A11, ..., A66) the moments are the Munk moments M = (A11 - A33) u w and
    N = (A22 - A11) u v (left-hand side; on the right-hand side they turn the hull broadside to the flow) and
    the forces (A33 w q - A22 v r, -A11 u r, A11 u q). These are exactly the eight C_A entries Fossen's MSS
    remus100.m sets to zero (C_A(5,1), (5,3), (6,1), (6,2) and their transposes, 1-based). The roll row and
    -S(b) are not part of it. ``nu_r^T munk = 0``: the part does no work, so scaling it keeps the model passive.
    ``munk_moment_scale`` s replaces C_A(nu_r) nu_r by C_A(nu_r) nu_r - (1 - s) munk.
    """
    xp = namespace(M_A, nu_r)
    M = 0.5 * (M_A + M_A.T)
    v, w = nu_r[:3], nu_r[3:]
    a = M[:3, :3] @ v + M[:3, 3:] @ w
    zero = xp.zeros_like(v[0])
    force = cross(stack(xp, [zero, w[1], w[2]]), a)
    moment = cross(v, a)
    return xp.concatenate([force, stack(xp, [zero, moment[1], moment[2]])])


def saturate(u: Array, params: AUVParams) -> Array:
    """Clip the controls to |delta_r|, |delta_s| <= delta_max [rad] and |n| <= n_max [rpm]."""
    xp = namespace(u, params)
    dm, nm = params.delta_max, params.n_max
    return stack(xp, [xp.clip(u[0], -dm, dm), xp.clip(u[1], -dm, dm), xp.clip(u[2], -nm, nm)])


def control_inputs(u: Array, params: AUVParams) -> Array:
    """The controls the model uses: saturated (:func:`saturate`), then the fin dead band and the propeller
    factor (:func:`~sixdof.dynamics.marine_effects.apply_actuator_effects`)."""
    return apply_actuator_effects(saturate(u, params), params)


def _norm(*c: Array) -> Array:
    """Smooth Euclidean norm sqrt(sum c^2 + eps^2) (NaN-free derivatives at zero)."""
    xp = namespace(*c)
    return xp.sqrt(sum(ci * ci for ci in c) + _EPS_SPEED**2)


def _wrench(xp: Any, r: Array, F: Array) -> Array:
    """[F; r x F] for a force F [N] applied at r [m] (body). F is materialised first (JAX): it is the fin or
    hull force, whose sines and norms XLA would otherwise recompute for each of the six wrench components."""
    F = materialize(xp, F)
    return xp.concatenate([F, cross(r, F)])


def _local_velocity(xp: Any, nu_r: Array, r: Array) -> Array:
    """Velocity of the body point r relative to the water: v_r + omega x r [m/s]."""
    return nu_r[:3] + cross(nu_r[3:], r)


def _fin_force(u_f: Array, c_f: Array, delta: Array, area: Array, params: AUVParams,
               lift_scale: Array | None = None) -> tuple[Array, Array]:
    """Axial and cross force [N] of a fin pair seeing the relative flow (u_f, c_f) at deflection delta.

    alpha_e = atan2(c_f, u_f) + delta; lift 1/2 rho A U^2 C_L along (c_f, -u_f)/U (perpendicular to the local
    velocity), drag 1/2 rho A U^2 C_D along -(u_f, c_f)/U, C_L = k C_L_alpha sin(a) cos(a) (k = ``lift_scale``,
    the fin_effectiveness effect; 1 when None), C_D = C_D0 + C_D2 sin^2(a). Written with U sin(a), U cos(a)
    so it is polynomial over U (smooth for any flow direction).
    """
    xp = namespace(u_f, c_f, delta, area)
    cd, sd = xp.cos(delta), xp.sin(delta)
    s = c_f * cd + u_f * sd  # U sin(alpha_e)
    c = u_f * cd - c_f * sd  # U cos(alpha_e)
    U2 = u_f * u_f + c_f * c_f
    lift_u2 = params.fin_cl_alpha * s * c  # C_L U^2
    if lift_scale is not None:
        lift_u2 = lift_scale * lift_u2
    drag_u2 = params.fin_cd0 * U2 + params.fin_cd2 * s * s  # C_D U^2
    k = 0.5 * params.rho * area / _norm(u_f, c_f)
    return k * (lift_u2 * c_f - drag_u2 * u_f), k * (-lift_u2 * u_f - drag_u2 * c_f)


def _propeller(n_rpm: Array, u_r: Array, params: AUVParams) -> tuple[Array, Array]:
    """Thrust X [N] (after thrust deduction) and roll moment K [N m] for shaft speed n [rpm].

    Forward (n > 0): K_T = K_T0 + (K_Tmax - K_T0) / J_max * J_a with J_a = V_a / (n D) (Fossen's linear fit of
    the Wageningen B-series), i.e. rho D^4 (K_T0 |n| n + slope V_a / D |n|); braking (n <= 0): K_T0 only.
    """
    xp = namespace(n_rpm, u_r)
    n = n_rpm / 60.0  # rps
    D = params.prop_diameter
    rho = params.rho
    Va = (1.0 - params.wake_fraction) * u_r  # m/s, advance speed
    kt_slope = (params.KT_max - params.KT_0) / params.Ja_max
    kq_slope = (params.KQ_max - params.KQ_0) / params.Ja_max
    an = xp.abs(n)
    fwd = n > 0
    T = rho * D**4 * (params.KT_0 * an * n + xp.where(fwd, kt_slope * (Va / D) * an, 0.0 * an))
    Q = rho * D**5 * (params.KQ_0 * an * n + xp.where(fwd, kq_slope * (Va / D) * an, 0.0 * an))
    return (1.0 - params.thrust_deduction) * T, params.prop_torque_scale * Q


def _crossflow(nu_r: Array, params: AUVParams, crossflow_cd: Array) -> Array:
    """Hull cross-flow drag wrench (force [N], moment [N m]) by strip integration over x in [-L/2, L/2]."""
    xp = namespace(nu_r, params)
    n = int(params.n_strips)
    dx = params.length / n
    if xp is not np:  # JAX: no reduction kernels (AUVDepth-v0 at N = 4096: 1.06x / 1.07x in two A/B runs)
        return _crossflow_unrolled(xp, nu_r, params, crossflow_cd, n, dx)
    x = (xp.arange(n) + 0.5) * dx - 0.5 * params.length  # strip midpoints [m]
    v_loc = nu_r[1] + x * nu_r[5]  # v + x r
    w_loc = nu_r[2] - x * nu_r[4]  # w - x q
    speed = _norm(v_loc, w_loc)
    k = -0.5 * params.rho * crossflow_cd * params.diameter * dx
    fy = k * speed * v_loc
    fz = k * speed * w_loc
    zero = xp.zeros_like(nu_r[0])
    return stack(xp, [zero, xp.sum(fy), xp.sum(fz), zero, -xp.sum(x * fz), xp.sum(x * fy)])


def _crossflow_unrolled(xp: Any, nu_r: Array, params: AUVParams, crossflow_cd: Array, n: int, dx: float) -> Array:
    """:func:`_crossflow` for JAX with the strip sums written out (strip by strip, elementwise over a batch):
    the same terms, no reduction kernels and no (batch, n_strips) intermediates."""
    k = -0.5 * params.rho * crossflow_cd * params.diameter * dx
    terms = []  # (fy, fz, x fz, x fy) of each strip
    for i in range(n):
        x = (i + 0.5) * dx - 0.5 * params.length  # strip midpoint [m]
        v_loc = nu_r[1] + x * nu_r[5]  # v + x r
        w_loc = nu_r[2] - x * nu_r[4]  # w - x q
        ks = k * _norm(v_loc, w_loc)
        terms.append((ks * v_loc, ks * w_loc, x * (ks * w_loc), x * (ks * v_loc)))
    sy, sz, my, mz = terms[0]
    for fy, fz, xfz, xfy in terms[1:]:
        sy, sz, my, mz = sy + fy, sz + fz, my + xfz, mz + xfy
    zero = xp.zeros_like(nu_r[0])
    return stack(xp, [zero, sy, sz, zero, -my, mz])


def _hull_lift_drag(nu_r: Array, params: AUVParams, hull_cd0: Array, hull_cl_alpha: Array) -> Array:
    """Hull lift and drag wrench at r_cp: lift perpendicular to the local velocity V in the plane of (e_x, V),
    C_L = C_L_alpha sin(alpha) cos(alpha), C_D = C_D0 + k_i C_L^2, alpha = angle between e_x and V."""
    xp = namespace(nu_r, params)
    r = xp.asarray(params.r_cp)
    V = _local_velocity(xp, nu_r, r)
    u, v, w = V[0], V[1], V[2]
    s2 = v * v + w * w  # |V_perp|^2
    U = _norm(u, v, w)
    q = 0.5 * params.rho * params.hull_area
    # lift = q C_L U^2 * (s^2, -u v, -u w) / (U s) with C_L U^2 = C_L_alpha u s  ->  q C_L_alpha u / U * (...)
    kl = q * hull_cl_alpha * u / U
    lift = stack(xp, [kl * s2, -kl * u * v, -kl * u * w])
    cl = hull_cl_alpha * u * xp.sqrt(s2 + _EPS_SPEED**2) / (U * U)  # C_L (regularised)
    drag = -q * (hull_cd0 + params.hull_cd_induced * cl * cl) * U * V
    return _wrench(xp, r, lift + drag)


def _terms(x: Array, u: Array, params: AUVParams, v_c_n: Array, a_c_n: Array, c: AUVConstants) -> dict[str, Array]:
    """Force terms for controls u (raw; saturated and effected here) and the total current v_c_n."""
    xp = namespace(x, u, params, v_c_n, a_c_n)
    q = x[3:7]
    nu = x[7:13]
    nu_c, nu_c_dot = marine.current_in_body(q, nu[3:], v_c_n, a_c_n)
    nu_r = nu - nu_c
    us = control_inputs(u, params)
    delta_r, delta_s, n = us[0], us[1], us[2]

    # hull: linear (faded) + quadratic damping, lift/drag, cross-flow drag (as D(nu_r) nu_r, i.e. resisting)
    U_r = _norm(nu_r[0], nu_r[1], nu_r[2])
    fade = xp.exp(-params.lin_damping_fade * U_r)
    one = xp.ones_like(fade)
    d_lin = c.D_lin * stack(xp, [fade, fade, fade, one, one, one])
    linear = d_lin * nu_r + c.D_quad * xp.abs(nu_r) * nu_r
    hull = _hull_lift_drag(nu_r, params, c.hull_cd0, c.hull_cl_alpha)
    cross = _crossflow(nu_r, params, c.crossflow_cd)
    damping = linear - hull - cross

    # fins at the local relative velocity
    r_r = xp.asarray(params.r_rudder)
    r_s = xp.asarray(params.r_stern)
    vr = _local_velocity(xp, nu_r, r_r)
    vs = _local_velocity(xp, nu_r, r_s)
    zero = xp.zeros_like(nu_r[0])
    k_r, k_s = (None, None) if c.fin_lift is None else (c.fin_lift[0], c.fin_lift[1])
    fx_r, fy_r = _fin_force(vr[0], vr[1], delta_r, params.rudder_area, params, k_r)
    fx_s, fz_s = _fin_force(vs[0], vs[2], delta_s, params.stern_area, params, k_s)
    tau_rudder = _wrench(xp, r_r, stack(xp, [fx_r, fy_r, zero]))
    tau_stern = _wrench(xp, r_s, stack(xp, [fx_s, zero, fz_s]))
    tau_fins = tau_rudder + tau_stern

    thrust, torque = _propeller(n, nu_r[0], params)
    tau_prop = stack(xp, [thrust, zero, zero, torque, zero, zero])

    g_eta = marine.restoring_forces(q, c.W, c.B, c.r_g, c.r_b)
    return {
        "nu_c": nu_c,
        "nu_c_dot": nu_c_dot,
        "nu_r": nu_r,
        "u_sat": us,
        "tau_fins": tau_fins,
        "tau_rudder": tau_rudder,
        "tau_stern": tau_stern,
        "tau_prop": tau_prop,
        "linear_damping": linear,
        "hull_lift_drag": hull,
        "crossflow": cross,
        "damping": damping,
        "restoring": g_eta,
    }


def _derivative_consts(x: Array, u: Array, params: AUVParams, v_c_n: Array, a_c_n: Array,
                       c: AUVConstants) -> Array:
    t = _terms(x, u, params, v_c_n, a_c_n, c)
    tau = t["tau_fins"] + t["tau_prop"]
    if c.munk is not None:  # munk_moment_scale s: C_A nu_r -> C_A nu_r - (1 - s) munk (moved to the right side)
        tau = tau + (1.0 - c.munk) * munk_coupling(c.M_A, t["nu_r"])
    return marine.marine_derivative(
        x, tau, c.M_RB, c.M_A, t["damping"], t["restoring"], t["nu_c"], t["nu_c_dot"], c.M_inv,
    )


def _check_inputs(x: Array, u: Array, v_c_n: Array | None, a_c_n: Array | None,
                  check: bool = True) -> tuple[Array, ...]:
    return marine.check_inputs(x, u, v_c_n, a_c_n, CONTROL_SIZE, check)


def auv_forces(x: Array, u: Array, params: AUVParams, v_c_n: Array | None = None) -> dict[str, Array]:
    """Diagnostic force terms (body FRD 6-vectors [N, N m] unless noted) for state x, controls u, current v_c_n
    (the ``current_ned`` effect is added), effects of ``params.effects`` applied.

    Keys: ``tau_fins`` (= ``tau_rudder`` + ``tau_stern``), ``tau_prop`` (thrust, roll moment), ``damping``
    (hull D(nu_r) nu_r = ``linear_damping`` - ``hull_lift_drag`` - ``crossflow``; resisting sign),
    ``restoring`` (g(eta)), ``coriolis_rb`` (C_RB(nu) nu), ``coriolis_a`` (C_A(nu_r) nu_r, its Munk part
    :func:`munk_coupling` scaled by the ``munk_moment_scale`` effect), ``nu_r`` (6),
    ``u_sat`` (3, saturated controls after the actuator effects) and ``nu_dot`` (6, body accelerations for a
    steady current, a_c_n = 0).
    ``M nu_dot = tau_fins + tau_prop - coriolis_rb - coriolis_a - damping - restoring + M_A nu_c_dot``.
    """
    x, u, v_c_n, a_c_n = _check_inputs(x, u, v_c_n, None)
    xp = namespace(x, u, params, v_c_n)
    c = auv_constants(params, xp)
    t = _terms(x, u, params, with_current_offset(v_c_n, params), a_c_n, c)
    nu = x[7:13]
    c_rb = marine.coriolis_from_mass(c.M_RB, nu) @ nu
    c_a = marine.coriolis_from_mass(c.M_A, t["nu_r"]) @ t["nu_r"]
    if c.munk is not None:
        c_a = c_a - (1.0 - c.munk) * munk_coupling(c.M_A, t["nu_r"])
    rhs = t["tau_fins"] + t["tau_prop"] - c_rb - c_a - t["damping"] - t["restoring"] + c.M_A @ t["nu_c_dot"]
    out = {k: t[k] for k in ("tau_fins", "tau_rudder", "tau_stern", "tau_prop", "damping", "linear_damping",
                              "hull_lift_drag", "crossflow", "restoring", "nu_r", "u_sat")}
    out["coriolis_rb"] = c_rb
    out["coriolis_a"] = c_a
    out["nu_dot"] = xp.linalg.solve(c.M_RB + c.M_A, rhs)
    return out


def auv_derivative(
    x: Array, u: Array, params: AUVParams, v_c_n: Array | None = None, a_c_n: Array | None = None,
    consts: AUVConstants | None = None,
) -> Array:
    """State derivative (13) for controls u = [delta_r rad, delta_s rad, n rpm] and an NED current
    v_c_n [m/s] with time derivative a_c_n [m/s^2] (``None`` = still water), with the effects of
    ``params.effects`` (the ``current_ned`` effect is added to v_c_n; the controls are saturated, then the
    actuator effects act). ``consts``: :func:`auv_constants` of ``params``, if the caller has them."""
    x, u, v_c_n, a_c_n = _check_inputs(x, u, v_c_n, a_c_n)
    c = auv_constants(params, namespace(x, u, params, v_c_n, a_c_n)) if consts is None else consts
    return _derivative_consts(x, u, params, with_current_offset(v_c_n, params), a_c_n, c)


def auv_step(
    x: Array,
    u: Array,
    params: AUVParams,
    dt: float,
    v_c_n: Array | None = None,
    a_c_n: Array | None = None,
    substeps: int = 1,
    consts: AUVConstants | None = None,
    check: bool = True,
    finite_guard: bool = False,
    u_mid: Array | None = None,
    u_end: Array | None = None,
    current_linear: bool = False,
) -> Array:
    """Advance the 13-state by dt [s] with RK4 (``substeps`` equal steps), controls and current held constant,
    or with controls that vary over the step: ``u_mid`` / ``u_end`` (3,) are the controls at t + dt/2 and t + dt
    (``u`` at t; one substep), e.g. the fin and propeller lags' exact outputs at the RK4 stage times.
    ``current_linear=True``: the current is ``v_c_n + a_c_n s`` at time s into the step (v_c_n its value at the
    start), evaluated at every RK4 stage time, instead of held.

    Effects of ``params.effects`` act as in :func:`auv_derivative`. The constants (:func:`auv_constants`, or
    ``consts``) are computed once and reused in every stage and substep; under JAX the substeps and stages are
    ``lax.fori_loop``s. The quaternion is renormalised after each step. The current v_c_n [m/s] and its
    derivative a_c_n [m/s^2] are held over the step (pass the values at its start). ``check=False`` skips the
    input validation; ``finite_guard=True`` replaces non-finite stage values by 1e3 (for callers such as the
    envs that detect divergence themselves). ``DEFAULT_DT`` = 0.02 s is the recommended step.
    """
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise ValueError(f"substeps must be an int >= 1, got {substeps!r}")
    x, u, v_c_n, a_c_n = _check_inputs(x, u, v_c_n, a_c_n, check)
    if check and isinstance(dt, (int, float)) and not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be positive and finite, got {dt}")
    varying = marine.stage_controls(u_mid, u_end, u, substeps, CONTROL_SIZE, check)
    xp = namespace(x, u, params, v_c_n, a_c_n)
    c = auv_constants(params, xp) if consts is None else consts
    v_c = with_current_offset(v_c_n, params)
    u_mid, u_end = (u, u) if varying is None else varying
    h = dt / substeps

    def sub(j: Any, y: Array) -> Array:
        args = (u, params, v_c, a_c_n, c)
        mid = end = None
        if current_linear:  # the current at the substep's start and its stage times
            v0 = v_c + a_c_n * (j * h)
            args = (u, params, v0, a_c_n, c)
            mid, end = (u_mid, params, v0 + a_c_n * (0.5 * h), a_c_n, c), (u_end, params, v0 + a_c_n * h, a_c_n, c)
        elif varying is not None:
            mid, end = (u_mid, params, v_c, a_c_n, c), (u_end, params, v_c, a_c_n, c)
        return marine.normalize_state(marine.rk4(_derivative_consts, y, h, args, xp, finite_guard, mid, end))

    return marine.fori(int(substeps), sub, x, xp)

"""Grey-box multirotor model of the calibration loop (thrust and torque balance from motor commands).

Frames: Crazyflie ENU world / FLU body; PX4 NED / FRD. Rotor numbers are 1-based in the vehicle's own
numbering (Crazyflie M1..M4 = FR, BR, BL, FL; PX4 motor 1..4 = CA_ROTOR0..3).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.signal import lfilter

from sixdof.dynamics import quadcopter as qd
from sixdof.dynamics.mixer import rotor_positions
from sixdof.identify.greybox import GreyBoxModel
from sixdof.identify.model_data import G0, Effect, ModelData, ParamSpec

__all__ = ["QuadModel", "CF_PWM_TO_RPM", "CF_V_REF", "CF_ROTOR_RADIUS"]

# Förster 2015 (ETH BSc thesis, "System Identification of the Crazyflie 2.0 Nano Quadrocopter"), ch. 2:
# rpm = 0.2685 PWM + 4070.3 (PWM 0..65535), thrust = C_T rpm^2 with C_T = 3.1582e-10 N/rpm^2 (= QuadParams.k_T).
CF_PWM_TO_RPM = (0.2685, 4070.3)
#: reference battery voltage [V] of the battery-thrust effect: thrust ~ (V / V_ref)^beta. One LiPo cell at its
#: nominal 3.7 V (the voltage at which the nominal PWM->thrust map is assumed to hold; Förster does not say).
CF_V_REF = 3.7
#: Crazyflie rotor radius [m] for the ground effect (sim_cf crazyflie.xacro rotor radius 22.5 mm).
CF_ROTOR_RADIUS = 0.0225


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



"""Grey-box multirotor model of the calibration loop (thrust and torque balance from motor commands).

Frames: Crazyflie ENU world / FLU body; PX4 logs NED / FRD (converted to FLU where the dynamics is called).
Rotor numbers are 1-based in the vehicle's own numbering (Crazyflie M1..M4 = FR, BR, BL, FL; PX4 motor 1..4 =
CA_ROTOR0..3), which is the motor order of the :class:`~sixdof.dynamics.quadcopter.QuadParams` the model
carries.

Every physical term comes from the dynamics (:mod:`sixdof.dynamics.quadcopter`,
:mod:`sixdof.dynamics.quad_effects`), evaluated on the vehicle parameters that
:func:`sixdof.identify.mapping.params_from_theta` makes of the fitted vector (each :class:`ParamSpec` names its
``path``); this module only holds the *estimator* that meets logs without pitch (see :class:`QuadModel`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping

import numpy as np
from scipy.signal import lfilter

from sixdof.dynamics import quadcopter as qd
from sixdof.dynamics.quad_effects import QUAD_EFFECTS
from sixdof.identify.greybox import GreyBoxModel
from sixdof.identify.mapping import params_from_theta
from sixdof.identify.model_data import Effect, ModelData, ParamSpec

__all__ = ["QuadModel", "CF_PWM_TO_RPM", "CF_V_REF", "CF_ROTOR_RADIUS", "airframe_params", "enable_x64"]

#: re-exported from :mod:`sixdof.dynamics.quadcopter` (Förster 2015 PWM map, 1S LiPo reference, rotor radius)
CF_PWM_TO_RPM = qd.CF_PWM_TO_RPM
CF_V_REF = qd.CF_V_REF
CF_ROTOR_RADIUS = qd.CF_ROTOR_RADIUS


def _pad_rows(a: np.ndarray) -> np.ndarray:
    """``a`` (N, ...) padded with copies of its last row to a bucket length (a multiple of 2^(floor(log2 N) - 2),
    at least 256: at most 25 % longer), so the jitted per-sample dynamics compiles once per bucket instead of
    once per log length (about 0.4 s per shape)."""
    a = np.asarray(a)
    n = a.shape[0]
    if n == 0:
        return a
    block = max(64, 2 ** max(int(math.floor(math.log2(n))) - 2, 0))
    m = max(256, -(-n // block) * block)
    if m == n:
        return a
    return np.concatenate([a, np.repeat(a[-1:], m - n, axis=0)], axis=0)


def enable_x64() -> Any:
    """Import JAX with float64 enabled (the identification works in float64); returns the ``jax`` module."""
    import jax

    if not jax.config.read("jax_enable_x64"):  # read(): the attribute is dynamic, unknown to mypy
        jax.config.update("jax_enable_x64", True)
    return jax


def airframe_params(params: qd.QuadParams, rotor_xy: np.ndarray | None, spin_km: np.ndarray | None,
                    body_frame: str) -> qd.QuadParams:
    """``params`` with the rotor geometry of a log: ``rotor_xy`` (n, 2) [m] and yaw moment per newton
    ``spin_km`` (n,) [m] in ``body_frame`` ("FLU" or PX4's "FRD", CA_ROTORi_PX/PY/KM), as a ``layout="custom"``
    QuadParams (spin s_i = sign of the FLU yaw moment -s_i k_Q/k_T, k_Q/k_T = mean |km|). Returns ``params``
    unchanged when the geometry is already its own (e.g. the Crazyflie X)."""
    if rotor_xy is None:
        return params
    xy = np.array(rotor_xy, dtype=float)
    km = np.asarray(spin_km, dtype=float) if spin_km is not None else None
    if xy.shape != (4, 2):
        raise ValueError(f"the quadcopter dynamics has four rotors; got rotor geometry of shape {xy.shape}")
    if body_frame == "FRD":
        xy[:, 1] = -xy[:, 1]
        km_flu = -km if km is not None else None
    else:
        km_flu = km
    x0, y0 = qd.rotor_positions(params)
    own_km = -np.asarray(params.spin, dtype=float) * float(params.k_Q) / float(params.k_T)
    if np.allclose(np.stack([np.asarray(x0), np.asarray(y0)], 1), xy, rtol=1e-9, atol=1e-12) and (
            km_flu is None or np.allclose(km_flu, own_km, rtol=1e-9, atol=1e-15)):
        return params
    over: dict[str, Any] = {"layout": "custom", "rotor_xy": xy}
    if km_flu is not None:
        over["spin"] = tuple(float(-np.sign(k)) if k != 0 else 1.0 for k in km_flu)
        over["k_Q"] = float(np.mean(np.abs(km_flu))) * float(params.k_T)
    return dataclasses.replace(params, **over)


class QuadModel(GreyBoxModel):
    """Multirotor thrust and torque balance from motor commands, on the dynamics' one quad model.

    The vehicle parameters of a fitted vector are ``self.vehicle_params(theta)`` =
    :func:`~sixdof.identify.mapping.params_from_theta` on ``self.params`` (a QuadParams with the log's rotor
    geometry): every spec has its ``path`` (``mass``, ``motor_tau``, ``body_drag[2]``,
    ``effects.thrust_factor[i]``, ...), with ``factor``/``offset`` for the unit conversions (PX4 forces in units
    of the hover weight m g, mass change as a fraction of m, FRD -> FLU sign flips of offsets and torques;
    Crazyflie mass change in kg on top of the nominal mass). The physics then comes from the dynamics, per
    sample (``jax.vmap``):

    * nominal rotor thrust of the logged command ``F0_i`` [N]: Crazyflie PWM -> rotor speed
      (:func:`~sixdof.dynamics.quadcopter.crazyflie_pwm_to_speed`, Förster 2015) -> ``rotor_thrusts`` of the
      nominal params; PX4: thrust-linear ``actuator_motors`` setpoints, F0_i = u_i / (n u_hover) m g;
    * true thrust ``F_i = S_i F0_i`` with ``S = rotor_thrust_scale(x, params, vbat)`` (thrust factor, battery
      ``(V / v_ref)^beta``, ground effect at the height ``h`` above take-off);
    * drag along the thrust axis: ``drag_force_body`` (rotor drag k_dz sum w, quadratic ``body_drag``) plus the
      ``linear_drag`` body force of ``effect_wrench``; external force from ``effect_wrench`` (world z);
    * torques: ``allocation_matrix`` columns (arm and rotor drag torque per newton of rotor thrust) plus the
      thrust-dependent ``effect_wrench`` torque (CoM offset) per unit rotor thrust, and the thrust-free
      ``effect_wrench`` torque (external torque, rotor drag moment of the body air velocity ``v_body``).

    The estimator around the model (how it meets logs without pitch):

    Channel ``f_thrust`` [m/s^2] (equation error, filtered at 4 Hz): measured |dv/dt + g e_z| (rotation
    invariant) against ``(lag_tau(sum_i F_i) + F_drag,z + F_ext,z) / m`` with the thrust axis taken as vertical
    in the drag / force projections (tilts of a few degrees) and the first-order thrust lag ``tau =
    params.motor_tau`` averaged exactly over the central-difference window of the measurement (commands held
    between samples).

    Channels ``thrust_center_x``, ``thrust_center_y`` [m] and ``yaw_arm`` [m] (output error on the commanded
    pattern, filtered at 2 Hz): measured ``sum F0_i r_i / sum F0_i`` and ``sum F0_i kappa_i / sum F0_i``
    (kappa_i yaw moment per newton) from the logged commands. At low frequency the attitude loop (with
    integrators) holds the true torques in balance, so the predicted commands solve per sample::

        sum_i F0_i = T0 (the logged collective),   sum_i S_i F0_i tau_unit_i + tau_0 = 0   (FLU)

    (tau_unit_i torque per newton of rotor i, tau_0 the thrust-free effect torque). A weak rotor then needs
    ~1/k more commanded thrust, a CoM offset moves the commanded thrust towards the nearer rotors, a constant
    external torque or the speed-proportional rotor drag moment shifts the pattern. The noise (controller
    transients, rotor aerodynamics) stays on the measured side.

    ``thrust_map`` "crazyflie" or "normalized" (PX4).
    """

    vehicle = "quad"
    kind = "quad"

    def __init__(self, params: qd.QuadParams | None = None, *, thrust_map: str = "crazyflie",
                 rotor_xy: np.ndarray | None = None, spin_km: np.ndarray | None = None, body_frame: str = "FLU",
                 hover_thrust: float = 0.5, rotor_radius: float | None = None, name: str = "crazyflie",
                 v_ref: float | None = None):
        super().__init__()
        base = params if params is not None else qd.crazyflie()
        over: dict[str, Any] = {}
        if v_ref is not None:
            over["v_ref"] = float(v_ref)
        elif thrust_map == "normalized":
            over["v_ref"] = CF_V_REF  # replaced by the mean airborne voltage in calibrate()
        if rotor_radius is not None:
            over["rotor_radius"] = float(rotor_radius)
        base = dataclasses.replace(base, **over) if over else base
        self.thrust_map = thrust_map
        self.body_frame = body_frame
        self.name = name
        self.hover_thrust = float(hover_thrust)
        if rotor_xy is None:
            x, y = qd.rotor_positions(base)
            rotor_xy = np.stack([np.asarray(x), np.asarray(y)], axis=1)
            if body_frame == "FRD":
                rotor_xy = rotor_xy * np.array([1.0, -1.0])
        self.rotor_xy = np.asarray(rotor_xy, dtype=float)
        self.n_rotors = self.rotor_xy.shape[0]
        if spin_km is None:  # yaw torque per newton of thrust in the model's frame (FLU: -s_i k_Q / k_T)
            spin_km = -np.asarray(base.spin, dtype=float) * float(base.k_Q) / float(base.k_T)
            if body_frame == "FRD":
                spin_km = -spin_km
        self.yaw_per_thrust = np.asarray(spin_km, dtype=float)
        self.params = airframe_params(base, self.rotor_xy, self.yaw_per_thrust, body_frame)
        normalized = thrust_map == "normalized"
        self.normalized = normalized
        self.channels = ("f_thrust", "thrust_center_x", "thrust_center_y", "yaw_arm")
        self.units = {"f_thrust": "m/s^2", "thrust_center_x": "m", "thrust_center_y": "m", "yaw_arm": "m"}
        t_unit = "1" if normalized else "N*m"
        self.torque_unit = t_unit
        p = self.params
        L = float(np.mean(np.hypot(self.rotor_xy[:, 0], self.rotor_xy[:, 1])))
        self.arm = L
        m0 = float(p.mass)
        W = m0 * float(p.gravity)  # N, nominal weight: the PX4 unit of forces
        self.weight = W
        weight = 1.0 if normalized else W
        fW = W if normalized else 1.0  # model unit -> SI factor of forces, drag coefficients and torques
        flip = (1.0, -1.0, -1.0) if body_frame == "FRD" else (1.0, 1.0, 1.0)  # FRD -> FLU
        t_scale = weight * L
        nr = self.n_rotors
        S: list[ParamSpec] = []
        S.append(ParamSpec("battery_exponent", "1", 0.0, -3.0, 6.0, 1.0,
                           "thrust ~ (V_bat / V_ref)^beta (V_ref: params.v_ref)", "effects.battery_exponent"))
        for i in range(1, nr + 1):
            S.append(ParamSpec(f"thrust_factor_{i}", "1", 1.0, 0.3, 1.5, 0.1, f"rotor {i} thrust relative to nominal",
                               f"effects.thrust_factor[{i - 1}]"))
        S.append(ParamSpec("com_offset_x", "m", 0.0, -0.5 * L, 0.5 * L, 0.05 * L,
                           f"CoM offset along body x ({body_frame})", "effects.com_offset[0]", flip[0]))
        S.append(ParamSpec("com_offset_y", "m", 0.0, -0.5 * L, 0.5 * L, 0.05 * L,
                           f"CoM offset along body y ({body_frame})", "effects.com_offset[1]", flip[1]))
        if normalized:
            S.append(ParamSpec("mass_change", "1", 0.0, -0.5, 1.0, 0.05, "mass change as a fraction of the nominal mass",
                               "mass", m0, m0))
        else:
            S.append(ParamSpec("mass_change", "kg", 0.0, -0.5 * m0, 1.5 * m0, 0.05 * m0, "mass change [kg]",
                               "mass", 1.0, m0))
        w_unit = "1/(m/s)" if normalized else "kg/s"
        q_unit = "1/(m/s)^2" if normalized else "kg/m"
        S.append(ParamSpec("drag_linear", w_unit, 0.0, -0.2 * weight, 2.0 * weight, 0.02 * weight,
                           "extra linear drag along the thrust axis", "effects.linear_drag[2]", fW))
        S.append(ParamSpec("drag_quadratic", q_unit, 0.0, 0.0, 2.0 * weight, 0.02 * weight,
                           "quadratic drag along the thrust axis", "body_drag[2]", fW,
                           float(np.asarray(p.body_drag)[2])))
        tau0 = float(p.motor_tau)
        S.append(ParamSpec("motor_tau", "s", tau0, 1e-4, 0.5, 0.01, "first-order motor (thrust) time constant",
                           "motor_tau"))
        S.append(ParamSpec("external_force_z", "N" if not normalized else "1", 0.0, -0.5 * weight, 0.5 * weight,
                           0.02 * weight, "constant external force along the thrust axis (world up)",
                           "effects.external_force[2]", fW))
        for j, ax in enumerate("xyz"):
            S.append(ParamSpec(f"external_torque_{ax}", t_unit, 0.0, -0.5 * t_scale, 0.5 * t_scale, 0.01 * t_scale,
                               f"constant external torque about body {ax} ({body_frame})",
                               f"effects.external_torque[{j}]", flip[j] * fW))
        S.append(ParamSpec("ground_effect_gain", "1", 0.0, 0.0, 30.0, 1.0,
                           "K_ge in G(h) = 1 / (1 - K_ge (R/4h)^2)", "effects.ground_effect_gain"))
        S.append(ParamSpec("rotor_drag_moment", t_unit + "/(m/s)", 0.0, -0.5 * t_scale, 0.5 * t_scale,
                           0.01 * t_scale, "roll/pitch moment per horizontal body speed (blade flapping, rotor "
                           "drag above the CoM); > 0 tilts the vehicle back against its motion",
                           "effects.rotor_drag_moment", fW))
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
        self._terms_fn: Any = None
        self._thrust_fn: Any = None

    # -- parameters
    @property
    def v_ref(self) -> float:
        """Reference battery voltage [V] of the battery effect (``params.v_ref``)."""
        return float(self.params.v_ref)

    @v_ref.setter
    def v_ref(self, value: float) -> None:
        self.params = dataclasses.replace(self.params, v_ref=float(value))

    @property
    def rotor_radius(self) -> float:
        return float(self.params.rotor_radius)

    def vehicle_params(self, theta: Any, *, keep_neutral: bool = False, validate: bool = True) -> qd.QuadParams:
        """The QuadParams of a full parameter vector (or name -> value dict, missing names neutral):
        :func:`~sixdof.identify.mapping.params_from_theta`, with ``motor_tau_up`` scaled like ``motor_tau``
        (``validate=False``: the fit's inner loop, see there)."""
        if isinstance(theta, Mapping):
            theta = self.theta_from(dict(theta))
        tau = self.spec("motor_tau")
        ratio = (tau.offset + tau.factor * theta[self.names.index("motor_tau")]) / self.params.motor_tau
        return params_from_theta(self.params, self.specs, theta, QUAD_EFFECTS, keep_neutral=keep_neutral,
                                 validate=validate, extra={"motor_tau_up": self.params.motor_tau_up * ratio})

    # -- nominal thrust map (theta-independent: the logged commands)
    def rotor_speeds(self, cmd: np.ndarray) -> np.ndarray:
        """Rotor speeds (N, 4) [rad/s] of logged Crazyflie PWM commands (zeros for the normalized PX4 map:
        thrust-linear setpoints carry no rotor speed)."""
        if self.normalized:
            return np.zeros_like(np.asarray(cmd, dtype=float))
        return np.asarray(qd.crazyflie_pwm_to_speed(np.clip(np.asarray(cmd, dtype=float), 0.0, 65535.0)))

    def nominal_thrust(self, cmd: np.ndarray, h: np.ndarray | None = None) -> np.ndarray:
        """Per-rotor nominal thrust F0 (N, n_rotors) [N] of the logged commands at heights ``h`` [m]."""
        cmd = np.asarray(cmd, dtype=float)
        if self.normalized:
            return np.clip(cmd, 0.0, None) / (self.n_rotors * self.hover_thrust) * self.weight
        jax = enable_x64()
        import jax.numpy as jnp

        n = cmd.shape[0]
        w = _pad_rows(self.rotor_speeds(cmd))
        X = _pad_rows(self._states(n, h, None))
        if self._thrust_fn is None:
            self._thrust_fn = jax.jit(jax.vmap(qd.rotor_thrusts, in_axes=(0, 0, None)))
        return np.asarray(self._thrust_fn(jnp.asarray(w), jnp.asarray(X), self.params))[:n]

    def pattern(self, F0: np.ndarray) -> np.ndarray:
        """Commanded-pattern channels (N, 3): centre of thrust x, y [m] and yaw moment arm [m] (model frame)."""
        T0 = np.maximum(F0.sum(axis=1), 1e-12)
        return np.stack([F0 @ self.rotor_xy[:, 0], F0 @ self.rotor_xy[:, 1], F0 @ self.yaw_per_thrust], axis=1) / T0[:, None]

    def measured_channels(self, cmd: np.ndarray) -> np.ndarray:
        """The three pattern channels computed from logged commands (nominal map)."""
        return self.pattern(self.nominal_thrust(cmd))

    @staticmethod
    def _states(n: int, h: np.ndarray | None, vz: np.ndarray | None) -> np.ndarray:
        """(n, 13) states for the per-sample dynamics calls: height h (z, for the ground effect and density),
        vertical velocity, level attitude (the estimator's thrust-axis-vertical approximation)."""
        X = np.zeros((n, 13))
        X[:, 2] = 10.0 if h is None else h
        if vz is not None:
            X[:, 5] = vz
        X[:, 6] = 1.0
        return X

    def _cache(self, data: ModelData) -> dict:
        c = data.meta.get("_quad_cache")
        # the cache belongs to one ModelData: subset() / concat_data() copy ``meta``, so check the owner too
        if (c is None or c.get("model") is not self or c.get("params") is not self.params
                or c.get("owner") != id(data) or c["T0"].shape[0] != data.n):
            cmd = data.inputs["cmd"]
            n = cmd.shape[0]
            h = data.inputs.get("h")
            vz = data.inputs.get("vz")
            vz = np.zeros(n) if vz is None else np.asarray(vz, dtype=float)
            F0 = self.nominal_thrust(cmd, h)
            V = data.inputs.get("vbat")
            V = np.full(n, self.v_ref) if V is None else np.clip(np.asarray(V, dtype=float), 0.5, None)
            vb = data.inputs.get("v_body")
            VB = np.zeros((n, 3))
            if vb is not None:
                VB[:, 0] = vb[:, 0]
                VB[:, 1] = -vb[:, 1] if self.body_frame == "FRD" else vb[:, 1]
            VB[:, 2] = vz  # up in both: FLU body z (thrust axis) ~ world up
            c = {"model": self, "params": self.params, "owner": id(data), "F0": F0, "T0": F0.sum(axis=1), "W": self.rotor_speeds(cmd),
                 "X": self._states(n, h, vz), "V": V, "VB": VB}
            data.meta["_quad_cache"] = c
        return c

    def _terms(self):
        """Jitted per-sample dynamics terms for (params, X, W, V, VB, F0, T0): the true thrust sum
        ``sum_i S_i F0_i`` (N,) [N], the drag + effect force along the thrust axis (N,) [N] and the commanded
        pattern (N, 3) that balances the true torques (see the class docstring)."""
        if self._terms_fn is None:
            jax = enable_x64()
            import jax.numpy as jnp

            from sixdof.dynamics.mixer import allocation_matrix
            from sixdof.dynamics.quad_effects import effect_wrench, rotor_thrust_scale

            rx, ry = jnp.asarray(self.rotor_xy[:, 0]), jnp.asarray(self.rotor_xy[:, 1])
            km = jnp.asarray(self.yaw_per_thrust)

            def one(p, x, w, v, vb, F0, T0):
                S = rotor_thrust_scale(x, p, v)
                z4 = jnp.zeros(4)
                f_w, f_b, tau0 = effect_wrench(x, z4, vb, p)
                A = allocation_matrix(p)  # rows T, tau_x, tau_y, tau_z per w_i^2 (FLU)
                unit = []
                for i in range(4):
                    e = z4.at[i].set(1.0)
                    unit.append(A[1:, i] / A[0, i] + effect_wrench(x, e, vb, p)[2] - tau0)
                drag = qd.drag_force_body(vb, w, p, p.ground_altitude + x[2])
                # commanded pattern that balances the true torques: M F0' = [T0, -tau_0]
                M = jnp.concatenate([jnp.ones((1, 4)), jnp.stack(unit, axis=1) * S[None, :]], axis=0)
                F0p = jnp.linalg.solve(M, jnp.concatenate([T0[None], -tau0]))
                Tp = jnp.maximum(jnp.sum(F0p), 1e-12)
                pat = jnp.stack([F0p @ rx, F0p @ ry, F0p @ km]) / Tp
                return jnp.sum(S * F0), drag[2] + f_b[2] + f_w[2], pat

            self._terms_fn = jax.jit(jax.vmap(one, in_axes=(None, 0, 0, 0, 0, 0, 0)))
        return self._terms_fn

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

    #: parameters :meth:`predict` accepts per sample (``per_sample``): the per-file nuisance fast path of
    #: :class:`~sixdof.identify.loop.GroupNuisanceModel`
    per_sample_params = ("mass_change",)

    def predict(self, theta: np.ndarray, data: ModelData,
                per_sample: Mapping[str, np.ndarray] | None = None) -> np.ndarray:
        """Raw channels (N, 4); ``per_sample`` {"mass_change": (N,)} replaces that parameter sample by sample
        (the mass enters only the thrust channel's division)."""
        c = self._cache(data)
        p = self.vehicle_params(theta, keep_neutral=True, validate=False)
        n_ = data.n
        if "padded" not in c:
            c["padded"] = tuple(_pad_rows(c[k]) for k in ("X", "W", "V", "VB", "F0", "T0"))
        thrust, fz, pat = (np.asarray(a)[:n_] for a in self._terms()(p, *c["padded"]))
        # vertical channel: sum of true thrusts through the motor lag, drag and external force along the axis
        mass: Any = float(p.mass)
        if per_sample and "mass_change" in per_sample:
            sp = self.spec("mass_change")
            mass = sp.offset + sp.factor * np.asarray(per_sample["mass_change"], dtype=float)
        f = (self._lag(thrust, float(p.motor_tau), data) + fz) / mass
        return np.concatenate([f[:, None], pat], axis=1)

"""Full-state equation-error quadcopter model of the calibration loop (13-state + rotor speeds logs; ENU/FLU).

Like :class:`~sixdof.identify.marine_model.MarineModel`: the measured channels are the smoothed derivatives of
the logged world velocity and body rates, the prediction is :func:`sixdof.dynamics.quadcopter.quad_derivative`
at the logged state, rotor speeds and battery voltage with the parameters that
:func:`sixdof.identify.mapping.params_from_theta` makes of the fitted vector. Nothing here is physics: the
model *is* the dynamics, so ``sixdof.identify.load`` gives the envs exactly the fitted model.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Mapping, Sequence

import numpy as np

from sixdof.dynamics import quadcopter as qd
from sixdof.dynamics.quad_effects import QUAD_EFFECTS
from sixdof.identify.greybox import GreyBoxModel
from sixdof.identify.mapping import params_from_theta
from sixdof.identify.model_data import Effect, ModelData, ParamSpec

__all__ = ["QuadStateModel"]


class QuadStateModel(GreyBoxModel):
    """Quadcopter full-state equation error: channels ``v_dot_x, v_dot_y, v_dot_z`` [m/s^2, world ENU] and
    ``omega_dot_x, omega_dot_y, omega_dot_z`` [rad/s^2, body FLU], measured by central differences of the
    logged ``v`` and ``omega`` (filtered at ``fc``) against ``quad_derivative(x, w, params_from_theta(...),
    vbat=V)[3:6], [10:13]`` (``jax.vmap`` over samples, one ``jit`` per data length, forward-mode Jacobians).

    Parameters (each with its ``path`` in :class:`~sixdof.dynamics.quadcopter.QuadParams`): ``mass_change``
    [kg] (``mass``, offset the nominal mass), ``thrust_factor_1..4`` (``effects.thrust_factor[i]``),
    ``battery_exponent``, ``com_offset_x/y`` [m, FLU], ``drag_linear_x/y/z`` [kg/s, FLU]
    (``effects.linear_drag``), ``drag_quadratic_x/y/z`` [kg/m] (``body_drag``), ``external_force_x/y/z``
    [N, ENU], ``external_torque_x/y/z`` [N m, FLU], ``ground_effect_gain``, ``rotor_drag_moment``
    [N m/(m/s)]. Rotor speeds are measured, so the motor lag is not part of this model.
    """

    vehicle = "quad"
    kind = "quad_state"
    body_frame = "FLU"
    channels = ("v_dot_x", "v_dot_y", "v_dot_z", "omega_dot_x", "omega_dot_y", "omega_dot_z")
    units = {"v_dot_x": "m/s^2", "v_dot_y": "m/s^2", "v_dot_z": "m/s^2", "omega_dot_x": "rad/s^2",
             "omega_dot_y": "rad/s^2", "omega_dot_z": "rad/s^2"}

    def __init__(self, params: qd.QuadParams | None = None, *, v_ref: float | None = None):
        super().__init__()
        p = params if params is not None else qd.crazyflie()
        if v_ref is not None:
            p = dataclasses.replace(p, v_ref=float(v_ref))
        self.params = p
        m0 = float(p.mass)
        W = m0 * float(p.gravity)
        L = float(p.arm_length)
        bd = np.asarray(p.body_drag, dtype=float)
        S: list[ParamSpec] = [
            ParamSpec("mass_change", "kg", 0.0, -0.5 * m0, 1.5 * m0, 0.05 * m0, "mass change [kg]", "mass", 1.0, m0),
            ParamSpec("battery_exponent", "1", 0.0, -3.0, 6.0, 1.0, "thrust ~ (V_bat / V_ref)^beta",
                      "effects.battery_exponent"),
        ]
        for i in range(1, 5):
            S.append(ParamSpec(f"thrust_factor_{i}", "1", 1.0, 0.3, 1.5, 0.1, f"rotor {i} thrust relative to nominal",
                               f"effects.thrust_factor[{i - 1}]"))
        for j, ax in enumerate("xy"):
            S.append(ParamSpec(f"com_offset_{ax}", "m", 0.0, -0.5 * L, 0.5 * L, 0.05 * L,
                               f"CoM offset along body {ax} (FLU)", f"effects.com_offset[{j}]"))
        for j, ax in enumerate("xyz"):
            S.append(ParamSpec(f"drag_linear_{ax}", "kg/s", 0.0, -0.2 * W, 2.0 * W, 0.02 * W,
                               f"extra linear drag along body {ax} (FLU)", f"effects.linear_drag[{j}]"))
        for j, ax in enumerate("xyz"):
            S.append(ParamSpec(f"drag_quadratic_{ax}", "kg/m", 0.0, 0.0, 2.0 * W, 0.02 * W,
                               f"quadratic body drag along body {ax} (FLU; added to the nominal)",
                               f"body_drag[{j}]", 1.0, float(bd[j])))
        for j, ax in enumerate("xyz"):
            S.append(ParamSpec(f"external_force_{ax}", "N", 0.0, -0.5 * W, 0.5 * W, 0.02 * W,
                               f"constant external force along world {ax} (ENU)", f"effects.external_force[{j}]"))
        for j, ax in enumerate("xyz"):
            S.append(ParamSpec(f"external_torque_{ax}", "N*m", 0.0, -0.5 * W * L, 0.5 * W * L, 0.01 * W * L,
                               f"constant external torque about body {ax} (FLU)", f"effects.external_torque[{j}]"))
        S.append(ParamSpec("ground_effect_gain", "1", 0.0, 0.0, 30.0, 1.0, "K_ge in G(h) = 1 / (1 - K_ge (R/4h)^2)",
                           "effects.ground_effect_gain"))
        S.append(ParamSpec("rotor_drag_moment", "N*m/(m/s)", 0.0, -0.5 * W * L, 0.5 * W * L, 0.01 * W * L,
                           "moment k (v_y, -v_x, 0) of the body air velocity", "effects.rotor_drag_moment"))
        self.specs = S
        E: dict[str, Effect] = {}

        def add(e: Effect) -> None:
            E[e.key] = e

        add(Effect("battery_thrust", "battery_thrust", ("battery_exponent",),
                   "rotor thrust depends on the battery voltage", {}, ("vbat",)))
        for i in range(1, 5):
            add(Effect(f"rotor_thrust_loss@{i}", "rotor_thrust_loss", (f"thrust_factor_{i}",),
                       f"rotor {i} produces a different thrust than nominal", {"rotor": i}))
        add(Effect("com_offset", "com_offset", ("com_offset_x", "com_offset_y"),
                   "centre of mass offset from the rotor centroid (z not observable, reported 0)", {"offset_m": True}))
        add(Effect("mass_change", "mass_change", ("mass_change",), "total mass differs from nominal"))
        add(Effect("linear_drag", "linear_drag", ("drag_linear_x", "drag_linear_y", "drag_linear_z"),
                   "extra drag linear in the body air velocity"))
        add(Effect("quadratic_drag", "quadratic_drag", ("drag_quadratic_x", "drag_quadratic_y", "drag_quadratic_z"),
                   "quadratic body drag differs from nominal"))
        add(Effect("external_force", "external_force", ("external_force_x", "external_force_y", "external_force_z"),
                   "constant external force (wind, tether)", prior=1))
        add(Effect("external_torque@z", "external_torque", ("external_torque_z",),
                   "constant external yaw torque", {"axis": "z"}))
        add(Effect("external_torque@xy", "external_torque", ("external_torque_x", "external_torque_y"),
                   "constant external roll/pitch torque", {"axis": "xy"}, prior=1))
        add(Effect("ground_effect", "ground_effect", ("ground_effect_gain",), "thrust gain close to the ground"))
        add(Effect("rotor_drag_moment", "rotor_drag_moment", ("rotor_drag_moment",),
                   "roll/pitch moment proportional to the horizontal body air velocity"))
        self.effects = E
        self.nominal_free = []
        self._compiled: dict[int, Any] = {}

    @property
    def v_ref(self) -> float:
        return float(self.params.v_ref)

    @v_ref.setter
    def v_ref(self, value: float) -> None:
        self.params = dataclasses.replace(self.params, v_ref=float(value))
        self._compiled = {}

    def vehicle_params(self, theta: Any, *, keep_neutral: bool = False) -> qd.QuadParams:
        """QuadParams of a full parameter vector (or name -> value dict): :func:`params_from_theta`."""
        if isinstance(theta, Mapping):
            theta = self.theta_from(dict(theta))
        return params_from_theta(self.params, self.specs, theta, QUAD_EFFECTS, keep_neutral=keep_neutral)

    # -- JAX model
    def _build(self):
        from sixdof.identify.quad_model import enable_x64

        jax = enable_x64()
        import jax.numpy as jnp

        base, specs = self.params, self.specs

        def pred(theta, X, W, V):
            p = params_from_theta(base, specs, theta, QUAD_EFFECTS, keep_neutral=True)

            def one(x, w, v):
                d = qd.quad_derivative(x, w, p, vbat=v)
                return jnp.concatenate([d[3:6], d[10:13]])

            return jax.vmap(one)(X, W, V)

        def jvp_cols(theta, X, W, V, T):
            fun = lambda th: pred(th, X, W, V)  # noqa: E731
            return jax.vmap(lambda t: jax.jvp(fun, (theta,), (t,))[1], in_axes=1, out_axes=-1)(T)

        return jax.jit(pred), jax.jit(jvp_cols)

    def _fns(self, data: ModelData):
        if data.n not in self._compiled:
            self._compiled[data.n] = self._build()
        return self._compiled[data.n]

    def _args(self, theta: np.ndarray, data: ModelData):
        import jax.numpy as jnp

        V = data.inputs.get("vbat")
        V = np.full(data.n, self.v_ref) if V is None else V
        return jnp.asarray(theta, dtype=jnp.float64), data.inputs["x"], data.inputs["w"], V

    def predict(self, theta: np.ndarray, data: ModelData) -> np.ndarray:
        return np.asarray(self._fns(data)[0](*self._args(theta, data)))

    #: Jacobians of at most this many parameters use one compiled batch of forward-mode JVPs (padded)
    JVP_COLUMNS = 8

    def jacobian(self, theta: np.ndarray, data: ModelData, names: Sequence[str]) -> np.ndarray:
        import jax.numpy as jnp

        idx = self.index(names)
        if len(idx) == 0:
            return np.zeros((data.n, len(self.channels), 0))
        _, jvp = self._fns(data)
        cols = []
        for k0 in range(0, len(idx), self.JVP_COLUMNS):
            chunk = idx[k0:k0 + self.JVP_COLUMNS]
            T = np.zeros((len(self.specs), self.JVP_COLUMNS))
            T[chunk, np.arange(len(chunk))] = 1.0
            cols.append(np.asarray(jvp(*self._args(theta, data), jnp.asarray(T)))[:, :, : len(chunk)])
        return data.filt(np.concatenate(cols, axis=2))

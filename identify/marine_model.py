"""Grey-box Fossen 6-DoF marine model of the calibration loop (REMUS 100 AUV, BlueROV2 Heavy ROV; NED/FRD)."""

from __future__ import annotations

import dataclasses
from typing import Any, Sequence

import numpy as np

from sixdof.identify.greybox import GreyBoxModel
from sixdof.identify.model_data import Effect, ModelData, ParamSpec

__all__ = ["MarineModel"]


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



"""Grey-box Fossen 6-DoF marine model of the calibration loop (REMUS 100 AUV, BlueROV2 Heavy ROV; NED/FRD).

The model has no equations of its own: every parameter names its ``path`` in the vehicle's dynamics
parameters (``"effects.current_ned[0]"``, ``"effects.thrust_factor[4]"``, ...), the fitted vector is mapped by
:func:`sixdof.identify.mapping.params_from_theta` into an :class:`~sixdof.dynamics.auv.AUVParams` /
:class:`~sixdof.dynamics.rov.ROVParams` with ``.effects`` set, and the prediction is the vehicle's one
derivative (:func:`sixdof.dynamics.auv.auv_derivative` / :func:`sixdof.dynamics.rov.rov_derivative`, which
apply the physical and actuator effects) on those parameters. The sensor effects are undone on the data with
the dynamics' sensor functions (:func:`sixdof.dynamics.marine_effects.measured_velocity`,
:func:`~sixdof.dynamics.marine_effects.sensor_delay`).
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from sixdof.identify.greybox import GreyBoxModel
from sixdof.identify.model_data import Effect, ModelData, ParamSpec

__all__ = ["MarineModel", "marine_registry", "delayed_rows"]

_XYZ = "xyz"


def marine_registry(vehicle: str) -> Any:
    """The dynamics' effect registry of ``vehicle`` ("auv": AUV_EFFECTS, "rov": ROV_EFFECTS)."""
    from sixdof.dynamics.marine_effects import AUV_EFFECTS, ROV_EFFECTS

    if vehicle not in ("auv", "rov"):
        raise ValueError(f"vehicle must be 'auv' or 'rov', got {vehicle!r}")
    return AUV_EFFECTS if vehicle == "auv" else ROV_EFFECTS


def delayed_rows(U: Any, s: Any) -> Any:
    """Rows of ``U`` (N, m; JAX) delayed by ``s`` samples (traced, >= 0), linearly interpolated; before the
    first row its value is held."""
    import jax.numpy as jnp

    i = jnp.floor(s)
    f = s - i
    idx = jnp.arange(U.shape[0]) - i.astype(jnp.int32)
    i0 = jnp.clip(idx, 0, U.shape[0] - 1)
    i1 = jnp.clip(idx - 1, 0, U.shape[0] - 1)
    return (1.0 - f) * U[i0] + f * U[i1]


class MarineModel(GreyBoxModel):
    """Fossen 6-DoF marine model (``vehicle`` "auv" = REMUS 100, "rov" = BlueROV2 Heavy), equation error on
    the body acceleration: measured ``nu_dot`` (smoothed derivative of the measured body velocity) vs
    ``nu_dot`` of the vehicle's derivative on :meth:`vehicle_params` (theta) at the measured state (NED world,
    FRD body; channels du, dv, dw [m/s^2], dp, dq, dr [rad/s^2]). JAX: ``jax.vmap`` over samples, one ``jit``
    per model and data length.

    Library (parameter names -> effect path; each neutral at 0 or 1): ``ocean_current`` (current_n, current_e
    [m/s] -> ``current_ned[0:2]``), ``buoyancy_offset`` [N], ``cg_offset`` / ``cb_offset`` (x, y, z [m, FRD]),
    ``added_mass_mismatch``, ``linear_damping_mismatch``, ``quadratic_damping_mismatch`` (scales),
    ``actuator_dead_zone`` (dead_zone -> ``dead_band``: ROV thruster force [N], AUV fins [rad]),
    ``velocity_sensor_bias`` (DVL bias u, v, w [m/s]), ``sensor_delay`` [s], ``thruster_loss`` (ROV:
    thrust_factor_i -> ``thrust_factor[i-1]``, i 1-based; AUV: thrust_factor_1 -> ``propeller_factor``), AUV
    only: ``fin_effectiveness@rudder`` / ``@stern`` (lift scale of a fin pair), ``hull_lift_mismatch`` and
    ``munk_moment_mismatch`` (``munk_moment_scale``); ``mass_change`` [kg] (path ``mass``, weight included).
    """

    kind = "marine"
    body_frame = "FRD"
    channels: tuple[str, ...] = ("du", "dv", "dw", "dp", "dq", "dr")
    units = {"du": "m/s^2", "dv": "m/s^2", "dw": "m/s^2", "dp": "rad/s^2", "dq": "rad/s^2", "dr": "rad/s^2"}

    def __init__(self, vehicle: str = "rov", params: Any = None):
        super().__init__()
        from sixdof.dynamics import auv as _auv
        from sixdof.dynamics import rov as _rov
        from sixdof.dynamics.marine_effects import SENSOR_DELAY_MAX

        self.registry = marine_registry(vehicle)
        self.vehicle = vehicle
        self.params = params if params is not None else (_auv.remus100() if vehicle == "auv" else _rov.bluerov2_heavy())
        self._mod = _auv if vehicle == "auv" else _rov
        rov = vehicle == "rov"
        S: list[ParamSpec] = []
        S.append(ParamSpec("current_n", "m/s", 0.0, -2.0, 2.0, 0.05, "ocean current, north (NED x)",
                           "effects.current_ned[0]"))
        S.append(ParamSpec("current_e", "m/s", 0.0, -2.0, 2.0, 0.05, "ocean current, east (NED y)",
                           "effects.current_ned[1]"))
        W = float(self.params.mass) * 9.81
        S.append(ParamSpec("buoyancy_offset", "N", 0.0, -0.5 * W, 0.5 * W, 0.01 * W, "buoyancy change Delta B",
                           "effects.buoyancy_offset"))
        # CG / CB shifts: a payload or ballast moved (bounds ~ 1/10 of the frame: BlueROV2 0.46 m wide, REMUS
        # 0.19 m diameter, 1.6 m long)
        lim = (0.05, 0.05, 0.05) if rov else (0.1, 0.02, 0.02)
        for which, what in (("cg", "centre of gravity"), ("cb", "centre of buoyancy")):
            for j, ax in enumerate(_XYZ):
                S.append(ParamSpec(f"{which}_offset_{ax}", "m", 0.0, -lim[j], lim[j], 0.002,
                                   f"{what} shift along body {ax} (FRD)", f"effects.{which}_offset[{j}]"))
        S.append(ParamSpec("added_mass_scale", "1", 1.0, 0.1, 5.0, 0.1, "added-mass matrix scale",
                           "effects.added_mass_scale"))
        S.append(ParamSpec("damping_linear_scale", "1", 1.0, 0.0, 10.0, 0.1, "linear damping scale",
                           "effects.damping_linear_scale"))
        S.append(ParamSpec("damping_quadratic_scale", "1", 1.0, 0.0, 10.0, 0.1, "quadratic damping scale",
                           "effects.damping_quadratic_scale"))
        if rov:
            S.append(ParamSpec("dead_zone", "N", 0.0, 0.0, 20.0, 0.5, "thruster force dead band", "effects.dead_band"))
        else:
            S.append(ParamSpec("dead_zone", "rad", 0.0, 0.0, 0.2, 0.005, "fin deflection dead band",
                               "effects.dead_band"))
        for j, ax in enumerate("uvw"):
            S.append(ParamSpec(f"velocity_bias_{ax}", "m/s", 0.0, -0.5, 0.5, 0.01, f"velocity sensor bias on {ax}",
                               f"effects.velocity_bias[{j}]"))
        S.append(ParamSpec("sensor_delay", "s", 0.0, 0.0, SENSOR_DELAY_MAX, 0.01,
                           "measurement delay relative to the controls", "effects.sensor_delay"))
        n_thr = 8 if rov else 1
        self.n_thrusters = n_thr
        for i in range(1, n_thr + 1):
            S.append(ParamSpec(f"thrust_factor_{i}", "1", 1.0, 0.0, 1.6, 0.1,
                               f"thruster {i} thrust relative to nominal" if rov else "propeller thrust factor",
                               f"effects.thrust_factor[{i - 1}]" if rov else "effects.propeller_factor"))
        if not rov:
            for j, fin in enumerate(("rudder", "stern")):
                S.append(ParamSpec(f"fin_effectiveness_{fin}", "1", 1.0, 0.0, 2.0, 0.05,
                                   f"lift of the {fin} pair relative to nominal", f"effects.fin_effectiveness[{j}]"))
            S.append(ParamSpec("hull_lift_scale", "1", 1.0, 0.0, 5.0, 0.1, "hull lift slope relative to nominal",
                               "effects.hull_lift_scale"))
            S.append(ParamSpec("munk_moment_scale", "1", 1.0, 0.0, 3.0, 0.1,
                               "Munk moment (destabilising added-mass Coriolis terms) relative to nominal",
                               "effects.munk_moment_scale"))
        m0 = float(self.params.mass)
        # a mass change (payload, flooding) also changes the weight W = m g: with buoyancy_offset it separates
        # by the inertia it adds
        S.append(ParamSpec("mass_change", "kg", 0.0, -0.3 * m0, 0.3 * m0, 0.01 * m0, "mass change (payload, flooding)",
                           "mass", 1.0, m0))
        self.specs = S
        E: dict[str, Effect] = {}

        def add(key: str, name: str, params: tuple[str, ...], desc: str, loc: dict | None = None, prior: int = 0):
            E[key] = Effect(key, name, params, desc, loc or {}, prior=prior)

        add("ocean_current", "ocean_current", ("current_n", "current_e"), "constant horizontal ocean current (NED)")
        add("buoyancy_offset", "buoyancy_offset", ("buoyancy_offset",),
            "buoyancy differs from nominal (ballast, trapped air, water density)")
        # W = B nominally: a CG and a CB shift give nearly the same restoring moment (only M_RB tells them
        # apart); on a tie the loop prefers the CG shift (a moved payload)
        add("cg_offset", "cg_offset", tuple(f"cg_offset_{a}" for a in _XYZ),
            "centre of gravity shifted (payload moved)", {"offset_m": "fitted", "offset_frame": "FRD"})
        add("cb_offset", "cb_offset", tuple(f"cb_offset_{a}" for a in _XYZ),
            "centre of buoyancy shifted (floats / ballast moved)", {"offset_m": "fitted", "offset_frame": "FRD"},
            prior=1)
        add("added_mass_mismatch", "added_mass_mismatch", ("added_mass_scale",), "added mass differs from nominal")
        add("linear_damping_mismatch", "linear_damping_mismatch", ("damping_linear_scale",),
            "linear damping differs from nominal")
        add("quadratic_damping_mismatch", "quadratic_damping_mismatch", ("damping_quadratic_scale",),
            "quadratic damping differs from nominal")
        add("actuator_dead_zone", "actuator_dead_zone", ("dead_zone",),
            "actuator dead band" + (" (thrusters)" if rov else " (fins)"))
        add("velocity_sensor_bias", "velocity_sensor_bias", ("velocity_bias_u", "velocity_bias_v", "velocity_bias_w"),
            "constant bias of the body-velocity sensor (DVL)")
        add("sensor_delay", "sensor_delay", ("sensor_delay",), "state measurements delayed relative to the control inputs")
        for i in range(1, n_thr + 1):
            key = f"thruster_loss@{i}" if rov else "thruster_loss"
            add(key, "thruster_loss", (f"thrust_factor_{i}",),
                f"thruster {i} produces a different thrust" if rov else "propeller thrust loss", {"thruster": i})
        if not rov:
            for fin in ("rudder", "stern"):
                add(f"fin_effectiveness@{fin}", "fin_effectiveness", (f"fin_effectiveness_{fin}",),
                    f"{fin} pair lift differs from nominal (damage, fouling, stall)", {"fin": fin})
            add("hull_lift_mismatch", "hull_lift_mismatch", ("hull_lift_scale",),
                "hull lift differs from nominal (appendages, trim)")
            add("munk_moment_mismatch", "munk_moment_mismatch", ("munk_moment_scale",),
                "Munk moment differs from nominal (hull shape, added mass)")
        add("mass_change", "mass_change", ("mass_change",), "mass differs from nominal (payload, flooding)", prior=1)
        self.effects = E
        self.nominal_free = []
        self._compiled: dict[int, Any] = {}

    # -- the one mapping into the dynamics
    def vehicle_params(self, theta: Any, *, keep_neutral: bool = False) -> Any:
        """The vehicle's dynamics parameters (``.effects`` set) for ``theta`` (vector in :attr:`names` order, or
        a dict name -> value; numpy values or JAX tracers): :func:`~sixdof.identify.mapping.params_from_theta`."""
        from sixdof.identify.mapping import params_from_theta

        if isinstance(theta, dict):
            theta = {**self.theta_dict(self.neutral()), **theta}
        return params_from_theta(self.params, self.specs, theta, self.registry, keep_neutral=keep_neutral)

    def derivative(self, x: Any, u: Any, params: Any) -> Any:
        """The vehicle's state derivative (13) at true state ``x`` and raw actuator outputs ``u`` (still water
        apart from the ``current_ned`` effect)."""
        return (self._mod.auv_derivative if self.vehicle == "auv" else self._mod.rov_derivative)(x, u, params)

    # -- JAX model
    def _build(self, n: int):
        import jax.numpy as jnp

        from sixdof.identify.quad_model import enable_x64

        jax = enable_x64()  # float64 like the envs' numpy backend

        from sixdof.dynamics.marine_effects import measured_velocity, sensor_delay

        def pred(theta, X, U, t_rel):
            p = self.vehicle_params(theta)
            # sensor effects, undone on the measured data: DVL bias (measured = true + bias) ...
            bias = measured_velocity(jnp.zeros(6, dtype=X.dtype), p)
            Xt = jnp.concatenate([X[:, :7], X[:, 7:13] - bias[None, :]], axis=1)
            # ... and delay d: the measured state at t is the true one of t - d, so pair it with u(t - d)
            Ud = _shift(U, t_rel, sensor_delay(p))
            return jax.vmap(lambda x, u: self.derivative(x, u, p)[7:13])(Xt, Ud)

        def _shift(U, t_rel, d):
            # linear interpolation of U (N, m) at t - d along the sample grid (t_rel: sample index * dt)
            dt = t_rel[1] - t_rel[0]
            # + half a sample: controls are held over [t_k, t_k+1) while the measured nu_dot at t_k is a
            # central difference over [t_k-1, t_k+1], i.e. it sees the mean of u_k-1 and u_k
            return delayed_rows(U, d / dt + 0.5)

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

"""One model per marine vehicle: the AUV/ROV envs integrate exactly ``auv_step`` / ``rov_step`` with the
effects of ``params.effects``, and every effect has the physics its registry entry states.

Frames: NED world, FRD body. Noise, sensor timing and the env's own current are off where a trajectory is
compared, so that the only difference between env and model is what the env does around the model
(actuator dynamics, which the test replays with :func:`sixdof.dynamics.actuators.actuator_stage_outputs`:
the lag's outputs at the RK4 stage times).
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import sixdof.envs  # noqa: F401  (registers the ids)
from sixdof.dynamics import auv as av
from sixdof.dynamics import marine
from sixdof.dynamics import marine_effects as me
from sixdof.dynamics import rov as rv
from sixdof.dynamics.actuators import actuator_stage_outputs
from sixdof.dynamics.rotations import euler_to_quat, quat_to_rotmat

QUIET = dict(sensor_noise=False, sensor_timing=False, current=False, backend="numpy")

ROV_CASES = {
    "current_ned": np.array([0.15, -0.1, 0.02]),
    "buoyancy_offset": np.array(-3.0),
    "cg_offset": np.array([0.01, -0.01, 0.02]),
    "cb_offset": np.array([0.0, 0.01, -0.01]),
    "added_mass_scale": np.array(1.4),
    "damping_linear_scale": np.array(0.5),
    "damping_quadratic_scale": np.array(1.7),
    "dead_band": np.array(3.0),
    "thrust_factor": np.array([1.0, 0.8, 0.55, 1.0, 0.9, 1.0, 0.7, 1.2]),
}
AUV_CASES = {
    "current_ned": np.array([0.1, 0.3, 0.0]),
    "buoyancy_offset": np.array(2.0),
    "cg_offset": np.array([0.01, 0.0, 0.005]),
    "cb_offset": np.array([0.0, 0.005, -0.005]),
    "added_mass_scale": np.array(0.8),
    "damping_linear_scale": np.array(1.5),
    "damping_quadratic_scale": np.array(0.7),
    "dead_band": np.array(0.03),
    "fin_effectiveness": np.array([0.6, 0.4]),
    "propeller_factor": np.array(0.7),
    "hull_lift_scale": np.array(0.5),
}


def _env_replay(env_id: str, actions: np.ndarray, effects: dict, **kw):
    """Max |x_env - x_model| over a rollout: the model integrates the env's own actuator outputs."""
    env = gym.make(env_id, disable_env_checker=True, **{**QUIET, **kw})
    u = env.unwrapped
    veh = dataclasses.replace(u.params.vehicle, effects=effects)
    p = dataclasses.replace(u.params, vehicle=veh)
    env.reset(seed=3, options={"params": p})
    task, prm = u.task, u.state.params
    rov = env_id.startswith("ROV")
    s = u.state.task
    x = np.asarray(s.x)
    act = s.thruster if rov else s.act
    h = prm.dt / prm.substeps
    err, moved = 0.0, 0.0
    for a in actions:
        a = np.clip(np.asarray(a.astype(np.float32), dtype=np.float64), -1.0, 1.0)  # what the env receives
        env.step(a.astype(np.float32))
        cmd = task.thrust_command(a, prm) if rov else task.command(a, prm)
        for _ in range(prm.substeps):
            act, out, mid, end = actuator_stage_outputs(act, cmd, prm.thruster if rov else prm.actuator, h)
            x = rv.rov_step(x, out, veh, h, u_mid=mid, u_end=end) if rov else av.auv_step(x, out, veh, h, u_mid=mid,
                                                                                         u_end=end)
        x_env = np.asarray(u.state.task.x)
        err = max(err, float(np.max(np.abs(x_env - x))))
        moved = max(moved, float(np.max(np.abs(x_env[7:13] - np.asarray(s.x)[7:13]))))
    env.close()
    return err, moved


@pytest.mark.parametrize("name", sorted(ROV_CASES))
def test_rov_env_integrates_rov_step_with_each_effect(name):
    rng = np.random.default_rng(1)
    A = np.repeat(rng.uniform(-0.3, 0.3, (6, 8)), 5, axis=0)
    err, moved = _env_replay("ROVStationKeep-v0", A, {name: ROV_CASES[name]})
    assert moved > 1e-2 and err < 1e-9, (name, err)


@pytest.mark.parametrize("name", sorted(AUV_CASES))
def test_auv_env_integrates_auv_step_with_each_effect(name):
    rng = np.random.default_rng(2)
    A = np.repeat(rng.uniform(-0.5, 0.5, (5, 3)), 5, axis=0)
    err, moved = _env_replay("AUVWaypoint-v0", A, {name: AUV_CASES[name]})
    assert moved > 1e-2 and err < 1e-9, (name, err)


def test_neutral_effect_values_reproduce_the_nominal_model_exactly():
    x = marine.make_state((0, 0, 3.0), (0.1, -0.2, 0.5), (0.3, -0.1, 0.05, 0.2, -0.1, 0.3))
    f = np.linspace(-30, 40, 8)
    for mod, step, reg, u, p0 in ((rv, rv.rov_step, me.ROV_EFFECTS, f, rv.bluerov2_heavy()),
                                  (av, av.auv_step, me.AUV_EFFECTS, np.array([0.1, -0.05, 1200.0]), av.remus100())):
        neutral = {k: s.neutral_value() for k, s in reg.items()}
        p1 = dataclasses.replace(p0, effects=neutral)
        a = step(x, u, p0, 0.1, np.array([0.1, 0.0, 0.0]), substeps=5)
        b = step(x, u, p1, 0.1, np.array([0.1, 0.0, 0.0]), substeps=5)
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-13)
        assert not np.allclose(step(x, u, dataclasses.replace(p0, effects={"buoyancy_offset": 5.0}), 0.1), a)


# ----------------------------------------------------------------------------------------------- physics
@pytest.mark.parametrize("vehicle", ["rov", "auv"])
def test_buoyancy_offset_gives_heave_acceleration_dB_over_m_plus_A33(vehicle):
    p = rv.bluerov2_heavy() if vehicle == "rov" else av.remus100()
    deriv = rv.rov_derivative if vehicle == "rov" else av.auv_derivative
    u = np.zeros(8 if vehicle == "rov" else 3)
    x = marine.make_state((0, 0, 5.0))
    dB = 4.0
    d0 = np.asarray(deriv(x, u, p))
    d1 = np.asarray(deriv(x, u, dataclasses.replace(p, effects={"buoyancy_offset": dB})))
    M = np.asarray((rv if vehicle == "rov" else av).mass_matrix(p))
    assert d1[9] - d0[9] == pytest.approx(-dB / M[2, 2], rel=1e-12)  # buoyancy acts up (-z_n): w_dot < 0
    np.testing.assert_allclose(np.delete(d1 - d0, 9), 0.0, atol=1e-12)


@pytest.mark.parametrize("vehicle", ["rov", "auv"])
def test_cg_offset_moves_the_weight_moment_and_the_rigid_body_mass(vehicle):
    mod = rv if vehicle == "rov" else av
    p = rv.bluerov2_heavy() if vehicle == "rov" else av.remus100()
    forces = (lambda x, q: rv.rov_forces(x, np.zeros(8), q)) if vehicle == "rov" else \
        (lambda x, q: av.auv_forces(x, np.zeros(3), q))
    c = np.array([0.02, -0.01, 0.015])
    q = dataclasses.replace(p, effects={"cg_offset": c})
    x = np.r_[0, 0, 5.0, euler_to_quat(0.3, -0.2, 1.0), np.zeros(6)]
    W = float(p.W)
    f_g = W * np.asarray(quat_to_rotmat(x[3:7]))[2, :]  # weight in body axes
    dg = np.asarray(forces(x, q)["restoring"]) - np.asarray(forces(x, p)["restoring"])
    np.testing.assert_allclose(dg[:3], 0.0, atol=1e-12)
    np.testing.assert_allclose(dg[3:], -np.cross(c, f_g), rtol=1e-10, atol=1e-12)  # g = -[f; r_g x f_g + ...]
    I_g = p.inertia if vehicle == "rov" else p.I_g
    M_A = np.diag(p.added_mass) if vehicle == "rov" else p.M_A
    np.testing.assert_allclose(mod.mass_matrix(q), marine.mass_matrix(p.mass, np.asarray(p.r_g) + c, I_g, M_A),
                               rtol=1e-14, atol=1e-14)


@pytest.mark.parametrize("vehicle", ["rov", "auv"])
@pytest.mark.parametrize("scale", [0.3, 3.0])
def test_damping_scales_keep_the_vehicle_passive(vehicle, scale):
    """Zero input, no restoring (W = B, r_g = r_b), still water: d/dt 1/2 nu^T M nu = -nu^T D(nu) nu <= 0 at
    any damping scale, and more damping removes the energy faster."""
    if vehicle == "rov":
        p = dataclasses.replace(rv.bluerov2_heavy(), B=rv.bluerov2_heavy().W, r_b=np.zeros(3))
        step, u = rv.rov_step, np.zeros(8)
    else:
        p = dataclasses.replace(av.remus100(), r_g=np.zeros(3))
        step, u = av.auv_step, np.zeros(3)
    x0 = marine.make_state((0, 0, 5.0), (0.2, 0.1, 0.3), (0.8, 0.3, -0.2, 0.5, -0.3, 0.4))

    def energies(q):
        M = np.asarray((rv if vehicle == "rov" else av).mass_matrix(q))
        x, out = x0, []
        for _ in range(100):
            x = step(x, u, q, 0.05, substeps=2)
            out.append(marine.kinetic_energy(x, M))
        return np.array(out)

    eff = {"damping_linear_scale": scale, "damping_quadratic_scale": scale}
    E = energies(dataclasses.replace(p, effects=eff))
    E1 = energies(p)
    assert np.all(np.diff(E) <= 1e-9 * E[0]) and E[-1] < 0.9 * E[0]
    assert (E[-1] < E1[-1]) == (scale > 1.0)


def test_auv_actuator_effects():
    p = av.remus100()
    x = marine.make_state((0, 0, 5.0), nu=(2.0, 0, 0, 0, 0, 0))
    u = np.array([0.1, -0.08, 1000.0])
    # fin effectiveness scales the fin lift: in straight flow the rudder side force and the stern-plane heave
    # force are pure lift
    f0 = av.auv_forces(x, u, p)
    f1 = av.auv_forces(x, u, dataclasses.replace(p, effects={"fin_effectiveness": np.array([0.5, 0.25])}))
    assert f1["tau_rudder"][1] == pytest.approx(0.5 * f0["tau_rudder"][1], rel=1e-12)
    assert f1["tau_stern"][2] == pytest.approx(0.25 * f0["tau_stern"][2], rel=1e-12)
    # propeller factor k == shaft speed sqrt(k) n; fin dead band on the fins only
    d_k = av.auv_derivative(x, u, dataclasses.replace(p, effects={"propeller_factor": 0.64}))
    np.testing.assert_allclose(d_k, av.auv_derivative(x, u * np.array([1, 1, 0.8]), p), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(me.apply_actuator_effects(u, dataclasses.replace(p, effects={"dead_band": 0.09})),
                               [0.01, 0.0, 1000.0], atol=1e-15)
    # hull lift scale == a scaled hull lift slope
    xs = marine.make_state((0, 0, 5.0), (0.1, 0.05, 0.2), (2.0, 0.2, -0.1, 0.1, 0.05, -0.1))
    np.testing.assert_allclose(av.auv_derivative(xs, u, dataclasses.replace(p, effects={"hull_lift_scale": 0.4})),
                               av.auv_derivative(xs, u, dataclasses.replace(p, hull_cl_alpha=0.4 * p.hull_cl_alpha)),
                               rtol=1e-12, atol=1e-12)


def test_rov_actuator_effects_and_current_are_applied_once():
    p = rv.bluerov2_heavy()
    k = ROV_CASES["thrust_factor"]
    q = dataclasses.replace(p, effects={"dead_band": 2.0, "thrust_factor": k})
    f = np.array([60.0, -1.0, 1.5, -10.0, 5.0, 0.0, -50.0, 2.5])
    want = k * me.dead_band(np.clip(f, p.thrust_min, p.thrust_max), 2.0)  # saturate, dead band, factor
    np.testing.assert_allclose(rv.thruster_forces(f, q), want, rtol=1e-15)
    x = marine.make_state((0, 0, 3.0), (0.1, 0.0, 0.3), (0.2, 0.0, 0.1, 0, 0, 0.1))
    np.testing.assert_allclose(rv.rov_derivative(x, f, q), rv.rov_derivative(x, want, p), rtol=1e-13, atol=1e-13)
    # the current_ned effect is the same as passing that current
    c = np.array([0.2, -0.1, 0.0])
    np.testing.assert_allclose(rv.rov_step(x, f, dataclasses.replace(p, effects={"current_ned": c}), 0.1, substeps=5),
                               rv.rov_step(x, f, p, 0.1, c, substeps=5), rtol=1e-13, atol=1e-13)


# ----------------------------------------------------------------------------------------------- registry
def test_effects_are_validated_naming_the_bad_value():
    with pytest.raises(ValueError, match="unknown rov effect"):
        rv.ROVParams(effects={"propeller_factor": 0.5})
    with pytest.raises(ValueError, match="thrust_factor"):
        rv.ROVParams(effects={"thrust_factor": np.ones(4)})
    with pytest.raises(ValueError, match="sensor_delay"):
        av.AUVParams(effects={"sensor_delay": 0.9})
    with pytest.raises(ValueError, match="dead_band"):
        av.AUVParams(effects={"dead_band": -0.1})
    with pytest.raises(ValueError, match="current_ned"):
        av.AUVParams(effects={"current_ned": np.array([np.nan, 0.0, 0.0])})
    p = rv.ROVParams(effects={"thrust_factor": [1.0] * 8})
    assert p.effects["thrust_factor"].dtype == np.float64 and not p.effects["thrust_factor"].flags.writeable


# ----------------------------------------------------------------------------------------------- JAX
def test_numpy_jax_parity_and_vmap_over_params_with_effects():
    jax = pytest.importorskip("jax")
    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    x = marine.make_state((0, 0, 3.0), (0.1, -0.05, 0.3), (0.3, 0.1, -0.05, 0.1, 0.0, 0.2))
    for step, p0, u, cases in ((rv.rov_step, rv.bluerov2_heavy(), np.linspace(-20, 30, 8), ROV_CASES),
                               (av.auv_step, av.remus100(), np.array([0.1, -0.05, 1100.0]), AUV_CASES)):
        ps = [dataclasses.replace(p0, effects={k: v * (1.0 + 0.1 * i) for k, v in cases.items()}) for i in range(3)]
        ref = np.stack([step(x, u, q, 0.1, substeps=5) for q in ps])
        batched = jax.tree_util.tree_map(lambda *a: jnp.stack([jnp.asarray(b) for b in a]), *ps)
        f = jax.jit(jax.vmap(lambda q: step(jnp.asarray(x), jnp.asarray(u), q, 0.1, substeps=5)))
        np.testing.assert_allclose(np.asarray(f(batched)), ref, rtol=1e-12, atol=1e-12)


def test_rov_env_task_numpy_and_jax_agree_with_effects():
    """The env's functional step (noise, sensors, current on) with effects: numpy and jitted JAX agree on the
    same noise draws (the state to 1e-9, the observations incl. DVL bias and sensor delay too)."""
    jax = pytest.importorskip("jax")
    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    from sixdof.envs.rov import ROVTask

    eff = {k: ROV_CASES[k] for k in ("current_ned", "buoyancy_offset", "thrust_factor", "dead_band", "cg_offset")}
    eff.update(velocity_bias=np.array([0.05, -0.02, 0.01]), sensor_delay=np.array(0.15))
    task = ROVTask()
    p = dataclasses.replace(task.default_params(), vehicle=rv.ROVParams(effects=eff))
    rng = np.random.default_rng(0)
    rn, ru = task.reset_noise(p)
    sn, su = task.step_noise(p)
    n0, u0 = rng.standard_normal(rn), rng.uniform(size=ru)
    s_np, _ = task.reset(p, n0, u0)
    s_j, _ = jax.jit(task.reset)(p, jnp.asarray(n0), jnp.asarray(u0))
    step = jax.jit(task.step)
    for _ in range(12):
        a, n, u = rng.uniform(-0.3, 0.3, 8), rng.standard_normal(sn), rng.uniform(size=su)
        r_np = task.step(s_np, a, p, n, u)
        r_j = step(s_j, jnp.asarray(a), p, jnp.asarray(n), jnp.asarray(u))
        s_np, s_j = r_np.state, r_j.state
        np.testing.assert_allclose(np.asarray(s_j.x), s_np.x, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(np.asarray(r_j.obs), r_np.obs, rtol=1e-9, atol=1e-9)
    assert s_np.meas_hist.shape[0] == me.delay_history_length(p.dt)


def test_params_is_task_or_vehicle_params_and_vehicle_is_a_name():
    for env_id, veh, name in (("ROVStationKeep-v0", rv.ROVParams(effects={"buoyancy_offset": 1.0}), "bluerov2_heavy"),
                              ("AUVDepth-v0", av.AUVParams(effects={"propeller_factor": 0.9}), "remus100")):
        env = gym.make(env_id, params=veh, backend="numpy", disable_env_checker=True)
        assert env.unwrapped.params.vehicle is veh
        full = env.unwrapped.params
        env2 = gym.make(env_id, params=full, backend="numpy", disable_env_checker=True)
        assert env2.unwrapped.params is full
        gym.make(env_id, vehicle=name, backend="numpy", disable_env_checker=True)
        with pytest.raises(ValueError, match="params="):
            gym.make(env_id, vehicle=veh, backend="numpy", disable_env_checker=True)

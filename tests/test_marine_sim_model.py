"""Simulation-error marine model (:mod:`sixdof.identify.marine_sim_model`): its windows are the vehicle's own
step, its finite-difference Jacobian is the derivative of that simulation, its inputs are checked, and the loop
finds an effect with it. (Data made by our own model only prove the code runs; the honest test on a
structurally different plant is tests/test_marine_independent_plant.py.)"""

from __future__ import annotations

import numpy as np
import pytest

from sixdof.dynamics import auv, marine
from sixdof.identify.marine_sim_model import MarineSimModel, marine_sim_data, sim_data_from


def _auv_run(effects=None, n=1500, dt=0.02, seed=0):
    """Noise-free REMUS run (numpy backend) with rudder/stern multisines; states before each control."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    U = np.stack([np.deg2rad(8) * np.sin(2 * np.pi * 0.11 * t + rng.uniform(0, 6)),
                  np.deg2rad(6) * np.sin(2 * np.pi * 0.07 * t + rng.uniform(0, 6)),
                  1200 + 200 * np.sin(2 * np.pi * 0.03 * t)], axis=1)
    p = auv.remus100()
    if effects:
        import dataclasses

        p = dataclasses.replace(p, effects=effects)
    x = marine.make_state((0, 0, 10.0), (0, 0, 0), (1.8, 0, 0, 0, 0, 0))
    X = np.zeros((n, 13))
    for k in range(n):
        X[k] = x
        x = np.asarray(auv.auv_step(x, U[k], p, dt))
    return X, U, dt


def test_windows_are_the_vehicle_step():
    # sim step = the log's step: the window simulation must reproduce the vehicle's own trajectory
    X, U, dt = _auv_run()
    d = marine_sim_data(X, U, dt, "auv", window=4.0, rate=10.0, sim_dt=dt, smooth_hz=None)
    m = MarineSimModel("auv")
    err = np.abs(m.predict(m.neutral(), d) - d.y)[d.use]
    assert err.max() < 1e-8, err.max(axis=0)
    # and an effect present in the run is absent from the neutral model: the residual sees it
    Xb, Ub, _ = _auv_run({"buoyancy_offset": 5.0})
    db = marine_sim_data(Xb, Ub, dt, "auv", window=4.0, rate=10.0, sim_dt=dt, smooth_hz=None)
    assert np.abs(m.predict(m.neutral(), db) - db.y)[db.use][:, 8].max() > 0.05  # depth [m]
    th = m.theta_from({"buoyancy_offset": 5.0})
    assert np.abs(m.predict(th, db) - db.y)[db.use].max() < 1e-8


def test_sim_step_convergence():
    # the default sim step (0.05 s, controls averaged over it) against the log's 0.02 s: far below the sensor
    # noise the fit sees (DVL 5 mm/s, rates 0.005 rad/s)
    X, U, dt = _auv_run(n=1000)
    m = MarineSimModel("auv")
    ref = marine_sim_data(X, U, dt, "auv", sim_dt=dt, smooth_hz=None)
    dflt = marine_sim_data(X, U, dt, "auv", smooth_hz=None)
    e = np.abs(m.predict(m.neutral(), dflt) - m.predict(m.neutral(), ref))[ref.use]
    assert np.all(e[:, :3].max(axis=0) < 1e-3) and np.all(e[:, 3:6].max(axis=0) < 1e-3), e.max(axis=0)


def test_jacobian_matches_jax_derivative():
    import jax
    import jax.numpy as jnp

    X, U, dt = _auv_run(n=600)
    d = marine_sim_data(X, U, dt, "auv", window=3.0)
    m = MarineSimModel("auv")
    names = ["buoyancy_offset", "fin_effectiveness_rudder", "current_n"]
    J = m.jacobian(m.neutral(), d, names)
    f, chunks = m._chunks(d)
    X0, Uw, Up, n = chunks[0]
    idx = m.index(names)
    th = jnp.asarray(m.neutral())
    for j, i in enumerate(idx):
        v = np.zeros(len(m.specs))
        v[i] = 1.0
        ad = np.asarray(jax.jvp(lambda t: f(t, X0, Uw, Up), (th,), (jnp.asarray(v),))[1])[:n]
        scale = np.abs(ad).max()
        assert scale > 0
        assert np.abs(J[:n, :, j] - ad).max() < 1e-4 * scale, names[j]


def test_bad_inputs_name_the_value():
    X, U, dt = _auv_run(n=200)
    with pytest.raises(ValueError, match=r"\(N, 13\)"):
        marine_sim_data(X[:, :12], U, dt, "auv")
    with pytest.raises(ValueError, match="200 samples"):
        marine_sim_data(X, U[:-1], dt, "auv")
    with pytest.raises(ValueError, match="rate 100 Hz"):
        marine_sim_data(X, U, dt, "auv", rate=100.0)
    with pytest.raises(ValueError, match="shorter than one 10 s window"):
        marine_sim_data(X, U, dt, "auv", window=10.0)
    Xn = X.copy()
    Xn[5, 8] = np.nan
    with pytest.raises(ValueError, match="X"):
        marine_sim_data(Xn, U, dt, "auv")
    from sixdof.identify.synthetic import simulate_marine

    with pytest.raises(ValueError, match="marine_sim_data"):
        MarineSimModel("auv").predict(MarineSimModel("auv").neutral(), simulate_marine("auv", duration=10.0))


def test_loop_finds_a_thruster_loss_on_the_rov():
    # own-model data (proves the ROV path runs): thruster 3 at 70 %
    from sixdof.identify.loop import LoopConfig, run_loop
    from sixdof.identify.synthetic import simulate_marine

    d = sim_data_from(simulate_marine("rov", {"thrust_factor_3": 0.7}, seed=1, duration=120.0))
    res = run_loop(MarineSimModel("rov"), d, free=[], config=LoopConfig(max_effects=2))
    assert res.effect_keys and res.effect_keys[0] == "thruster_loss@3", res.effect_keys
    k = res.theta[res.model.index(["thrust_factor_3"])[0]]
    assert abs(k - 0.7) < 0.05


def _noisy_run(effects, seed=3):
    """A REMUS run with the given effects, measured with DVL / gyro / depth noise."""
    X, U, dt = _auv_run(effects, n=1500)
    rng = np.random.default_rng(seed)
    Xn = X.copy()
    Xn[:, 7:13] += 0.005 * rng.standard_normal((len(X), 6))  # m/s, rad/s
    Xn[:, 2] += 0.02 * rng.standard_normal(len(X))  # m
    return marine_sim_data(Xn, U, dt, "auv", window=3.0)


def test_gauss_newton_cross_validation_matches_refitting_each_fold():
    # the loop's cheap cross-validation (one Gauss-Newton step per fold from the full-data fit) against
    # refitting every fold to convergence: same fold estimates (the step is exact to second order in the small
    # fold-to-full difference) and the same held-out costs
    from sixdof.identify.fit import channel_sigma, fit, residuals
    from sixdof.identify.loop import cross_validate, make_folds

    d = _noisy_run({"buoyancy_offset": 4.0, "fin_effectiveness": np.array([0.8, 1.0])})
    m = MarineSimModel("auv")
    free = ["buoyancy_offset", "fin_effectiveness_rudder", "damping_linear_scale"]
    sig = channel_sigma(residuals(m, d, m.neutral()), d.use)
    fr = fit(m, d, m.neutral(), free, sigma=sig, max_nfev=30, ftol=1e-12, xtol=1e-12)
    assert abs(fr.values["buoyancy_offset"] - 4.0) < 0.5 and abs(fr.values["fin_effectiveness_rudder"] - 0.8) < 0.05
    folds, _ = make_folds(d, 4)
    gn = cross_validate(m, d, fr.theta, free, folds, sig, method="gauss_newton")
    rf = cross_validate(m, d, fr.theta, free, folds, sig, max_nfev=30, method="refit", ftol=1e-12)
    idx = m.index(free)
    dev_rf = np.array([(t - fr.theta)[idx] for t in rf["thetas"]])  # how far the folds move from the full fit
    dev_gn = np.array([(t - fr.theta)[idx] for t in gn["thetas"]])
    assert np.all(np.abs(dev_rf).max(axis=0) > 0)
    assert np.all(np.abs(dev_gn - dev_rf) <= 0.1 * np.abs(dev_rf).max(axis=0)), (dev_gn, dev_rf)
    np.testing.assert_allclose(gn["costs"], rf["costs"], rtol=1e-3)
    with pytest.raises(ValueError, match="cross-validation method"):
        cross_validate(m, d, fr.theta, free, folds, sig, method="newton")


def test_jacobian_columns_are_reused_exactly():
    # a column depends on theta and its own parameter only: a request with more columns simulates only the
    # missing ones, and every column equals a fresh computation
    X, U, dt = _auv_run(n=600)
    d = marine_sim_data(X, U, dt, "auv", window=3.0)
    m = MarineSimModel("auv")
    th = m.theta_from({"buoyancy_offset": 1.0})
    J1 = m.jacobian(th, d, ["buoyancy_offset", "sensor_delay"])
    calls = []
    sim = m._simulate
    m._simulate = lambda ths, data, **kw: calls.append(len(ths)) or sim(ths, data, **kw)
    J2 = m.jacobian(th, d, ["sensor_delay", "current_n", "buoyancy_offset"])
    assert calls == [1]  # current_n only
    m._last_jac.clear()
    m._last.clear()
    fresh = m.jacobian(th, d, ["sensor_delay", "current_n", "buoyancy_offset"])
    assert calls == [1, 1, 3]  # base prediction and all three columns again
    assert np.array_equal(J2, fresh) and np.array_equal(J2[..., [2, 0]], J1)

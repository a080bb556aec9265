"""REMUS 100 tasks (AUVDepth/AUVHeading/AUVWaypoint-v0): every documented episode end, the mid-episode target
change, noise-free observations equal to the truth, the action mapping and its signs, numpy/JAX parity of the
task functions, domain randomisation, and controllability (a proportional depth controller beats zero action).

Generic checks (env checkers, seeding, vector parity, bad actions) live in tests/test_envs.py. Most tests here
use the numpy backend (no compile); the JAX ones reuse one jitted env and two jitted task steps.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sixdof.dynamics import auv as av
from sixdof.dynamics.rotations import quat_to_euler
from sixdof.envs.auv import (
    INFO_KEYS,
    N_WAYPOINTS,
    TRUTH_SIZE,
    AUVDepthEnv,
    AUVHeadingEnv,
    AUVTask,
    AUVWaypointEnv,
)

DELTA_MAX = float(av.remus100().delta_max)
N_MAX = float(av.remus100().n_max)


def _run(env, action, n_max, seed=0):
    """Step a constant action until the episode ends or n_max steps; returns (n, obs, r, term, trunc, info)."""
    env.reset(seed=seed)
    for n in range(1, n_max + 1):
        obs, r, term, trunc, info = env.step(np.asarray(action, dtype=np.float32))
        if term or trunc:
            break
    return n, obs, r, term, trunc, info


def _expected_obs(env, info):
    """The observation an ideal sensor suite gives, from info["state"] (see the env manual)."""
    s = info["state"]
    x, act, target, psi_ref = s[:13], s[13:16], s[19:22], s[22]
    phi, theta, psi = quat_to_euler(x[3:7])
    dist = math.hypot(target[0] - x[0], target[1] - x[1]) if env.task.mode == "waypoint" else 0.0
    return np.concatenate([[x[2] - target[2], x[2], math.sin(psi - psi_ref), math.cos(psi - psi_ref), dist,
                            phi, theta], x[7:10], x[10:13], act / np.array([DELTA_MAX, DELTA_MAX, N_MAX])])


# ---- action mapping and actuators -----------------------------------------------------------------------------

def test_action_mapping_neutral_and_full_scale():
    task = AUVTask(mode="waypoint")
    p = task.default_params()
    n_c = float(p.cruise_rpm)
    # the neutral propeller speed holds the cruise speed: zero surge acceleration in straight level flight
    x = np.zeros(13)
    x[3], x[7] = 1.0, float(p.cruise_speed)
    assert abs(av.auv_forces(x, np.array([0.0, 0.0, n_c]), p.vehicle)["nu_dot"][0]) < 1e-6
    assert 0.0 < n_c < N_MAX
    np.testing.assert_allclose(task.command(np.zeros(3), p), [0.0, 0.0, n_c])
    np.testing.assert_allclose(task.command(np.ones(3), p), [DELTA_MAX, DELTA_MAX, N_MAX])
    np.testing.assert_allclose(task.command(-np.ones(3), p), [-DELTA_MAX, -DELTA_MAX, 0.0], atol=1e-12)
    np.testing.assert_allclose(task.command(np.array([0.5, -0.25, 0.5]), p),
                               [0.5 * DELTA_MAX, -0.25 * DELTA_MAX, n_c + 0.5 * (N_MAX - n_c)])
    # single-channel tasks: the other channels stay neutral
    depth, heading = AUVTask(mode="depth"), AUVTask(mode="heading")
    assert depth.action_size == heading.action_size == 1
    np.testing.assert_allclose(depth.command(np.ones(1), depth.default_params()), [0.0, DELTA_MAX, n_c])
    np.testing.assert_allclose(heading.command(np.ones(1), heading.default_params()), [DELTA_MAX, 0.0, n_c])


def test_actuators_in_the_loop_rate_limit_and_lag():
    a = np.array([1.0, -1.0, 0.5], dtype=np.float32)
    # without lag and rate limit the actuators reach the command within one step
    env = AUVWaypointEnv(backend="numpy", actuator_lag=False, fin_rate_limit=math.inf)
    env.reset(seed=0)
    _, _, _, _, info = env.step(a)
    n_c = float(env.task.default_params().cruise_rpm)
    np.testing.assert_allclose(info["state"][13:16], [DELTA_MAX, -DELTA_MAX, n_c + 0.5 * (N_MAX - n_c)], rtol=1e-12)
    # defaults: 1 s lags (the 20 deg/s fin slew limit does not bind for a 20 deg step: 20 deg / 1 s = 20 deg/s),
    # so one 0.1 s step covers 1 - exp(-0.1) of the command step
    lag = 1.0 - math.exp(-0.1)
    env = AUVWaypointEnv(backend="numpy")
    env.reset(seed=0)
    _, _, _, _, info = env.step(a)
    expected = [lag * DELTA_MAX, -lag * DELTA_MAX, n_c + lag * 0.5 * (N_MAX - n_c)]
    np.testing.assert_allclose(info["state"][13:16], expected, rtol=1e-9)
    # a binding slew limit: the fins ramp at exactly the limit
    env = AUVWaypointEnv(backend="numpy", fin_rate_limit=math.radians(5.0))
    env.reset(seed=0)
    _, _, _, _, info = env.step(a)
    np.testing.assert_allclose(info["state"][13:15], [math.radians(0.5), -math.radians(0.5)], rtol=1e-9)


def test_control_signs_stern_dives_rudder_turns_starboard():
    kw = dict(backend="numpy", current=False, target_change=False, target_depth_range=(10.0, 10.0),
              start_depth_offset=0.0, start_pitch=0.0)
    for a, sign in ((0.5, 1.0), (-0.5, -1.0)):
        env = AUVDepthEnv(**kw)
        z0 = env.reset(seed=0)[1]["state"][2]
        *_, info = _run(env, [a], 30)
        assert sign * (info["state"][2] - z0) > 0.3  # positive stern planes: nose down, the vehicle dives
        assert sign * quat_to_euler(info["state"][3:7])[1] < -0.1
        env = AUVHeadingEnv(**kw)
        psi0 = quat_to_euler(env.reset(seed=0)[1]["state"][3:7])[2]
        *_, info = _run(env, [a], 30)
        dpsi = math.remainder(quat_to_euler(info["state"][3:7])[2] - psi0, 2 * math.pi)
        assert sign * dpsi > 0.3  # positive rudder: turn to starboard, heading increases


# ---- episode ends ----------------------------------------------------------------------------------------------

def test_broaching_terminates_with_penalty():
    env = AUVDepthEnv(backend="numpy", target_depth_range=(1.0, 1.0), start_depth_offset=0.0, min_start_depth=1.0,
                      target_change=False)
    n, obs, r, term, trunc, info = _run(env, [-1.0], 300)  # stern planes up: nose up, the vehicle rises
    assert term and not trunc and n < 300
    assert info["broached"] == 1.0 and info["too_deep"] == 0.0 and not info["diverged"]
    assert info["state"][2] < env.task.default_params().broach_depth
    assert r < -env.task.default_params().failure_penalty + 1.0 + 1e-9


def test_exceeding_the_depth_limit_terminates():
    env = AUVDepthEnv(backend="numpy", target_depth_range=(20.0, 20.0), start_depth_offset=0.0, depth_limit=22.0,
                      target_change=False)
    n, obs, r, term, trunc, info = _run(env, [1.0], 300)
    assert term and not trunc and n < 300
    assert info["too_deep"] == 1.0 and info["broached"] == 0.0
    assert info["state"][2] > 22.0
    assert r < -9.0


def test_huge_current_diverges_and_truncates_with_finite_observation():
    env = AUVHeadingEnv(backend="numpy", current_speed=1e3, current_speed_min=1e3)
    obs0, info0 = env.reset(seed=1)
    obs, r, term, trunc, info = env.step(np.zeros(1, dtype=np.float32))
    assert trunc and not term and info["diverged"]
    assert r == -10.0 and np.all(np.isfinite(obs))
    np.testing.assert_array_equal(info["state"], info0["state"])  # the last valid state is kept
    assert np.linalg.norm(info0["state"][7:10]) > 10.0  # drifting with the 1 km/s current is "absurd"
    # diverged(): absurd rates or non-finite states
    env = AUVHeadingEnv(backend="numpy")
    env.reset(seed=1)
    task, p, s = env.task, env.task.default_params(), env.state.task
    assert not task.diverged(s, p)
    assert task.diverged(s._replace(x=s.x + np.r_[np.zeros(10), 0.0, 11.0, 0.0]), p)
    assert task.diverged(s._replace(x=s.x * np.nan), p)


def test_waypoint_sequence_geometry_and_success_terminates():
    task = AUVTask(mode="waypoint")
    p = task.default_params()
    rng = np.random.default_rng(0)
    s, _ = task.reset(p, rng.standard_normal(task.reset_noise(p).normal), rng.uniform(size=task.reset_noise(p).uniform))
    wp = s.waypoints
    assert wp.shape == (N_WAYPOINTS + 1, 3)
    legs = np.hypot(*np.diff(wp[:, :2], axis=0).T)
    assert np.all((legs >= 20.0 - 1e-9) & (legs <= 40.0 + 1e-9))
    assert np.all((wp[1:, 2] >= 3.0) & (wp[1:, 2] <= 20.0))
    assert np.all(np.abs(np.diff(wp[:, 2])) <= 0.25 * legs + 1e-9)
    # with a huge acceptance radius each step reaches the next waypoint: success after 4 steps
    env = AUVWaypointEnv(backend="numpy", acceptance_radius=1e3)
    env.reset(seed=0)
    rewards = []
    for k in range(N_WAYPOINTS):
        obs, r, term, trunc, info = env.step(np.zeros(3, dtype=np.float32))
        rewards.append(r)
        assert info["waypoint_index"] == k + 1
        assert term == (k == N_WAYPOINTS - 1) and not trunc
    assert info["success"] == 1.0 and info["broached"] == 0.0
    assert min(rewards[:-1]) > 2.0 - 0.2 and rewards[-1] > 12.0 - 0.2  # waypoint and success bonuses


# ---- references, observations, info ----------------------------------------------------------------------------

@pytest.mark.parametrize("env_cls, column", [(AUVDepthEnv, 21), (AUVHeadingEnv, 22)])
def test_target_changes_once_mid_episode(env_cls, column):
    env = env_cls(backend="numpy", target_change_time=(1.05, 1.05))
    _, info = env.reset(seed=4)
    before = info["state"][column]
    refs = env.state.task.refs
    for k in range(1, 16):
        obs, r, term, trunc, info = env.step(np.zeros(1, dtype=np.float32))
        assert info["target_changed"] == float(k >= 11)  # t = 1.1 s is the first step past 1.05 s
        expected = before if k < 11 else (refs[1, 0] if column == 21 else refs[1, 1])
        assert info["state"][column] == pytest.approx(expected, abs=1e-12)
    assert abs(info["state"][column] - before) > 1e-3
    if column == 21:
        assert 3.0 <= info["state"][21] <= 20.0
        assert obs[0] == pytest.approx(info["state"][2] - info["state"][21], abs=0.05)  # depth error, new target
    env = env_cls(backend="numpy", target_change=False)
    env.reset(seed=4)
    assert env.state.task.t_change > 1e8


@pytest.mark.parametrize("env_cls", [AUVDepthEnv, AUVWaypointEnv])
def test_noise_free_observation_equals_truth(env_cls):
    rng = np.random.default_rng(0)
    env = env_cls(backend="numpy", sensor_noise=False, sensor_timing=False)
    env.reset(seed=3)
    for _ in range(6):
        a = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        obs, r, term, trunc, info = env.step(a)
        assert obs.dtype == np.float32 and obs.shape == (16 + env.task.action_size,)
        np.testing.assert_allclose(obs[:16], _expected_obs(env, info), rtol=1e-6, atol=1e-5)
        np.testing.assert_allclose(obs[16:], a, atol=1e-7)
    # with the default sensors the observation is corrupted (noise, turn-on biases, sample-and-hold)
    env = env_cls(backend="numpy")
    env.reset(seed=3)
    obs, *_, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    assert np.max(np.abs(obs[:13] - _expected_obs(env, info)[:13])) > 1e-4


def test_info_keys_truth_and_reproducible_noise():
    env = AUVWaypointEnv(backend="numpy")
    obs0, info0 = env.reset(seed=11)
    assert info0["state"].shape == (TRUTH_SIZE,)
    acts = np.random.default_rng(2).uniform(-1, 1, (5, 3)).astype(np.float32)
    traj = [env.step(a)[0] for a in acts]
    *_, info = env.step(acts[0])
    # numeric keys are floats, flags may be bools (the shell's choice)
    assert set(INFO_KEYS) <= set(info) and all(isinstance(info[k], (float, bool, np.bool_)) for k in INFO_KEYS)
    assert info["energy"] > 0.0 and info["power"] > 0.0 and info["speed"] > 1.0
    obs1, _ = env.reset(seed=11)  # same seed: same start, same sensor noise, same current
    np.testing.assert_array_equal(obs0, obs1)
    for a, o in zip(acts, traj):
        np.testing.assert_array_equal(env.step(a)[0], o)
    assert not np.array_equal(env.reset(seed=12)[0], obs0)


def test_domain_randomisation_paths():
    spec = {"vehicle.mass": 0.1, "vehicle.D_lin": 0.2, "actuator.tau": 0.3, "current.speed_sigma": 0.5}
    env = AUVDepthEnv(backend="numpy", randomize=spec)
    env.reset(seed=5)
    p = env.state.params
    nominal = env.task.default_params()
    assert p.vehicle.mass != nominal.vehicle.mass and abs(p.vehicle.mass / nominal.vehicle.mass - 1) <= 0.1
    assert np.all(np.abs(np.asarray(p.actuator.tau) / np.asarray(nominal.actuator.tau) - 1) <= 0.3)
    assert len(set(np.asarray(p.actuator.tau).tolist())) == 3  # one factor per element
    env.reset(seed=5)
    assert env.state.params.vehicle.mass == p.vehicle.mass
    env.step(np.zeros(1, dtype=np.float32))


def test_invalid_configuration_raises():
    with pytest.raises(ValueError, match="mode"):
        AUVTask(mode="hover")
    with pytest.raises(ValueError, match="actuators"):
        AUVTask(mode="depth", actuators=("stern", "rudder"))
    with pytest.raises(ValueError, match="target_depth_range"):
        AUVTask(mode="depth", target_depth_range=(10.0, 5.0))
    with pytest.raises(ValueError, match="depth_limit"):
        AUVTask(mode="depth", depth_limit=40.0)
    with pytest.raises(ValueError, match="cruise_speed"):
        AUVTask(mode="depth", cruise_speed=5.0)


# ---- numpy / JAX parity of the task functions ---------------------------------------------------------------------

def _leaves(tree):
    return [np.asarray(v, dtype=np.float64) for v in jax.tree_util.tree_leaves(tree) if np.size(v)]


@pytest.mark.parametrize("mode, kwargs", [("depth", {"target_change_time": (0.55, 0.55)}), ("waypoint", {})])
def test_numpy_and_jax_backends_agree_given_the_same_samples(mode, kwargs):
    task = AUVTask(mode=mode, **kwargs)
    p = task.default_params()
    rng = np.random.default_rng(7)
    rn, ru = task.reset_noise(p)
    sn, su = task.step_noise(p)
    n0, u0 = rng.standard_normal(rn), rng.uniform(size=ru)
    s_np, o_np = task.reset(p, n0, u0)
    s_jx, o_jx = task.reset(p, jnp.asarray(n0), jnp.asarray(u0))
    np.testing.assert_allclose(np.asarray(o_jx), o_np, rtol=1e-9, atol=1e-12)
    step = jax.jit(lambda s, a, n, u: task.step(s, a, p, n, u))  # parameters as constants: faster to compile
    for _ in range(8):
        a = rng.uniform(-1, 1, task.action_size)
        n, u = rng.standard_normal(sn), rng.uniform(size=su)
        r_np = task.step(s_np, a, p, n, u)
        r_jx = step(s_jx, jnp.asarray(a), jnp.asarray(n), jnp.asarray(u))
        s_np, s_jx = r_np.state, r_jx.state
        ref, got = _leaves((r_np.obs, r_np.reward, r_np.info, s_np)), _leaves((r_jx.obs, r_jx.reward, r_jx.info, s_jx))
        assert len(ref) == len(got)
        for x, y in zip(ref, got):
            np.testing.assert_allclose(y, x, rtol=1e-9, atol=1e-9)
    assert float(r_np.info["target_changed"]) == (1.0 if mode == "depth" else 0.0)


# ---- controllability -------------------------------------------------------------------------------------------------

def _depth_controller(obs):
    """Cascaded P controller: depth error -> pitch reference (nose up when too deep) -> stern planes (+ = nose
    down), with pitch-rate damping. Uses only the observation."""
    theta_ref = np.clip(0.2 * obs[0], -0.4, 0.4)
    return np.clip([3.0 * (obs[6] - theta_ref) + 3.0 * obs[11]], -1.0, 1.0).astype(np.float32)


def test_proportional_depth_controller_beats_zero_action():
    env = AUVDepthEnv()  # default kwargs and backend: the jitted step is shared with other tests
    for seed in (0, 1):
        result = {}
        for name, policy in (("p", _depth_controller), ("zero", lambda o: np.zeros(1, dtype=np.float32))):
            obs, _ = env.reset(seed=seed)
            errors, ret = [], 0.0
            for _ in range(600):
                obs, r, term, trunc, info = env.step(policy(obs))
                errors.append(info["depth_error"])
                ret += r
                if term or trunc:
                    break
            result[name] = (math.sqrt(np.mean(np.square(errors))), ret, info["time_in_tolerance"], term or trunc)
        (rms_p, ret_p, tol_p, end_p), (rms_0, ret_0, tol_0, _) = result["p"], result["zero"]
        assert not end_p  # no broach / depth-limit end under control
        # time in tolerance saturates at the episode length (seed 0: both 60 s, the target near the start depth)
        assert rms_p < 0.8 * rms_0 and ret_p > ret_0 and tol_p >= tol_0

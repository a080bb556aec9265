"""Behaviour every registered sixdof env must have: checkers, determinism, vector parity, errors, divergence."""

from __future__ import annotations

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

import sixdof  # noqa: F401  (registers the ids)
from sixdof.envs.registration import ENV_IDS

# kwargs that make each env diverge quickly (a huge injected disturbance)
DIVERGE = {
    "AUVDepth-v0": {"current_speed": 1e3},
    "AUVHeading-v0": {"current_speed": 1e3},
    "AUVWaypoint-v0": {"current_speed": 1e3},
    "ROVStationKeep-v0": {"current_speed": 1e3},
    "QuadHover-v0": {"wind_speed": 1e4},
    "QuadWaypoint-v0": {"wind_speed": 1e4},
    "QuadTrack-v0": {"wind_speed": 1e4},
}


def _rollout(env, seed, actions):
    obs, info = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append(np.concatenate([obs, [r, term, trunc]]))
        if term or trunc:
            break
    return out


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gymnasium_and_sb3_checkers_pass_without_warnings(env_id):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env.unwrapped, warn=True)
    assert env.observation_space.dtype == np.float32
    assert env.action_space.low.min() == -1.0 and env.action_space.high.max() == 1.0
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_same_seed_same_trajectory_and_vector_parity(env_id):
    n_env, n_steps, seed = 3, 40, 123
    rng = np.random.default_rng(0)
    env = gym.make(env_id)
    acts = rng.uniform(-1, 1, size=(n_env, n_steps) + env.action_space.shape).astype(np.float32)
    a = _rollout(env, seed, acts[0])
    b = _rollout(env, seed, acts[0])  # same env object, re-seeded
    c = _rollout(gym.make(env_id), seed, acts[0])
    for x, y, z in zip(a, b, c):
        np.testing.assert_array_equal(x, y)
        np.testing.assert_array_equal(x, z)
    assert not np.array_equal(_rollout(env, seed + 1, acts[0])[0], a[0])
    # native vector env: sub-env i reset with seed equals the single env reset with seed + i
    venv = gym.make_vec(env_id, num_envs=n_env)
    assert venv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    assert type(venv).__name__.endswith("VectorEnv") and not isinstance(venv, gym.vector.SyncVectorEnv)
    singles = [_rollout(gym.make(env_id), seed + i, acts[i]) for i in range(n_env)]
    obs, _ = venv.reset(seed=seed)
    for i in range(n_env):
        np.testing.assert_allclose(obs[i], singles[i][0], rtol=1e-5, atol=1e-6)
    done = np.zeros(n_env, dtype=bool)
    for k in range(n_steps):
        obs, rew, term, trunc, _ = venv.step(acts[:, k])
        for i in range(n_env):
            if done[i] or k + 1 >= len(singles[i]):
                done[i] = True
                continue
            ref = singles[i][k + 1]
            np.testing.assert_allclose(obs[i], ref[:-3], rtol=1e-5, atol=1e-5)
            np.testing.assert_allclose(rew[i], ref[-3], rtol=1e-5, atol=1e-5)
            assert term[i] == bool(ref[-2]) and trunc[i] == bool(ref[-1])
    # an explicit seed list gives the same sub-envs
    obs_list, _ = venv.reset(seed=[seed + i for i in range(n_env)])
    for i in range(n_env):
        np.testing.assert_allclose(obs_list[i], singles[i][0], rtol=1e-5, atol=1e-6)
    venv.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_bad_actions_raise_value_error_naming_the_action(env_id):
    env = gym.make(env_id)
    env.reset(seed=0)
    n = env.action_space.shape[0]
    with pytest.raises(ValueError, match="action"):
        env.step(np.full(n, np.nan))
    with pytest.raises(ValueError, match="action.*shape"):
        env.step(np.zeros(n + 1))
    with pytest.raises(ValueError, match="action"):
        env.step(np.array([np.inf] + [0.0] * (n - 1)))


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_divergence_truncates_with_finite_observation(env_id):
    env = gym.make(env_id, **DIVERGE[env_id])
    obs, _ = env.reset(seed=1)
    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    for _ in range(env.spec.max_episode_steps):
        obs, r, term, trunc, info = env.step(zero)
        assert np.all(np.isfinite(obs)) and np.isfinite(r)
        if term or trunc:
            break
    assert trunc and info["diverged"] and not term


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_vector_time_limit_and_autoreset(env_id):
    # 3 sub-envs as in the parity test above: the limit is an operand of the jitted step, so this reuses its compile
    venv = gym.make_vec(env_id, num_envs=3, max_episode_steps=5)
    obs0, _ = venv.reset(seed=7)
    zero = np.zeros(venv.action_space.shape, dtype=np.float32)
    truncs = []
    for _ in range(6):
        obs, rew, term, trunc, _ = venv.step(zero)
        truncs.append(trunc | term)
    assert truncs[4].all()  # 5th step ends both episodes (no earlier termination with zero action)...
    assert not truncs[5].any()  # ...and the next step is the reset step (NEXT_STEP autoreset)
    assert rew.tolist() == [0.0, 0.0, 0.0]
    assert np.all(np.isfinite(obs))


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_rgb_array_render_returns_frame(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(env.action_space.sample())
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 0  # something was drawn
    env.close()


def test_make_by_module_prefix_without_import():
    code = "import gymnasium as gym; env = gym.make('sixdof:QuadHover-v0'); print(env.reset(seed=0)[0].shape)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "(25,)" in out.stdout


@pytest.mark.parametrize("env_id", ["QuadHover-v0", "ROVStationKeep-v0"])
def test_vector_divergence_keeps_the_state_before_and_reports_it(env_id):
    """A sub-env whose step diverges keeps its state from before that step (as the single env does), with a
    finite observation and truth, and is truncated and reset at the next step; the vector env selects the kept
    states for the batch only when some sub-env diverged (``SixDofVectorEnv._keep_diverged``)."""
    venv = gym.make_vec(env_id, num_envs=3, **DIVERGE[env_id])
    venv.reset(seed=1)
    zero = np.zeros(venv.action_space.shape, dtype=np.float32)
    seen = False
    for _ in range(venv.unwrapped.max_episode_steps or 500):
        x_before = np.asarray(venv.unwrapped.state.task.x)
        obs, r, term, trunc, info = venv.step(zero)
        assert np.all(np.isfinite(obs)) and np.all(np.isfinite(r)) and np.all(np.isfinite(info["state"]))
        x_after = np.asarray(venv.unwrapped.state.task.x)
        d = info["diverged"]
        if d.any():
            seen = True
            assert np.all(trunc[d]) and not np.any(term[d])
            np.testing.assert_array_equal(x_after[d], x_before[d])
            assert np.all(np.isfinite(x_after))
            break
    assert seen, "no sub-env diverged"
    venv.close()

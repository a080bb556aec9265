"""The SB3 side of the ppo-jax recipe (baselines/train.py): hover-command initial action, short training episodes
with bootstrapped truncation while evaluation keeps the full episode, and the PID-referenced learning curve
(curve.csv, summary.json). Tiny budgets: the JAX compilations of the vector envs dominate."""

from __future__ import annotations

import csv
import json
import math

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from sixdof.baselines import train as tr  # noqa: E402

ENV = "QuadHover-v0"
QUIET = dict(sensor_noise=False, wind=False, start_speed=0.0, start_tilt=0.0, start_rate=0.0, start_offset=0.0)


def test_hover_action_holds_the_vehicle():
    """The 'hover' bias is the command that holds the quad still (not only a formula): no drift over 0.5 s."""
    actions = []
    for kw in ({}, {"vehicle": "iris"}, {"control": "ctbr"}):
        a_h = tr.hover_action(ENV, kw)
        actions.append(a_h)
        env = gym.make(ENV, backend="numpy", **QUIET, **kw)
        env.reset(seed=0)
        for _ in range(50):
            *_, info = env.step(a_h.astype(np.float32))
        env.close()
        assert np.abs(info["state"][3:6]).max() < 0.05, kw  # m/s: no drift
    assert not np.allclose(actions[0], actions[1])  # follows the vehicle's parameters (not a constant)
    assert np.all(actions[2][1:] == 0.0)  # ctbr: zero body rates
    with pytest.raises(ValueError, match="hover"):
        tr.hover_action("AUVDepth-v0")
    with pytest.raises(ValueError, match="action_bias"):
        tr.resolve_action_bias("hovr", ENV, 4)
    with pytest.raises(ValueError, match="action_bias"):
        tr.resolve_action_bias([0.1, 0.2], ENV, 4)


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_action_bias_sets_the_initial_mean_action(algo):
    """A fresh model's deterministic action equals the env's hover action (YAML action_bias: hover)."""
    from stable_baselines3.common.vec_env import VecNormalize

    venv = VecNormalize(tr.make_vec_env(ENV, 4, "native", seed=0), norm_reward=False)
    kw = {"policy_kwargs": {"net_arch": [64, 64]}}
    if algo == "ppo":
        kw = {"policy_kwargs": {"net_arch": {"pi": [64, 64], "vf": [64, 64]}, "log_std_init": -0.5}, "n_steps": 16}
    model = tr._algo_class(algo)("MlpPolicy", venv, seed=0, device="cpu", **kw)
    a_h = tr.hover_action(ENV)
    obs = venv.reset()
    before = model.predict(obs, deterministic=True)[0]
    tr.set_action_bias(model, tr.resolve_action_bias("hover", ENV, 4))
    rng = np.random.default_rng(0)
    for x in (obs, rng.normal(size=obs.shape).astype(np.float32) * 3):  # any (normalised) observation
        a = model.predict(x, deterministic=True)[0]
        np.testing.assert_allclose(a, np.broadcast_to(a_h, a.shape), atol=0.05)
    assert np.abs(before - a_h).max() > 0.05  # the default init is elsewhere (the bias did the work)
    venv.close()


def test_short_training_episodes_truncate_and_bootstrap():
    """max_episode_steps in the training env kwargs: every sub-env ends at step 5 with TimeLimit.truncated (PPO
    bootstraps on it) and a terminal observation; none ends before."""
    venv = tr.make_vec_env(ENV, 3, "native", seed=0, env_kwargs={"max_episode_steps": 5, **QUIET})
    venv.reset()
    a = np.tile(tr.hover_action(ENV).astype(np.float32), (3, 1))
    for t in range(5):
        _, _, dones, infos = venv.step(a)
        assert dones.all() == (t == 4) and dones.any() == (t == 4)
    assert all(i["TimeLimit.truncated"] and i["terminal_observation"].shape == (25,) for i in infos)
    assert all(i["episode"]["l"] == 5 for i in infos)  # VecMonitor saw 5-step episodes
    venv.close()


def test_tiny_run_writes_the_pid_curve(tmp_path, monkeypatch):
    """train_episode_steps shortens only the training env; the curve (policy vs PID RMSE) and summary are written."""
    seen: list[dict] = []
    real = tr.make_vec_env

    def spy(env_id, n_envs, vec_env="native", seed=0, env_kwargs=None):
        seen.append(dict(env_kwargs or {}))
        return real(env_id, n_envs, vec_env, seed=seed, env_kwargs=env_kwargs)

    monkeypatch.setattr(tr, "make_vec_env", spy)
    hp = {"n_envs": 4, "n_steps": 16, "batch_size": 32, "n_epochs": 1, "train_episode_steps": 7,
          "policy_kwargs": {"net_arch": [8]}}
    res = tr.train("ppo", ENV, timesteps=128, seed=0, hyperparams=hp, run_dir=tmp_path / "run", eval_freq=64,
                   n_eval_episodes=1, save_freq=0, progress_bar=False, tensorboard=False, verbose=0)
    assert seen[0]["max_episode_steps"] == 7  # the training env
    assert all("max_episode_steps" not in kw for kw in seen[1:]) and len(seen) == 2  # the EvalCallback env
    with open(res.run_dir / "curve.csv") as f:
        rows = [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]
    assert [r["env_steps"] for r in rows] == [0, 64, 128]  # start, every 64 steps, end (no duplicate)
    assert all(r["wall_s"] >= 0 for r in rows) and rows[-1]["wall_s"] >= rows[0]["wall_s"]
    pid = rows[0]["pid_rmse"]
    assert 0 < pid < 1.0 and all(r["pid_rmse"] == pid for r in rows)  # the tuned PID hovers (m)
    summary = json.loads((res.run_dir / "summary.json").read_text())
    assert summary["pid_rmse"] == pytest.approx(pid)
    assert summary["best_eval_rmse"] == pytest.approx(min(r["eval_rmse"] for r in rows))
    first = next((r for r in rows if r["eval_rmse"] <= pid), None)
    if first is None:
        assert summary["beat_pid_at"] is None
    else:
        assert summary["beat_pid_at"]["env_steps"] == first["env_steps"]
    # best_by rmse (the QuadHover entry): best_policy.zip is the lowest-RMSE evaluation, loadable by the CLIs
    assert summary["best_by"] == "rmse" and res.best_policy_path is not None
    from sixdof.baselines.evaluate import check_policy

    pol = check_policy(res.best_policy_path, ENV)
    assert math.isclose(pol.meta["eval_rmse"], summary["best_eval_rmse"])
    assert res.best_policy_path.stat().st_size < 1 << 20
    # the policy acts at the hover command before learning much (action_bias: hover from the YAML entry)
    env = gym.make(ENV, backend="numpy")
    obs, _ = env.reset(seed=0)
    env.close()
    assert np.abs(pol.act(obs[None]) - tr.hover_action(ENV)).max() < 0.3

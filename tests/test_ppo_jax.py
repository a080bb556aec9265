"""JAX-native PPO (sixdof.baselines.ppo_jax): advantages, the numpy policy, the CLI run folder, and learning."""

from __future__ import annotations

import json

import numpy as np
import pytest

jax = pytest.importorskip("jax")
pytest.importorskip("optax")

from sixdof.baselines import ppo_jax  # noqa: E402
from sixdof.baselines.train import load_policy, main as train_main  # noqa: E402


def _gae_reference(r, v, v_next, done, gamma, lam):
    """Textbook backward loop over one env at a time."""
    K, N = r.shape
    adv = np.zeros_like(r)
    for n in range(N):
        a = 0.0
        for t in reversed(range(K)):
            delta = r[t, n] + gamma * v_next[t, n] - v[t, n]
            a = delta + gamma * lam * (0.0 if done[t, n] else 1.0) * a
            adv[t, n] = a
    return adv


def test_gae_matches_backward_loop_and_limits():
    rng = np.random.default_rng(0)
    K, N = 12, 5
    r, v, v_next = rng.normal(size=(K, N)), rng.normal(size=(K, N)), rng.normal(size=(K, N))
    done = rng.random((K, N)) < 0.2
    got = np.asarray(ppo_jax.gae_advantages(r, v, v_next, done, 0.97, 0.9))
    np.testing.assert_allclose(got, _gae_reference(r, v, v_next, done, 0.97, 0.9), rtol=1e-5, atol=1e-6)
    # lambda = 0: one-step TD error; lambda = 1 without ends: discounted return minus V
    np.testing.assert_allclose(np.asarray(ppo_jax.gae_advantages(r, v, v_next, done, 0.97, 0.0)),
                               r + 0.97 * v_next - v, rtol=1e-5, atol=1e-6)
    nodone = np.zeros((K, N), bool)
    v_seq = np.concatenate([v[1:], v_next[-1:]], axis=0)
    disc = 0.97 ** np.arange(K)
    ret0 = np.sum(disc[:, None] * r, axis=0) + 0.97**K * v_next[-1]
    got1 = np.asarray(ppo_jax.gae_advantages(r, v, v_seq, nodone, 0.97, 1.0))
    np.testing.assert_allclose(got1[0], ret0 - v[0], rtol=1e-4, atol=1e-5)


def test_waypoint_progress_counts_each_waypoint_once_per_episode():
    # one env: waypoints reached at steps 2 and 4, the episode ends at step 4, the next one reaches its first
    # waypoint at step 6; the index restarts at 0 after the end (no credit for the drop, none for the restart)
    wi = np.array([0, 0, 1, 1, 2, 0, 1], float)[:, None]
    done = np.array([0, 0, 0, 0, 1, 0, 0], bool)[:, None]
    got = np.asarray(ppo_jax.waypoint_progress(wi, done))[:, 0]
    np.testing.assert_array_equal(got, [0, 0, 1, 0, 1, 0, 1])
    # a rollout that starts mid-episode at index 2 gives no credit for the waypoints reached before it
    np.testing.assert_array_equal(np.asarray(ppo_jax.waypoint_progress(np.array([[2.0], [2.0], [3.0]]),
                                                                       np.zeros((3, 1), bool)))[:, 0], [0, 0, 1])


def test_config_errors_name_the_value():
    with pytest.raises(ValueError, match="unknown ppo-jax hyperparameter.*'n_step'"):
        ppo_jax.make_config({"n_step": 3})
    with pytest.raises(ValueError, match="divisible by num_minibatches"):
        ppo_jax.make_config({"num_envs": 10, "num_steps": 3, "num_minibatches": 4})
    with pytest.raises(ValueError, match="gamma"):
        ppo_jax.make_config({"gamma": 1.5})


def test_policy_zip_roundtrip_and_numpy_forward(tmp_path):
    key = jax.random.PRNGKey(3)
    layers = ppo_jax._mlp_init(key, [25, 16, 16, 4], 0.5)
    stats = ppo_jax.ObsStats(np.linspace(-1, 1, 25), np.linspace(0.5, 2, 25), 10.0)
    path = ppo_jax.save_mlp_policy(tmp_path / "p.zip", layers, stats, 5.0, {"env_id": "QuadHover-v0"})
    pol = load_policy(path)
    assert isinstance(pol, ppo_jax.MLPPolicy) and pol.env_id == "QuadHover-v0" and pol.observation_shape == (25,)
    obs = np.random.default_rng(1).normal(size=(7, 25)) * 3
    x = np.clip((obs - stats.mean) / np.sqrt(stats.var + 1e-8), -5, 5)
    want = np.clip(np.asarray(ppo_jax._mlp(layers, jax.numpy.asarray(x, jax.numpy.float32), jax.numpy)), -1, 1)
    np.testing.assert_allclose(pol.act(obs), want, rtol=1e-4, atol=1e-5)
    assert pol.act(obs[0]).shape == (4,)


def test_cli_run_folder_and_evaluate(tmp_path, capsys):
    run = tmp_path / "run"
    res = train_main(["--algo", "ppo-jax", "--env", "QuadHover-v0", "--timesteps", "3000", "--run-dir", str(run),
                      "--hyperparams", "num_envs:64", "num_steps:16", "num_minibatches:4", "update_epochs:1",
                      "eval_every:1", "n_eval_envs:2"])
    out = capsys.readouterr().out
    assert "rounded up to 3 iterations" in out  # 3000 -> 3 x 1024
    assert res.timesteps == 3072
    for name in ("policy.zip", "best_policy.zip", "curve.csv", "curve.png", "run.json", "README.txt", "summary.json"):
        assert (run / name).is_file(), name
    rows = (run / "curve.csv").read_text().strip().splitlines()
    assert len(rows) == 5 and rows[0].startswith("iteration,env_steps,wall_s")  # iteration 0 (untrained) + 3
    info = json.loads((run / "run.json").read_text())
    assert info["algo"] == "ppo-jax" and info["load"] == "best_policy.zip"
    # success of the greedy policy and of the PID on the same eval episodes (tests/test_ppo_jax_success.py)
    header = rows[0].split(",")
    assert {"eval_success", "pid_success"} <= set(header)
    summary = json.loads((run / "summary.json").read_text())
    assert summary["success_margin"] == 0.1 and 0.0 <= summary["pid_success"] <= 1.0
    assert all(float(r.split(",")[header.index("pid_success")]) == summary["pid_success"] for r in rows[1:])
    meta = load_policy(run / "best_policy.zip").meta
    assert meta["eval_success"] == summary["best_eval_success"] and meta["eval_rmse"] == summary["best_eval_rmse"]
    from sixdof.baselines.evaluate import main as eval_main

    # a second "training seed": the same actor re-saved with seed 1 (the evaluation pools the family)
    pol = load_policy(run / "best_policy.zip")
    ppo_jax.save_mlp_policy(tmp_path / "s1.zip", pol.layers, pol.stats, pol.clip, dict(pol.meta, seed=1))
    eval_main(["--env", "QuadHover-v0", "--policy", str(run / "best_policy.zip"), str(tmp_path / "s1.zip"),
               "--scenarios", "nominal", "--episodes", "2", "--steps", "20", "--out", str(tmp_path / "bench"),
               "--no-plots"])
    table = (tmp_path / "bench" / "results.md").read_text()
    assert "PPO-JAX s0" in table and "PPO-JAX s1" in table and "PID" in table
    seeds = table[table.index("over training seeds"):]
    row = next(ln for ln in seeds.splitlines() if ln.startswith("| nominal"))
    assert "± 0.000 (2)" in row  # identical actors: zero spread over the two seeds


def test_cli_rejects_unknown_key_and_resume(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        train_main(["--algo", "ppo-jax", "--env", "QuadHover-v0", "--hyperparams", "num_env:3"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "num_env" in err[0] and "num_envs" in err[0]


def test_learns_to_hover_from_scratch(tmp_path):
    """From a random initial policy (every episode crashes or drifts: RMSE ~2 m) to holding the target within
    a couple of million steps: the learning signal, the advantage signs and the update all have to be right."""
    hp = dict(n_timesteps=1_500_000, num_envs=512, num_steps=32, num_minibatches=8, eval_every=30,
              action_bias=-0.11, log_std_init=-0.5, reward_scale=0.1, train_episode_steps=100, n_eval_envs=16,
              lr_schedule="constant")
    s = ppo_jax.train_ppo_jax("QuadHover-v0", hp, tmp_path, seed=0, verbose=0)
    rows = [ln.split(",") for ln in (tmp_path / "curve.csv").read_text().strip().splitlines()[1:]]
    untrained = float(rows[0][4])  # iteration 0
    assert untrained > 1.0, untrained  # the untrained policy does not hover
    assert s["best_eval_rmse"] < 0.3 * untrained, (untrained, s)

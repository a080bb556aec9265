"""ppo-jax in-training evaluation: the success rate is the benchmark's (episode_metrics on the same episodes),
it is recorded in curve.csv / summary.json, and best_policy.zip refuses evals clearly below the PID's success."""

from __future__ import annotations

import numpy as np
import pytest

jax = pytest.importorskip("jax")
pytest.importorskip("optax")

import gymnasium as gym  # noqa: E402

from sixdof.baselines import ppo_jax  # noqa: E402
from sixdof.baselines.evaluate import episode_metrics, run_episodes  # noqa: E402
from sixdof.baselines.train import load_policy  # noqa: E402

ENV = "AUVDepth-v0"
N, STEPS, SEED = 12, 300, 7


def test_device_eval_scores_episodes_as_the_benchmark(tmp_path):
    """Runs :func:`_device_eval_check` in a fresh interpreter: inside a pytest-xdist worker that had run other
    tests, XLA crashed twice while compiling or loading this graph (SIGSEGV / SIGABRT in
    ``backend_compile_and_load`` and in the compile-cache read), while the file alone passes; a subprocess keeps
    the check and isolates it (as tests/test_sweep.py does for Ray)."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "JAX_ENABLE_X64": "1"}  # as tests/conftest.py
    out = subprocess.run([sys.executable, __file__, str(tmp_path)], capture_output=True, text=True, timeout=900,
                         env=env, start_new_session=True)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert "device eval check passed" in out.stdout


def _device_eval_check(tmp_path):
    """The same constant-stern policy run by the in-training (on-device) eval and by the benchmark's host loop
    (run_episodes + the saved numpy policy) on the same seeded episodes: identical per-episode success, RMSE
    and failure. Stern 0 holds the start depth (success only where it starts within 0.5 m of the target);
    stern 0.6 dives (some episodes end early, too deep: failures with the last error held)."""
    kw = dict(target_change=False, max_episode_steps=STEPS)
    cfg = ppo_jax.make_config({"num_envs": 8, "num_steps": 4, "num_minibatches": 1, "n_eval_envs": N})
    venv = gym.make_vec(ENV, num_envs=8, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP, **kw)
    eval_venv = gym.make_vec(ENV, num_envs=N, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP, **kw)
    host_venv = gym.make_vec(ENV, num_envs=N, **kw)
    eval_venv.reset(seed=SEED)
    dt = float(eval_venv.unwrapped.params.dt)
    init, _, evaluate = ppo_jax._build(cfg, venv.unwrapped, eval_venv.unwrapped, "depth_error", 1)
    ts0 = init(jax.random.PRNGKey(0))
    for stern in (0.0, 0.6):
        actor = [dict(layer) for layer in ts0.params["actor"]]
        actor[-1] = {"w": actor[-1]["w"] * 0.0, "b": actor[-1]["b"] * 0.0 + stern}  # greedy action = stern
        ts = ts0._replace(params=dict(ts0.params, actor=actor))
        out = jax.device_get(evaluate(ts, eval_venv.unwrapped.carry))
        dev = ppo_jax._eval_episode_data(out, dt, SEED)
        path = ppo_jax.save_mlp_policy(tmp_path / "c.zip", actor, ts.stats, cfg.obs_clip, {"env_id": ENV})
        host = run_episodes(host_venv, load_policy(path), ENV, SEED, STEPS)
        dm = [episode_metrics(dev, i, ENV, STEPS) for i in range(N)]
        for i in range(N):
            b = episode_metrics(host, i, ENV, STEPS)
            for k in ("success", "failed", "steps"):
                assert dm[i][k] == b[k], (stern, i, k, dm[i][k], b[k])
            np.testing.assert_allclose(dm[i]["rmse"], b["rmse"], rtol=1e-4)
        rate = ppo_jax.success_rate(dev, ENV, STEPS)
        assert rate == ppo_jax.success_rate(host, ENV, STEPS) == np.mean([m["success"] for m in dm])
        fails = sum(m["failed"] for m in dm)
        if stern == 0.0:
            assert 0.0 < rate < 1.0, rate  # a mix: the start offset is U(-3, 3) m against the 0.5 m tolerance
        else:
            assert rate == 0.0 and fails > 0, (rate, fails)
        # the curve's RMSE is the benchmark's on these episodes
        np.testing.assert_allclose(out["rmse"], np.mean([m["rmse"] for m in dm]), rtol=1e-4)
    for v in (venv, eval_venv, host_venv):
        v.close()
    print("device eval check passed")


def _curve(path, rmse, success, pid_success=1.0):
    path.mkdir()
    lines = ["iteration,env_steps,wall_s,reward,eval_rmse,pid_rmse,eval_success,pid_success"]
    lines += [f"{i},{1000 * i},{2.0 * i},0.5,{r},0.3,{s},{pid_success}" for i, (r, s) in enumerate(zip(rmse, success))]
    (path / "curve.csv").write_text("\n".join(lines) + "\n")
    return path


def test_best_is_lowest_rmse_among_evals_near_the_pid_success(tmp_path):
    # the rule: (success >= PID - margin, -RMSE), largest wins
    assert ppo_jax.eval_rank(0.2, 0.85, 1.0, 0.1) < ppo_jax.eval_rank(0.5, 0.9, 1.0, 0.1)  # 85 % is refused
    assert ppo_jax.eval_rank(0.2, 0.85, 1.0, 1.0) > ppo_jax.eval_rank(0.5, 0.9, 1.0, 1.0)  # margin 1: RMSE only
    assert ppo_jax.eval_rank(0.2, 0.0, 0.05, 0.1)[0]  # the PID barely succeeds: 0 % is within 10 points
    assert ppo_jax.eval_rank(float("nan"), 1.0, 1.0, 0.1) < ppo_jax.eval_rank(9.0, 1.0, 1.0, 0.1)
    assert ppo_jax.eval_rank(0.2, float("nan"), float("nan"), 0.1)[0]  # no success columns: RMSE only
    # the QuadWaypoint shortcut: low RMSE at 0 % success, then a worse RMSE that does the task
    from sixdof.benchmarks.learning_curves import plot_runs

    a = _curve(tmp_path / "a", [2.0, 0.25, 0.2, 0.35, 0.28], [0.0, 0.0, 0.0, 0.95, 1.0])
    b = _curve(tmp_path / "b", [2.0, 0.25, 0.2], [0.0, 0.0, 0.0])
    table = plot_runs([a, b], tmp_path / "c.png")
    assert table[0]["best_rmse"] == 0.28 and table[0]["best_success"] == 1.0 and table[0]["beat_at_steps"] == 4000
    assert table[1]["best_rmse"] == 0.2 and table[1]["beat_at_steps"] is None  # none qualifies: lowest RMSE


def test_success_margin_must_be_finite():
    with pytest.raises(ValueError, match="success_margin"):
        ppo_jax.make_config({"success_margin": float("nan")})


if __name__ == "__main__":
    import sys
    from pathlib import Path

    _device_eval_check(Path(sys.argv[1]))

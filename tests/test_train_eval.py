"""End-to-end tests of the training CLI (PPO, resume, native vector env) and the benchmark tables.

Budgets are tiny: the single-env JIT cache is shared by the DummyVecEnv runs, so the JAX compilations
dominate (one single-env and two vector-env compilations of QuadHover).
"""

from __future__ import annotations

import csv
import json
import zipfile

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from sixdof.baselines import evaluate as ev  # noqa: E402
from sixdof.baselines import scenarios as scn  # noqa: E402
from sixdof.baselines import train as tr  # noqa: E402

ENV = "QuadHover-v0"
TINY = ["vec_env:dummy", "n_envs:2", "n_steps:256", "batch_size:128", "n_epochs:1",
        "policy_kwargs:{net_arch: [16, 16]}"]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A 1024-step PPO run through the CLI with evaluation and checkpoints, then resumed to 1536 steps."""
    root = tmp_path_factory.mktemp("runs")
    res = tr.main(["--algo", "ppo", "--env", ENV, "--timesteps", "1024", "--seed", "3", "--log-dir", str(root),
                   "--eval-freq", "512", "--eval-episodes", "2", "--save-freq", "512", "--no-progress-bar",
                   "--verbose", "0", "--hyperparams", *TINY, "learning_rate:lin_3e-4"])
    first = {"timesteps": res.timesteps, "segments": json.loads((res.run_dir / "summary.json").read_text())["segments"]}
    res2 = tr.main(["--algo", "ppo", "--env", ENV, "--timesteps", "1536", "--seed", "3", "--resume", str(res.run_dir),
                    "--eval-freq", "0", "--save-freq", "0", "--no-progress-bar", "--verbose", "0",
                    "--hyperparams", *TINY])
    return res, first, res2


def test_overrides_and_yaml():
    o = tr.parse_overrides(["learning_rate:3e-4", "n_steps:256", "normalize:false", "policy_kwargs:{net_arch: [8]}"])
    assert o == {"learning_rate": 3e-4, "n_steps": 256, "normalize": False, "policy_kwargs": {"net_arch": [8]}}
    for algo in tr.ALGOS:
        if algo == "ppo-jax":  # no SB3 keys: its own config (tests/test_ppo_jax.py)
            assert tr.load_hyperparams(algo, "NoSuchEnv-v9", {"num_envs": 3})["num_envs"] == 3  # default entry
            continue
        hp = tr.load_hyperparams(algo, ENV, {"n_envs": 3})
        assert hp["n_envs"] == 3 and hp["vec_env"] in tr.VEC_ENVS
        assert tr.load_hyperparams(algo, "NoSuchEnv-v9")["vec_env"] in tr.VEC_ENVS  # default entry
    with pytest.raises(ValueError, match="key:value"):
        tr.parse_overrides(["learning_rate"])
    with pytest.raises(ValueError, match="vec_env"):
        tr.load_hyperparams("ppo", ENV, {"vec_env": "threads"})


def test_training_writes_loadable_model(run):
    res, first, _ = run
    assert first["timesteps"] >= 1024
    d = res.run_dir
    for name in ("config.yaml", "model.zip", "vecnormalize.pkl", "policy.zip", "evaluations.npz", "summary.json"):
        assert (d / name).is_file(), name
    assert list((d / "checkpoints").glob("rl_model_*_steps.zip"))
    assert list((d / "checkpoints").glob("rl_model_vecnormalize_*_steps.pkl"))
    assert list((d / "tb").rglob("events.out.tfevents.*"))
    assert res.best_policy_path is not None and res.best_policy_path.is_file()
    # the self-contained policy: SB3 zip + metadata with the normalisation statistics
    with zipfile.ZipFile(res.policy_path) as z:
        meta = json.loads(z.read(tr.META_NAME))
    assert meta["env_id"] == ENV and meta["algo"] == "ppo" and len(meta["obs_normalization"]["mean"]) == 25
    pol = tr.load_policy(res.policy_path)
    obs = np.zeros((3, 25), np.float32)
    a = pol.act(obs)
    assert a.shape == (3, 4) and np.all(np.abs(a) <= 1.0)
    # normalisation is the VecNormalize transform
    from stable_baselines3.common.vec_env import VecNormalize

    model = tr._algo_class("ppo").load(res.model_path)
    vn = VecNormalize.load(str(d / "vecnormalize.pkl"), tr.make_vec_env(ENV, 2, "dummy", seed=0))
    x = np.random.default_rng(0).normal(size=(2, 25)).astype(np.float32)
    np.testing.assert_allclose(pol.normalize(x), vn.normalize_obs(x), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(pol.act(x), np.clip(model.predict(vn.normalize_obs(x), deterministic=True)[0], -1, 1),
                               rtol=1e-5, atol=1e-6)


def test_resume_continues_the_run(run):
    res, first, res2 = run
    assert res2.run_dir == res.run_dir
    assert res2.timesteps >= 1536 and res2.timesteps < 1536 + 512
    summary = json.loads((res.run_dir / "summary.json").read_text())
    assert len(summary["segments"]) == 2 == len(first["segments"]) + 1
    assert summary["segments"][1]["from_timesteps"] == first["timesteps"]
    assert list(res.run_dir.glob("resume_*.json"))


def test_native_vec_env_training(tmp_path):
    res = tr.train("ppo", ENV, timesteps=64, seed=0, log_dir=tmp_path, eval_freq=0, save_freq=0, progress_bar=False,
                   tensorboard=False, verbose=0,
                   hyperparams={"vec_env": "native", "n_envs": 4, "n_steps": 16, "batch_size": 32, "n_epochs": 1})
    assert res.timesteps == 64 and res.policy_path.is_file()


def test_scenarios_edit_parameters():
    import gymnasium as gym

    env = gym.make(ENV)
    p0 = env.unwrapped.params
    suite = {s.name: s for s in scn.scenario_suite(ENV)}
    assert {"nominal", "wind", "noise_lag", "mass_plus20", "mass_minus20", "motor_fault"} <= set(suite)
    assert suite["nominal"].params(p0) is None
    assert suite["mass_plus20"].params(p0).vehicle.mass == pytest.approx(1.2 * p0.vehicle.mass)
    g = np.asarray(suite["motor_fault"].params(p0).motor.gain)
    np.testing.assert_allclose(g, [0.7, 1.0, 1.0, 1.0])
    assert p0.vehicle.mass == pytest.approx(env.unwrapped.params.vehicle.mass)  # nominal untouched
    with pytest.raises(ValueError, match="unknown scenarios"):
        scn.scenario_suite(ENV, ["nope"])
    env.close()


def test_metrics_on_a_synthetic_step_response():
    # first-order response of a 1 m step with a 20 % overshoot bump, dt = 0.1 s
    T, dt = 100, 0.1
    t = np.arange(1, T + 1) * dt
    e = np.exp(-t) - 0.2 * np.exp(-((t - 3.0) ** 2))  # signed error, starts at ~1, dips to ~ -0.15
    d = ev.EpisodeData(dt=dt, seeds=[0], action=np.zeros((T, 1, 1)), reward=np.ones((T, 1)), error=np.abs(e)[:, None],
                       signed=e[:, None, None], position=np.zeros((T, 1, 3)), target=np.zeros((T, 1, 3)), power=None,
                       energy=None, success_flag=None, valid=np.ones((T, 1), bool), done_at=np.array([T]),
                       failed=np.array([False]))
    m = ev.episode_metrics(d, 0, "AUVDepth-v0", T)  # tolerance 0.5 on axis 2 (the only tracked axis)
    last_above = np.nonzero(np.abs(e) > 0.5)[0][-1]
    assert m["settling_time"] == pytest.approx((last_above + 1) * dt)
    assert m["overshoot"] == pytest.approx(100 * max(0.0, -e.min()) / e[0])
    assert m["rmse"] == pytest.approx(np.sqrt(np.mean(e**2)))
    assert m["success"] == 1.0 and m["return"] == T


def test_benchmark_writes_tables(run, tmp_path):
    res, _, _ = run
    out = tmp_path / "bench"
    r = ev.main(["--env", ENV, "--policy", str(res.policy_path), "--episodes", "2", "--steps", "30",
                 "--scenarios", "nominal", "motor_fault", "--out", str(out)])
    rows = list(csv.DictReader(open(out / "results.csv")))
    agents = {row["agent"] for row in rows}
    assert "PPO" in agents and len(rows) == 2 * len(agents)
    assert {row["scenario"] for row in rows} == {"nominal", "motor_fault"}
    for row in rows:
        assert 0.0 <= float(row["success"]) <= 1.0 and float(row["rmse"]) >= 0.0
    md = (out / "results.md").read_text()
    assert "| nominal |" in md and "RMSE" in md and "±" in md
    assert (out / f"{ENV}_curves.png").stat().st_size > 10000
    assert len(list(csv.DictReader(open(out / "episodes.csv")))) == 2 * len(rows)
    assert any(str(f).endswith("results.md") for f in r["files"])


def test_residual_policy_adds_to_the_pid(run, tmp_path):
    import gymnasium as gym

    from sixdof.baselines.agent import make_pid

    res = run[0]
    pol = tr.load_policy(res.policy_path)
    path = tr.save_policy(pol.model, tmp_path / "residual.zip", meta=dict(pol.meta, residual={"scale": 0.25}))
    rp = tr.load_policy(path)
    assert rp.name == "PPO+PID" and rp.residual_scale == 0.25
    env = gym.make(ENV)
    pid = make_pid(env)
    obs, _ = env.reset(seed=5)
    rp.reset()
    pid.reset()
    for _ in range(3):
        want = np.clip(pid.act(obs) + 0.25 * pol.act(obs), -1.0, 1.0)
        a = rp.act(obs)
        np.testing.assert_allclose(a, want, rtol=1e-6, atol=1e-6)
        obs, *_ = env.step(a)
    env.close()

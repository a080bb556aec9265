"""CLI hygiene of train / evaluate / enjoy: one-line errors with exit status 2, the shared ``--env-kwargs``
syntax, the announced ``--timesteps`` rounding, the run folder's README/run.json, and the enjoy GIF.

Budgets are tiny (a 384-step PPO run on a DummyVecEnv of numpy-backend envs, 20-step evaluations).
"""

from __future__ import annotations

import json
import shlex
import subprocess
import sys

import numpy as np
import pytest

from sixdof.baselines import enjoy as en
from sixdof.baselines import evaluate as ev
from sixdof.baselines import train as tr
from sixdof.baselines import tuning as tu

ENV = "QuadHover-v0"
MAINS = {"train": tr.main, "evaluate": ev.main, "enjoy": en.main, "tuning": tu.main}


def _fails(capsys, cli: str, argv: list[str]) -> str:
    """Run ``cli``'s main; assert exit status 2 and exactly one line on stderr; return that line."""
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        MAINS[cli](argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err and lines[0].startswith(f"python -m sixdof.baselines.{cli}: error:")
    return lines[0]


# -- the shared --env-kwargs parser --------------------------------------------------------------------------

def test_env_kwargs_syntax():
    kw = tr.parse_env_kwargs(["vehicle=iris", "wind_speed=2", "gust_start:1.5", "sensor_noise=false",
                              "target_box=(1.0, 1.0, 0.5)", "randomize={vehicle.mass: 0.2}", "turbulence_sigma=None",
                              '{"dt": 0.02}'])
    assert kw == {"vehicle": "iris", "wind_speed": 2, "gust_start": 1.5, "sensor_noise": False,
                  "target_box": (1.0, 1.0, 0.5), "randomize": {"vehicle.mass": 0.2}, "turbulence_sigma": None,
                  "dt": 0.02}
    assert tr.parse_env_kwargs('{"vehicle": "iris"}') == {"vehicle": "iris"}  # evaluate's former JSON form
    for bad in (["wind_speed"], ["=2"], ["wind_speed="], ["[1, 2]"]):
        with pytest.raises(tr.CLIError):
            tr.parse_env_kwargs(bad)


def test_env_kwargs_checked_against_the_env():
    assert "wind_speed" in tr.env_kwarg_names(ENV) and "params" in tr.env_kwarg_names(ENV)
    assert "current_speed" in tr.env_kwarg_names("AUVDepth-v0")
    with pytest.raises(tr.CLIError, match=r"unknown key 'wnd_speed'.*did you mean wind_speed.*accepted keys: .*wind_speed"):
        tr.check_env_kwargs(ENV, {"wnd_speed": 2.0})
    with pytest.raises(tr.CLIError, match=r"bad value wind_speed='fast'"):
        tr.check_env_kwargs(ENV, {"vehicle": "iris", "wind_speed": "fast"})  # the culprit, not the good key
    with pytest.raises(tr.CLIError, match=r"bad value vehicle='bogus'.*crazyflie"):
        tr.check_env_kwargs(ENV, {"vehicle": "bogus"})
    assert tr.check_env_kwargs(ENV, {"vehicle": "iris", "wind_speed": 1.0}) == {"vehicle": "iris", "wind_speed": 1.0}
    with pytest.raises(tr.CLIError, match="unknown env id 'QuadHoover-v0'.*did you mean QuadHover-v0.*AUVDepth-v0"):
        tr.check_env_id("QuadHoover-v0")


# -- one-line errors, exit status 2 ----------------------------------------------------------------------------

@pytest.mark.parametrize("cli,argv,expect", [
    ("train", ["--env", "Nope-v0"], "unknown env id 'Nope-v0'; known ids: "),
    ("train", ["--env", ENV, "--env-kwargs", "wnd_speed=2"], "unknown key 'wnd_speed'"),
    ("train", ["--env", ENV, "--env-kwargs", "wind_speed=fast"], "bad value wind_speed='fast'"),
    ("train", ["--env", ENV, "--env-kwargs", "wind_speed"], "expected KEY=VALUE"),
    ("train", ["--env", ENV, "--hyperparams", "lerning_rate:1e-3"], "unknown key 'lerning_rate'"),
    ("train", ["--env", ENV, "--timesteps", "-5"], "--timesteps must be"),
    ("train", ["--env", ENV, "--env-kwargs", "backend=numpy"], "backend='numpy': the native vector env"),
    ("train", ["--algo", "a2c"], "invalid choice"),
    ("evaluate", ["--env", "Nope-v0"], "unknown env id 'Nope-v0'"),
    ("evaluate", ["--env", ENV, "--env-kwargs", "wnd_speed=2"], "unknown key 'wnd_speed'"),
    ("evaluate", ["--env", ENV, "--env-kwargs", "backend=numpy"], "unknown key 'backend'"),
    ("evaluate", ["--env", ENV, "--env-kwargs", "wind_speed=fast"], "bad value wind_speed='fast'"),
    ("evaluate", ["--env", ENV, "--policy", "no/such.zip"], "--policy no/such.zip: no such file"),
    ("evaluate", ["--env", ENV, "--scenarios", "tornado"], "unknown 'tornado'"),
    ("enjoy", ["--env", "Nope-v0", "--policy", "pid", "--out", "x.gif"], "unknown env id 'Nope-v0'"),
    ("enjoy", ["--env", ENV, "--policy", "no/such.zip", "--out", "x.gif"], "no such file"),
    ("enjoy", ["--env", ENV, "--policy", "pid", "--out", "x.mp4"], "must end in .gif"),
    ("enjoy", ["--policy", "pid", "--out", "x.gif"], "--policy pid needs --env"),
    ("enjoy", ["--env", ENV, "--policy", "pid", "--out", "x.gif", "--env-kwargs", "vehicle=bogus"], "vehicle='bogus'"),
    ("tuning", ["--env", "Nope-v0", "--out", "x.json"], "unknown env id 'Nope-v0'"),
    ("tuning", ["--env", ENV, "--out", "x.json", "--kwargs", '{"vehicle": "bogus"}'], "vehicle='bogus'"),
])
def test_user_errors_are_one_line_and_exit_2(capsys, cli, argv, expect):
    assert expect in _fails(capsys, cli, argv)


def test_no_traceback_from_the_command_line():
    for cli, argv in (("train", ["--env", "Nope-v0"]), ("enjoy", ["--env", ENV, "--policy", "pid", "--out", "x.gif",
                                                                  "--env-kwargs", "wnd=1"])):
        p = subprocess.run([sys.executable, "-m", f"sixdof.baselines.{cli}", *argv], capture_output=True, text=True,
                           timeout=120)
        assert p.returncode == 2
        assert len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr, p.stderr


# -- --timesteps rounding ----------------------------------------------------------------------------------------

def test_planned_timesteps():
    assert tr.planned_timesteps("ppo", {"n_steps": 128, "n_envs": 128}, 20000) == (
        32768, "whole rollouts of n_steps x n_envs = 128 x 128 = 16384")
    assert tr.planned_timesteps("ppo", {"n_steps": 16, "n_envs": 4}, 64) == (64, None)
    assert tr.planned_timesteps("ppo", {"n_steps": 64, "n_envs": 2}, 1000, done=384) == (1024, tr.planned_timesteps(
        "ppo", {"n_steps": 64, "n_envs": 2}, 1000, done=384)[1])
    assert tr.planned_timesteps("sac", {"n_envs": 8}, 100)[0] == 104
    assert tr.planned_timesteps("td3", {"n_envs": 2, "train_freq": [3, "step"]}, 100)[0] == 102
    assert tr.planned_timesteps("sac", {"n_envs": 2, "train_freq": [1, "episode"]}, 100)[1].startswith("whole episodes")


# -- end to end: train -> run folder -> the printed evaluate command -> enjoy -------------------------------------

@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        res = tr.main(["--env", ENV, "--timesteps", "300", "--seed", "1", "--log-dir", str(root), "--eval-freq", "0",
                       "--save-freq", "0", "--no-progress-bar", "--no-tensorboard", "--verbose", "0",
                       "--env-kwargs", "backend=numpy", "wind_speed=1.0",
                       "--hyperparams", "vec_env:dummy", "n_envs:2", "n_steps:64", "batch_size:64", "n_epochs:1",
                       "policy_kwargs:{net_arch: [8]}"])
    return res, buf.getvalue()


def test_rounding_is_printed_and_honoured(tiny_run):
    res, out = tiny_run
    assert "training 384 steps: --timesteps 300 rounded up to whole rollouts of n_steps x n_envs = 64 x 2 = 128" in out
    assert res.timesteps == 384 and res.requested_timesteps == 300
    seg = json.loads((res.run_dir / "summary.json").read_text())["segments"][-1]
    assert seg["requested_timesteps"] == 300 and seg["planned_timesteps"] == 384 == res.timesteps


def test_run_folder_names_the_policy_and_the_commands(tiny_run):
    res, out = tiny_run
    info = json.loads((res.run_dir / "run.json").read_text())
    assert info["load"] == "policy.zip" and info["best_policy"] is None  # no evaluation ran
    assert (res.run_dir / info["load"]).is_file() and res.load_path == res.run_dir / "policy.zip"
    readme = (res.run_dir / "README.txt").read_text()
    assert "Load: policy.zip" in readme and info["evaluate_command"] in readme and info["enjoy_command"] in readme
    assert f"evaluate: {info['evaluate_command']}" in out
    cmd = shlex.split(info["evaluate_command"])
    assert cmd[:3] == ["python", "-m", "sixdof.baselines.evaluate"]
    assert "wind_speed=1.0" in cmd and not any(a.startswith("backend") for a in cmd)  # evaluate runs the JAX vector env


def test_printed_evaluate_command_runs(tiny_run, tmp_path):
    res, _ = tiny_run
    cmd = shlex.split(json.loads((res.run_dir / "run.json").read_text())["evaluate_command"])[3:]
    r = ev.main(cmd + ["--episodes", "2", "--steps", "20", "--scenarios", "nominal", "--no-plots", "--out", str(tmp_path)])
    agents = {row["agent"] for row in r["summary"]}
    assert agents == {"PID", "PPO"}


def test_enjoy_writes_a_gif(tiny_run, tmp_path):
    from PIL import Image

    res, _ = tiny_run
    out = tmp_path / "ppo.gif"
    r = en.main(["--policy", str(res.load_path), "--out", str(out), "--steps", "8", "--every", "4", "--seed", "2",
                 "--env-kwargs", "backend=numpy"])  # env id from the zip's metadata
    assert r["frames"] == 3  # the reset frame and steps 4, 8 (unless the episode ended first)
    with Image.open(out) as im:
        assert im.n_frames == r["frames"] and im.size == (640, 320)
        frames = []
        for k in range(im.n_frames):
            im.seek(k)
            frames.append(np.asarray(im.convert("RGB"), dtype=np.int16))
    assert np.abs(frames[-1] - frames[0]).max() > 0  # the picture changes as the vehicle moves
    pid = en.enjoy(ENV, "pid", tmp_path / "pid.gif", steps=4, every=2, env_kwargs={"backend": "numpy"}, verbose=False)
    assert pid["frames"] == 3 and pid["frame_ms"] == pytest.approx(2 * 10.0)  # real time: 2 steps x 10 ms

"""The Ray Tune sweep CLI: a 2-trial PPO sweep on local Ray (tiny budgets) and its one-line CLI errors.

The sweep trains two seeds of SB3 PPO for 256 steps each and benchmarks them and the PID on 2 nominal
episodes; the JAX compilations dominate (shared through the persistent compile cache). The CLI-error tests
stop before Ray starts.
"""

from __future__ import annotations

import csv
import math
import subprocess
import sys

import pytest

pytest.importorskip("ray")
pytest.importorskip("ray.tune")
pytest.importorskip("stable_baselines3")

from sixdof.baselines import sweep  # noqa: E402

ENV = "QuadHover-v0"


def _cli_error(capsys, argv: list[str]) -> str:
    with pytest.raises(SystemExit) as exc:
        sweep.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith(f"{sweep.PROG}: error:"), err
    return err


def test_parse_seeds_and_grid():
    assert sweep.parse_seeds("0-4") == [0, 1, 2, 3, 4]
    assert sweep.parse_seeds("0,2,5") == [0, 2, 5]
    assert sweep.parse_seeds("3") == [3]
    assert sweep.parse_seeds("0-1,7") == [0, 1, 7]
    for bad in ("", "a", "4-2", "1,1", "-1", "0-"):
        with pytest.raises(ValueError, match="--seeds"):
            sweep.parse_seeds(bad)
    grid = sweep.parse_grid(["learning_rate=1e-4,3e-4", "policy_kwargs={net_arch: [8, 8]},{net_arch: [16]}",
                             "n_steps:64"])
    assert grid == {"learning_rate": [1e-4, 3e-4], "n_steps": [64],
                    "policy_kwargs": [{"net_arch": [8, 8]}, {"net_arch": [16]}]}
    points = sweep.grid_points(grid)
    assert len(points) == 4 and points[0] == {"learning_rate": 1e-4, "policy_kwargs": {"net_arch": [8, 8]},
                                             "n_steps": 64}
    assert sweep.grid_points({}) == [{}]


@pytest.mark.parametrize("argv, needle", [
    (["--seeds", "0-x"], "--seeds"),
    (["--seeds", "3-1"], "--seeds"),
    (["--grid", "learnin_rate=1e-4,3e-4"], "did you mean learning_rate"),
    (["--grid", "learning_rate"], "--grid"),
    (["--hyperparams", "n_stepz:64"], "did you mean n_steps"),
    (["--env", "QuadHoverr-v0"], "unknown env id"),
    (["--env-kwargs", "wind_sped=2"], "did you mean wind_speed"),
    (["--scenarios", "nominal", "windy"], "windy"),
    (["--address", "auto", "--num-cpus", "2"], "--num-cpus"),
])
def test_cli_errors_are_one_line(capsys, tmp_path, argv, needle):
    err = _cli_error(capsys, ["--env", ENV, "--algo", "ppo", "--out", str(tmp_path / "sweep"), *argv])
    assert needle in err
    assert not (tmp_path / "sweep").exists()  # nothing ran


def test_two_trial_sweep_on_local_ray(tmp_path):
    # Ray runs in its own process group, as a user runs the CLI: a Ray driver inside a pytest-xdist worker
    # forks its node processes from a multithreaded (JAX) process, and a worker died in CI after it
    out = tmp_path / "sweep"
    argv = ["--algo", "ppo", "--env", ENV, "--seeds", "0-1", "--timesteps", "256",
            "--hyperparams", "n_envs:2", "n_steps:64", "batch_size:64", "n_epochs:1",
            "--scenarios", "nominal", "--episodes", "2", "--steps", "100", "--num-cpus", "2",
            "--cpus-per-trial", "1", "--out", str(out), "--ray-verbose", "0"]
    proc = subprocess.run([sys.executable, "-m", "sixdof.baselines.sweep", *argv], capture_output=True, text=True,
                          timeout=900, start_new_session=True, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    with open(out / "sweep.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["seed"]) for r in rows] == [0, 1] and all(r["status"] == "ok" for r in rows)
    for r in rows:
        assert int(r["timesteps"]) == 256
        learned, pid = float(r["rmse_nominal"]), float(r["pid_rmse_nominal"])
        assert math.isfinite(learned) and learned > 0 and math.isfinite(pid) and pid > 0
        assert float(r["ratio_nominal"]) == pytest.approx(learned / pid)
        assert 0.0 <= float(r["success_nominal"]) <= 1.0
        assert (out / "trials" / r["trial"] / "policy.zip").is_file()
    # both trials saw the same evaluation episodes as the PID: one PID benchmark, shared by every row
    assert rows[0]["pid_rmse_nominal"] == rows[1]["pid_rmse_nominal"]
    with open(out / "sweep_points.csv") as f:
        points = list(csv.DictReader(f))
    assert len(points) == 1 and points[0]["n_seeds"] == "2" and points[0]["best"] == "True"
    mean = (float(rows[0]["rmse_nominal"]) + float(rows[1]["rmse_nominal"])) / 2
    assert float(points[0]["rmse_nominal"]) == pytest.approx(mean)
    md = (out / "sweep.md").read_text()
    assert "| p0_s0 | 0 |" in md and "| p0_s1 | 1 |" in md and "| PID |" in md
    assert "Best grid point: p0" in md
    assert md.strip() in proc.stdout  # printed at the end

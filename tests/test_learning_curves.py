"""benchmarks.learning_curves: when each run first reached the PID, the PNG, and a clear error on a bad folder."""

from __future__ import annotations

from sixdof.benchmarks.learning_curves import main, plot_runs


def _run(path, rmses, pid=0.1):
    path.mkdir()
    lines = ["iteration,env_steps,wall_s,reward,eval_rmse,pid_rmse"]
    lines += [f"{i},{1000 * i},{2.0 * i},0.5,{r},{pid}" for i, r in enumerate(rmses)]
    (path / "curve.csv").write_text("\n".join(lines) + "\n")
    return path


def test_first_crossing_of_the_pid_and_the_png(tmp_path):
    a = _run(tmp_path / "a", [2.0, 0.5, 0.12, 0.09, 0.095])
    b = _run(tmp_path / "b", [2.0, 0.7, 0.3, 0.2, 0.15])
    table = plot_runs([a, b], tmp_path / "c.png")
    assert (tmp_path / "c.png").stat().st_size > 1000
    assert table[0]["beat_at_steps"] == 3000 and table[0]["beat_at_wall_s"] == 6.0 and table[0]["best_rmse"] == 0.09
    assert table[1]["beat_at_steps"] is None and table[1]["best_rmse"] == 0.15


def test_missing_curve_is_one_line_and_exit_2(tmp_path, capsys):
    assert main([str(tmp_path), "--out", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "curve.csv" in err[0]

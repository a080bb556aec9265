"""The README table command: family pooling, ratios, the marked README block, CLI errors, one tiny real run."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sixdof.baselines.benchmark_table import BEGIN, END, family_stats, main, render_tables, replace_block


def _row(agent: str, scenario: str, rmse: float, success: float = 1.0, effort: float = 0.1, env: str = "QuadHover-v0"):
    return {"env": env, "scenario": scenario, "agent": agent, "rmse": rmse, "success": success, "effort": effort}


def _summary():
    rng = np.random.default_rng(3)
    seeds = rng.uniform(0.05, 0.2, size=(2, 3))
    rows = [_row("PID", "nominal", 0.12), _row("PID", "wind", 0.10)]
    for k in range(3):
        rows.append(_row(f"PPO-JAX s{k}", "nominal", seeds[0, k], success=k / 2))
        rows.append(_row(f"PPO-JAX s{k}", "wind", seeds[1, k]))
    rows.append(_row("PPO", "nominal", 0.5, success=0.0))
    rows.append(_row("PPO", "wind", 0.09))
    return rows, seeds


def test_family_stats_pools_the_training_seeds():
    rows, seeds = _summary()
    s = family_stats(rows, "QuadHover-v0", "nominal", "PPO-JAX")
    assert s["n"] == 3
    assert s["rmse"] == pytest.approx(seeds[0].mean())
    assert s["rmse_std"] == pytest.approx(seeds[0].std())
    assert s["success"] == pytest.approx(0.5)
    one = family_stats(rows, "QuadHover-v0", "wind", "PPO")
    assert one["n"] == 1 and math.isnan(one["rmse_std"]) and one["rmse"] == 0.09
    assert family_stats(rows, "QuadHover-v0", "nominal", "SAC")["n"] == 0


def test_render_marks_worse_scenarios_and_counts_better_ones():
    rows, seeds = _summary()
    text = render_tables(rows)
    nominal_ratio = seeds[0].mean() / 0.12
    line = next(ln for ln in text.splitlines() if ln.startswith("| nominal"))
    want = f"{nominal_ratio:.2f}"
    assert (f"**{want}**" in line) == (nominal_ratio > 1.0) and want in line
    assert "**4.17**" in line  # SB3 PPO: 0.5 / 0.12
    # PPO-JAX appears before the other families, and the overview counts scenarios better than the PID
    head = next(ln for ln in text.splitlines() if ln.startswith("| scenario"))
    assert head.index("PPO-JAX (3 seeds)") < head.index("PPO (1 seed)")
    ppo_line = next(ln for ln in text.splitlines() if ln.startswith("| QuadHover-v0") and "| PPO (1)" in ln)
    assert "1 of 2" in ppo_line and "nominal (4.17)" in ppo_line


def test_replace_block_keeps_the_rest_and_names_a_missing_marker():
    text = f"intro\n{BEGIN}\nold table\n{END}\noutro\n"
    new = replace_block(text, "| new |\n")
    assert new == f"intro\n{BEGIN}\n| new |\n{END}\noutro\n"
    assert replace_block(new, "| new |") == new  # idempotent
    with pytest.raises(ValueError, match="pid-vs-learned:end"):
        replace_block(f"{BEGIN}\n", "x")
    with pytest.raises(ValueError, match="comes before"):
        replace_block(f"{END}\n{BEGIN}\n", "x")


@pytest.mark.parametrize("argv, needle", [
    (["--env", "QuadHoover-v0"], "unknown env id 'QuadHoover-v0'"),
    (["--env", "QuadHover-v0", "--episodes", "0"], "--episodes must be >= 1"),
    (["--env", "QuadHover-v0", "--scenarios", "tornado"], "unknown 'tornado'"),
    (["--env", "QuadHover-v0", "--readme", "/nonexistent/README.md"], "no such file"),
])
def test_cli_errors_are_one_line(argv, needle, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1 and "Traceback" not in err


def test_cli_refuses_a_readme_without_markers_before_running(tmp_path, capsys):
    readme = tmp_path / "README.md"
    readme.write_text("no markers here\n")
    with pytest.raises(SystemExit) as exc:
        main(["--env", "QuadHover-v0", "--readme", str(readme)])
    assert exc.value.code == 2 and "no marker line" in capsys.readouterr().err
    assert readme.read_text() == "no markers here\n"


def test_tiny_run_writes_the_table_into_the_readme(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n{BEGIN}\nstale\n{END}\ntail\n")
    table = main(["--env", "AUVHeading-v0", "--episodes", "2", "--steps", "20", "--scenarios", "nominal",
                  "--no-plots", "--out", str(tmp_path / "out"), "--readme", str(readme)])
    text = readme.read_text()
    assert "stale" not in text and text.startswith("# x\n") and text.endswith(f"{END}\ntail\n")
    assert "**AUVHeading-v0**" in table and "| nominal |" in table
    assert (tmp_path / "out" / "table.md").read_text().strip() == table.strip()
    assert (tmp_path / "out" / "results.csv").is_file()

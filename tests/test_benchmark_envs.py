"""The env-rate benchmark table (``python -m sixdof.benchmarks.envs``): interleaved rounds and the quad ratio."""

from __future__ import annotations

import os

import pytest

from sixdof.benchmarks.common import interleaved_median_rates


def test_interleaved_rounds_time_every_run_once_per_round():
    """Each round times every run once, in order (so a load change moves all of them alike), and the result is
    the median of the rounds' rates."""
    order: list[str] = []

    def make(name: str, items: int):
        def run() -> int:
            order.append(name)
            return items
        return run

    rates = interleaved_median_rates({"a": make("a", 10), "b": make("b", 1000)}, repeats=3, min_time=0.0)
    assert order == ["a", "b"] * 3
    assert rates["b"] > rates["a"] > 0


def test_rate_table_has_the_quad_ratio_column(capsys):
    from sixdof.benchmarks.envs import REFERENCE_ID, print_rate_table

    print_rate_table([REFERENCE_ID, "AUVDepth-v0"], [2], repeats=1, min_time=0.01)
    lines = capsys.readouterr().out.splitlines()
    header = [c.strip() for c in lines[-4].split("|")[1:-1]]
    assert header[-2:] == [f"{REFERENCE_ID} / id at N=2", f"{REFERENCE_ID} / id, native N=2"]
    assert header[-3] == "make_vec native N=2" and header[-4] == "make_vec N=2"
    rows = {cells[0]: cells for cells in ([c.strip() for c in line.split("|")[1:-1]] for line in lines[-2:])}
    assert rows[REFERENCE_ID][-2:] == ["1.00x", "1.00x"]
    for ratio_col, rate_col in ((-2, -4), (-1, -3)):  # the JAX vector envs' ratio, then the native ones'
        quad, auv = (float(rows[i][rate_col].replace(",", "")) for i in (REFERENCE_ID, "AUVDepth-v0"))
        assert rows["AUVDepth-v0"][ratio_col].endswith("x")
        # the rates print rounded to whole steps/s (+-0.5 each) and the ratio to 0.01
        rounding = quad / auv * (0.5 / quad + 0.5 / auv) + 0.006
        assert float(rows["AUVDepth-v0"][ratio_col][:-1]) == pytest.approx(quad / auv, abs=rounding)
    assert all(float(c.replace(",", "")) > 0 for c in rows["AUVDepth-v0"][2:-2])


if __name__ == "__main__":  # pragma: no cover
    pytest.main([__file__])


def test_native_vector_split_times_the_c_calls_inside_the_step(capsys):
    """``python -m sixdof.benchmarks.native_vector``: the C batch call and the C output pass are timed inside
    each ``env.step`` (neither longer than the step), the autoreset ran, and the timers are taken off again."""
    from sixdof.benchmarks import native_vector as bench
    from sixdof.envs import native_vector

    run_before = native_vector._run
    bench.main(["--ids", "QuadHover-v0", "--sizes", "16", "--steps", "40", "--lanes", "off,vector"])
    assert native_vector._run is run_before
    lines = capsys.readouterr().out.splitlines()
    assert "C output pass" in lines[1] and "lanes" in lines[1]
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in lines[3:5]]
    assert [r[:2] for r in rows] == [["QuadHover-v0", "16"]] * 2
    assert rows[0][2] == "off" and rows[1][2] in native_vector.LANE_MODES  # float64 here: "vector" falls back
    for cells in rows:
        step, c_call, out_pass, python, resets = (float(c) for c in cells[3:8])
        assert 0 < c_call < step and 0 < out_pass < step and python > 0
        assert resets > 0  # random actions: some sub-envs ended and were reset inside the timed steps
    with pytest.raises(SystemExit) as exc:
        bench.main(["--lanes", "fast"])
    assert exc.value.code == 2 and "unknown mode 'fast'" in capsys.readouterr().err


def test_native_vector_malloc_table_takes_the_median_of_its_processes(monkeypatch):
    """``--malloc``: each id alone in fresh processes, tuning off and on alternately; each row is the median
    over its processes (the processes stubbed here with fixed rows)."""
    import json
    import subprocess

    from sixdof.benchmarks import native_vector as bench

    calls = []

    def fake_run(cmd, env, **kw):
        setting = env["SIXDOF_MALLOC_TUNING"]
        calls.append((cmd[cmd.index("--ids") + 1], setting))
        step = {"off": [2.0, 4.0], "on": [1.0, 4.0]}[setting][sum(c[1] == setting for c in calls) - 1]
        row = ["QuadHover-v0", "1000", "vector", str(step), "0", "0", "0", "1.0", "x", f"{1000 / step * 1e3:,.0f}"]
        out = json.dumps({"tuned": setting == "on", "rows": [row]})
        return subprocess.CompletedProcess(cmd, 0, stdout="noise\n" + out + "\n")

    monkeypatch.setattr(bench.subprocess, "run", fake_run)
    rows = bench.malloc_rows(["QuadHover-v0"], ["--sizes", "1000"], processes=2)
    assert calls == [("QuadHover-v0", "off"), ("QuadHover-v0", "on")] * 2
    assert [r[3] for r in rows] == ["on", "off"]
    assert rows[0][4] == "2.500" and rows[0][5] == "400,000"  # the median of 1 and 4 ms
    assert rows[0][6] == "625,000"  # the median of the processes' mean-step rates, 1,000,000 and 250,000
    assert rows[1][4] == "3.000" and rows[1][5] == "333,333" and rows[1][6] == "375,000"
    # a child that could not tune (a MALLOC_* variable set, no glibc): its rows say so
    untuned = lambda cmd, env, **kw: subprocess.CompletedProcess(cmd, 0, stdout=json.dumps(  # noqa: E731
        {"tuned": False, "rows": [["QuadHover-v0", "1000", "vector", "1.0", "0", "0", "0", "1.0", "x", "1,000"]]}))
    monkeypatch.setattr(bench.subprocess, "run", untuned)
    assert [r[3] for r in bench.malloc_rows(["QuadHover-v0"], [], processes=1)] == ["on (tuned: [False])", "off"]


def test_malloc_tuning_is_on_by_default_and_can_be_turned_off(monkeypatch):
    """glibc: the native vector env keeps freed step outputs in the heap, once per process, unless
    $SIXDOF_MALLOC_TUNING=off or the user set a MALLOC_* variable (the per-process flag reset between cases)."""
    import ctypes

    from sixdof.envs import native_vector

    for k in [k for k in os.environ if k.startswith("MALLOC_")] + [native_vector.MALLOC_TUNING_ENV]:
        monkeypatch.delenv(k, raising=False)
    glibc = hasattr(ctypes.CDLL(None), "mallopt")

    def fresh(**env):
        for k, v in env.items():
            monkeypatch.setenv(k, v)
        monkeypatch.setattr(native_vector, "_malloc_tuned", None)
        first = native_vector.tune_malloc()
        for k in env:
            monkeypatch.delenv(k)
        return first, native_vector.tune_malloc()  # the second call keeps the first answer

    assert fresh() == (glibc, glibc)
    assert fresh(SIXDOF_MALLOC_TUNING="off") == (False, False)
    assert fresh(MALLOC_ARENA_MAX="2") == (False, False)

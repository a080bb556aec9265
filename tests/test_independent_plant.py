"""Physics and interface of the independent REMUS plant (sixdof.benchmarks.plants.remus_independent)."""

from __future__ import annotations

import ast
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sixdof.benchmarks.plants import remus_independent as plant
from sixdof.dynamics.rotations import quat_to_euler

SRC = Path(plant.__file__)
P = plant.PlantParams()
U0 = plant.steady_speed(1500.0)
CRUISE = [0.0, 0.0, 50.0, 1.0, 0.0, 0.0, 0.0, U0, 0.0, 0.0, 0.0, 0.0, 0.0]
REST = [0.0, 0.0, 5.0, 1.0, 0.0, 0.0, 0.0] + [0.0] * 6


def euler(X: np.ndarray) -> np.ndarray:
    return np.array([np.asarray(quat_to_euler(x[3:7])) for x in X])


def test_independent_of_sixdof_equations() -> None:
    tree = ast.parse(SRC.read_text())
    mods = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    mods |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    banned = {"sixdof.dynamics.auv", "sixdof.dynamics.marine", "sixdof.dynamics.marine_effects"}
    assert not mods & banned
    code = ("import sys; from sixdof.benchmarks.plants.remus_independent import simulate; simulate(duration=2.0); "
            "print([m for m in ('sixdof.dynamics.auv', 'sixdof.dynamics.marine', 'sixdof.dynamics.marine_effects') "
            "if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_neutral_at_rest_stays_put() -> None:
    r = plant.open_loop((0.0, 0.0, 0.0), 30.0, x0=REST)
    X = r["X"]
    assert np.max(np.abs(X[:, :3] - X[0, :3])) < 1e-9
    assert np.max(np.abs(X[:, 3:7] - X[0, 3:7])) < 1e-12
    assert np.max(np.abs(X[:, 7:])) < 1e-12


def test_speed_at_1500_rpm() -> None:
    r = plant.open_loop((0.0, 0.0, 1500.0), 80.0, x0=REST, actuators0=(0.0, 0.0, 0.0))
    u = r["X"][:, 7]
    assert 1.3 <= u[-1] <= 1.7
    assert abs(u[-1] - U0) < 2e-3  # integrated surge settles where thrust = drag (analytic root)
    assert abs(r["A"][-1, 2] - 1500.0) < 1e-6 and r["A"][25, 2] < 1500.0  # the shaft lags its command
    slow = plant.open_loop((0.0, 0.0, 1000.0), 80.0, x0=REST)["X"][-1, 7]
    assert 0.6 < slow < u[-1]


def test_control_signs_match_sixdof() -> None:
    """Positive rudder turns to starboard (r > 0), positive stern pitches the nose down, as in sixdof."""
    from sixdof.dynamics.auv import AUVParams, auv_derivative

    x = np.array(CRUISE)
    for u, j, sign in (((0.2, 0.0, 1500.0), 12, 1.0), ((0.0, 0.2, 1500.0), 11, -1.0)):
        ours = plant.open_loop(u, 0.5, x0=x, actuators0=u)["X"][-1, j]
        theirs = float(np.asarray(auv_derivative(x, np.array(u), AUVParams()))[j])
        assert sign * ours > 0 and sign * theirs > 0


def test_buoyancy_excess_rises_at_the_damping_balance() -> None:
    from sixdof.dynamics.auv import AUVParams, auv_derivative

    up = plant.open_loop((0.0, 0.0, 0.0), 40.0, x0=REST, buoyancy_excess=2.0)["X"]
    down = plant.open_loop((0.0, 0.0, 0.0), 40.0, x0=REST, buoyancy_excess=-2.0)["X"]
    assert up[-1, 2] < REST[2] - 1.0 and down[-1, 2] > REST[2] + 1.0
    # terminal heave speed: Delta B = D_l w + D_q w^2 (zero forward speed: no body lift, no fin force)
    dl, dq = P.damping_linear[2], P.damping_quadratic[2]
    w_t = (-dl + math.sqrt(dl * dl + 4 * dq * 2.0)) / (2 * dq)
    assert abs(-up[-1, 9] - w_t) < 0.02 * w_t and abs(down[-1, 9] - w_t) < 0.02 * w_t
    # the same sign convention as sixdof's buoyancy_offset effect (B -> B + Delta B)
    wdot = float(np.asarray(auv_derivative(np.array(REST), np.zeros(3), AUVParams(effects={"buoyancy_offset": 2.0})))[9])
    assert wdot < 0 and up[1, 9] < 0


def test_fin_damage_reduces_turn_rate() -> None:
    u = (math.radians(10.0), 0.0, 1500.0)
    clean = plant.open_loop(u, 60.0, x0=CRUISE, actuators0=(0.0, 0.0, 1500.0))["X"][:, 12]
    dmg = plant.open_loop(u, 60.0, x0=CRUISE, actuators0=(0.0, 0.0, 1500.0), fin_damage={"rudder": 0.4})["X"][:, 12]
    assert 0 < dmg[-1] < 0.95 * clean[-1]
    # early in the turn the yaw rate is set by the control moment alone: 60 % of the lift, ~60 % of the rate
    assert abs(dmg[10] / clean[10] - 0.6) < 0.05
    # rudder damage leaves the stern-plane response
    s0 = plant.open_loop((0.0, 0.1, 1500.0), 3.0, x0=CRUISE)["X"][-1, 11]
    s1 = plant.open_loop((0.0, 0.1, 1500.0), 3.0, x0=CRUISE, fin_damage={"rudder": 0.4})["X"][-1, 11]
    assert s1 == pytest.approx(s0, rel=1e-3)  # (only via the weak roll-yaw coupling)


def test_current_shifts_the_ground_track() -> None:
    c = (0.25, -0.15)
    kw = dict(duration=60.0, seed=4, noise=False)
    a = plant.simulate(**kw)["truth"]["X"]
    b = plant.simulate(current_ned=c, **kw)["truth"]["X"]
    t = np.arange(a.shape[0]) / 50.0
    shift = b[:, :2] - a[:, :2]
    assert np.max(np.abs(shift - np.outer(t, c))) < 1e-6  # Galilean: the water-relative motion is identical
    assert np.max(np.abs(b[:, 2] - a[:, 2])) < 1e-6  # horizontal current: the depth track is unchanged


def test_autopilot_tracks_heading_and_depth() -> None:
    r = plant.simulate(duration=90.0, seed=0, initial={"heading": 0.0, "depth": 5.0, "rpm": 1400.0},
                       events=[(5.0, "heading", math.radians(90.0)), (5.0, "depth", 10.0)])
    X = r["truth"]["X"]
    e = euler(X)
    tail = slice(-500, None)
    assert np.max(np.abs(np.degrees(e[tail, 2]) - 90.0)) < 3.0
    assert np.max(np.abs(X[tail, 2] - 10.0)) < 0.3
    assert np.degrees(e[:, 1]).min() < -5.0  # it dived nose-down to get there


def test_full_log_is_informative_and_fast() -> None:
    t0 = time.perf_counter()
    r = plant.simulate()  # 300 s at 50 Hz
    elapsed = time.perf_counter() - t0
    assert elapsed < 30.0, f"300 s took {elapsed:.1f} s"
    X, U = r["X"], r["U"]
    assert X.shape == (15000, 13) and U.shape == (15000, 3) and r["dt"] == pytest.approx(0.02)
    assert np.degrees(np.std(U[:, 0])) > 1.0 and np.degrees(np.std(U[:, 1])) > 1.0  # dithered, manoeuvring
    assert np.all(np.abs(U[:, :2]) <= P.fin_max + 1e-12) and np.all(U[:, 2] <= P.rpm_max)
    kinds = {k for _, k, _ in r["truth"]["events"]}
    assert {"heading", "depth"} <= kinds
    # the log holds commands, not the lagged actuators
    assert np.max(np.abs(U[:, 0] - r["truth"]["actuators"][:, 0])) > math.radians(1.0)
    # measured = truth + noise of the stated size
    d = X[:, :3] - r["truth"]["X"][:, :3]
    assert 0.015 < np.std(d) < 0.025
    dv = X[:, 7:10] - r["truth"]["X"][:, 7:10]
    assert 0.004 < np.std(dv) < 0.006


def test_same_seed_same_log() -> None:
    a = plant.simulate(duration=20.0, seed=7)
    b = plant.simulate(duration=20.0, seed=7)
    c = plant.simulate(duration=20.0, seed=8)
    assert np.array_equal(a["X"], b["X"]) and np.array_equal(a["U"], b["U"])
    assert not np.allclose(a["U"], c["U"])
    # noise has its own stream: switching it off keeps the plan
    q = plant.simulate(duration=20.0, seed=7, noise=False)
    assert q["truth"]["events"] == a["truth"]["events"] and q["truth"]["initial"] == a["truth"]["initial"]


@pytest.mark.parametrize("kw, match", [
    (dict(current_ned=(float("nan"), 0.0)), "nan"),
    (dict(current_ned=(0.1,)), "current_ned"),
    (dict(fin_damage={"rudder": -0.2}), "-0.2"),
    (dict(fin_damage={"stern": 1.5}), "1.5"),
    (dict(fin_damage={"elevator": 0.2}), "elevator"),
    (dict(buoyancy_excess=float("inf")), "buoyancy_excess"),
    (dict(duration=-1.0), "-1.0"),
    (dict(noise={"gps": 1.0}), "gps"),
])
def test_bad_input_raises(kw: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        plant.simulate(**{"duration": 1.0, **kw})


def test_log_round_trip(tmp_path: Path) -> None:
    from sixdof.identify.csvlog import read_csv_log
    from sixdof.identify.marine_logs import marine_log_data

    p = plant.write_log(tmp_path / "a.csv", duration=20.0, seed=2, buoyancy_excess=1.5, fin_damage={"rudder": 0.3})
    ref = plant.simulate(duration=20.0, seed=2, buoyancy_excess=1.5, fin_damage={"rudder": 0.3})
    md = marine_log_data(read_csv_log(p), "auv")
    assert np.allclose(md.inputs["x"], ref["X"], rtol=0, atol=1e-9)
    assert np.allclose(md.inputs["u"], ref["U"], rtol=0, atol=1e-9)
    assert md.fs == pytest.approx(50.0)
    side = json.loads((tmp_path / "a.csv.json").read_text())
    assert "buoyancy" not in json.dumps(side) and side["vehicle"] == "auv"  # nothing declared to the fit
    truth = json.loads((tmp_path / "a.truth.json").read_text())
    assert truth["buoyancy_offset"] == 1.5 and truth["fin_lift_factor"] == [pytest.approx(0.7), 1.0]


def test_cli(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    rc = plant.main(["--out", str(tmp_path), "--seed", "3", "--count", "2", "--duration", "5", "--current", "0.1,0.2",
                     "--fin-damage", "rudder=0.4", "--buoyancy-excess", "-1"])
    assert rc == 0
    for s in (3, 4):
        tr = json.loads((tmp_path / f"remus_s{s}.truth.json").read_text())
        assert tr["seed"] == s and tr["current_ned"] == [0.1, 0.2, 0.0] and tr["buoyancy_excess"] == -1.0
        assert tr["fin_damage"] == {"rudder": 0.4}
        assert (tmp_path / f"remus_s{s}.csv").is_file()
    assert plant.main(["--out", str(tmp_path), "--duration", "5", "--fin-damage", "elevator=0.3"]) == 2
    assert "elevator" in capsys.readouterr().err


def test_plant_figures_plausible_and_unlike_sixdof() -> None:
    f = plant.plant_figures()
    assert 1.3 < f["speed_1500rpm_mps"] < 1.7
    assert 12.0 < f["turn_diameter_10deg_m"] < 60.0  # a REMUS-class turning circle, wider than sixdof's 12 m
    assert -30.0 < f["pitch_5deg_stern_steady_deg"] < -5.0  # settles (hydrostatics + fins), nose down
    assert f["pitch_5deg_stern_extreme_deg"] > -35.0

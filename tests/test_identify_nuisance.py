"""Per-flight nuisance, the flight-to-flight spread test and pooled diagnosis, on synthetic Crazyflie flights.

The baseline flights differ in payload (true mass change per flight, below) and battery level, as real flights
do; the plant has no other effect. Truths are the injected values; nothing is compared with a number the code
produced before. Synthetic pattern channels are almost noise-free, so the rotor factors barely vary between
synthetic flights; the quantities that feel a per-flight mass are the thrust-channel ones (drag, motor lag,
battery exponent), which is where the nuisance matters here.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sixdof.identify.calibrated import calibrate, diagnose
from sixdof.identify.loop import GroupNuisanceModel, LoopConfig, effect_spread, group_parts, spread_test
from sixdof.identify.model_data import concat_data
from sixdof.identify.quad_logs import crazyflie_data
from sixdof.identify.quad_model import QuadModel
from sixdof.identify.report import build_report
from sixdof.identify.synthetic import simulate_crazyflie

#: true per-flight payload [kg] (battery packs and decks of a few grams) and battery start voltage [V] of the
#: five baseline flights (not correlated)
BASE_MASS = [0.002, -0.003, 0.004, -0.001, 0.0]
BASE_VSTART = [4.15, 3.95, 4.05, 3.9, 4.1]


def _flight(effects: dict, seed: int, v_start: float = 4.05):
    return crazyflie_data(simulate_crazyflie(effects, seed=seed, v_start=v_start, profile="crazypad"))


@pytest.fixture(scope="module")
def baseline():
    parts = [_flight({"mass_change": dm}, 40 + i, v) for i, (dm, v) in enumerate(zip(BASE_MASS, BASE_VSTART))]
    model = QuadModel()
    cal, res = calibrate(model, parts, LoopConfig(max_effects=3))
    return parts, model, cal, res


def test_per_flight_mass_is_a_nuisance_recovered_per_flight(baseline):
    """Each flight's own payload is fitted per file (not an effect of the calibration); the calibration holds
    their mean."""
    parts, model, cal, res = baseline
    assert "mass_change" not in cal.effect_keys and "external_force" not in cal.effect_keys
    per = cal.baseline["nuisance"]["mass_change"]
    assert [r["file"] for r in per] == [p.sources[0]["file"] for p in parts]
    for r, truth in zip(per, BASE_MASS):
        assert abs(r["value"] - truth) < 3e-4, (r["value"], truth)  # 0.3 g of a ~33 g vehicle
    assert abs(cal.theta["mass_change"] - np.mean(BASE_MASS)) < 2e-4
    sp = cal.spread["mass_change"]
    assert sp["nuisance"] and sp["n"] == len(parts)
    assert abs(sp["std"] - np.std(BASE_MASS, ddof=1)) < 0.2 * np.std(BASE_MASS, ddof=1)
    # the battery levels differ, but the plant's thrust does not depend on them: no battery effect
    assert "battery_thrust" not in cal.effect_keys


def test_without_nuisance_the_thrust_channel_spread_is_wide(baseline):
    """Fitted without a per-flight mass, each flight's payload is absorbed by the thrust-channel candidates,
    whose flight-to-flight spread then is several times wider than with the nuisance."""
    parts, model, cal, _ = baseline
    sp0 = effect_spread(model, parts, cal.theta_vector(model), LoopConfig(nuisance=()))
    for p in ("drag_linear", "motor_tau", "battery_exponent"):
        assert sp0[p]["std"] > 3.0 * cal.spread[p]["std"], (p, sp0[p], cal.spread[p])


def test_wrapper_predicts_each_file_with_its_own_value(baseline):
    """GroupNuisanceModel: file g is predicted by the base model with shared + deviation_g; its Jacobian
    column of a deviation is zero outside that file (fast per-sample path and per-file path agree)."""
    parts, model, cal, _ = baseline
    data = concat_data(parts[:3])
    wm = GroupNuisanceModel(model, ("mass_change",), data)
    th = wm.extend(cal.theta_vector(model))
    th[wm.index(["mass_change@flight1"])[0]] = 0.002
    y = wm.predict(th, data)
    for g, idx, sub, _ in group_parts(data):
        tb = cal.theta_vector(model)
        tb[model.index(["mass_change"])[0]] += 0.002 if g == 1 else 0.0
        np.testing.assert_allclose(y[idx], model.predict(tb, sub), rtol=1e-12, atol=1e-12)
    wm._fast = False
    np.testing.assert_allclose(wm.predict(th, data), y, rtol=1e-12, atol=1e-12)
    J_slow = wm.jacobian(th, data, ["mass_change@flight1", "motor_tau"])
    wm._fast = True
    J = wm.jacobian(th, data, ["mass_change@flight1", "motor_tau"])
    np.testing.assert_allclose(J, J_slow, rtol=1e-6, atol=1e-9 * np.abs(J).max())
    assert np.all(J[data.groups != 1, :, 0] == 0.0) and np.abs(J[data.groups == 1, 0, 0]).max() > 0


def test_rotor_loss_on_a_flight_with_another_payload(baseline):
    """A 5 % rotor-3 loss flown with 3 g more payload: the rotor is the finding, the payload is the flight's
    nuisance (its shift from the baseline mean recovered), not a defect."""
    _, model, cal, _ = baseline
    d = _flight({"mass_change": 0.003, "thrust_factor_3": 0.95}, seed=50)
    res = diagnose(cal, d, model=model)
    assert res.effect_keys[:1] == ["rotor_thrust_loss@3"] and "mass_change" not in res.effect_keys
    assert abs(res.final_fit.values["thrust_factor_3"] - 0.95) < 0.01
    conf = res.added[0]["confidence"]
    assert conf["z"] >= 3 and conf["confidence"] >= 0.99 and conf["n_flights"] == 1
    nu = res.nuisance["mass_change"]
    assert abs(nu["mean_deviation"] - (0.003 - np.mean(BASE_MASS))) < 3e-4
    assert res.search is not None and res.search["agree"]


def test_drag_found_only_with_the_nuisance(baseline):
    """Extra vertical drag (a card taped under the frame), on a flight with less payload: with per-flight mass
    its change is far beyond the (narrow) spread; without, the spread widened by the payload differences hides
    it. At the 0.3 m/s of this routine linear and quadratic drag are alike: either names it, with the true
    drag force at the flight's vertical speeds."""
    parts, model, cal, _ = baseline
    d = _flight({"mass_change": -0.001, "drag_linear": 0.04}, seed=51)
    res = diagnose(cal, d, model=model)
    drags = {"linear_drag", "quadratic_drag"}
    assert res.effect_keys and res.effect_keys[0] in drags, res.effect_keys
    vz = d.inputs["vz"][d.use]
    th = res.final_fit.values
    f_true = 0.04 * vz  # [N] along the thrust axis, opposing the vertical speed
    f_fit = th.get("drag_linear", 0.0) * vz + (th.get("drag_quadratic", 0.0) - cal.theta["drag_quadratic"]) * np.abs(vz) * vz
    gain = float(f_fit @ f_true / (f_true @ f_true))  # size of the fitted drag force along the true one
    assert abs(gain - 1.0) < 0.25, gain
    sp0 = effect_spread(model, parts, cal.theta_vector(model), LoopConfig(nuisance=()))
    cal0 = dataclasses.replace(cal, spread=sp0)
    res0 = diagnose(cal0, d, LoopConfig(nuisance=()), model=model)
    assert not drags & set(res0.effect_keys), res0.effect_keys
    # linear drag was rejected for the spread: fitted and within it, or screened out as within it
    it0 = res0.iterations[0]
    rows = [r for r in it0["evaluated"] if r["key"] == "linear_drag"]
    assert ("linear_drag" in it0["screened_within_spread"]
            or (rows and any("flight-to-flight spread" in w for w in rows[0]["rejected_because"])))


def test_pooled_flights_turn_a_consistent_shift_into_a_finding(baseline):
    """Three flights that each carry ~12 g extra payload: one flight alone is within the baseline's payload
    spread at the 99 % level (5 baseline flights: Student-t with 4 dof, z < 4.6), the three pooled are beyond
    it; the pooled z follows from the true payloads: (mean shift) / (std_baseline sqrt(1/3 + 1/5))."""
    _, model, cal, _ = baseline
    extra = [0.0125, 0.0115, 0.012]
    ds = [_flight({"mass_change": dm}, seed=60 + i) for i, dm in enumerate(extra)]
    singles = [diagnose(cal, d, model=model).nuisance["mass_change"]["vs_baseline"] for d in ds]
    res = diagnose(cal, ds, model=model)
    pooled = res.nuisance["mass_change"]["vs_baseline"]
    sd = np.std(BASE_MASS, ddof=1)
    z_expected = (np.mean(extra) - np.mean(BASE_MASS)) / (sd * math.sqrt(1 / 3 + 1 / 5))
    assert abs(pooled["z"] - z_expected) < 0.2 * z_expected, (pooled["z"], z_expected)
    assert pooled["finding"] and pooled["confidence"] >= 0.99 and pooled["n_flights"] == 3
    assert not any(s["finding"] for s in singles) and all(s["z"] < pooled["z"] for s in singles)
    st = spread_test(pooled["change"], cal.spread["mass_change"], 3)
    assert st is not None and st["z"] == pytest.approx(pooled["z"])
    # the verdict names it as a finding with its confidence
    rep = build_report(res, vehicle="crazyflie", calibration=cal, extra={"nuisance": res.nuisance,
                                                                          "pooled": {"n_flights": 3}})
    s = rep["verdict"]["sentence"]
    assert "more thrust for their weight" in s and "3 flights pooled" in s and "confidence" in s, s
    assert any("pooled over 3 flights" in c for c in rep["verdict"]["caveats"])

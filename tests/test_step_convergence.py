"""Integrator and substep count of every vehicle step, justified by convergence (numpy backend, float64).

Physics step (``quad_step`` / ``auv_step`` / ``rov_step``, controls held over each control period as the envs
hold an action): from a manoeuvring state, integrated over 1-5 s with the env's (dt, substeps) and with 2x, 4x,
8x more substeps, compared with a reference of 16-32x the env's substeps.

* (a) RK4 is 4th order: halving the substep divides the error by 2^4 = 16. The ratio is 16 (1 + O(h)) while the
  leading error term dominates, above the float64 round-off floor; with the reference at R x the env's substeps
  the measured ratio of the 4x -> 8x pair is biased by at most (1 - (4/R)^4) / (1 - (8/R)^4) (6 % at R = 16).
  Accepted: observed order p = log2(ratio) in [3.5, 4.5] (ratio 11.3 ... 22.6) for every pair, measured on the
  root-mean-square state error over the trajectory (per-component maxima can cancel).
  The marine damping ``|nu_r| nu_r`` (ROV: every axis; AUV: roll) is only C^1 at nu_r = 0: a step containing
  a sign change of a relative velocity has a local error O(h^3) whose constant depends on where in the step
  the crossing falls, so per-halving ratios scatter and the order tends to 3. The 4th order is therefore shown
  on an ROV manoeuvre whose relative velocities keep their signs (checked on a fine grid), and the general ROV
  manoeuvre (many crossings) is required to converge with a fitted order in [2.5, 4.5].
* (b) the env setting's error is below a physical bound: for every observed quantity, the 1-sigma noise of one
  sample of the env's own sensor of it (from the env's default parameters), so an agent cannot see the
  integration error. The smallest substep count meeting the bound is measured and printed.

Env step (``task.step``): the envs solve the actuator lag (motors, fins, thrusters) exactly and feed its
output at the RK4 stage times (t, t + h/2, t + h) to the stages (``actuator_sampling="stages"``, the default).
Measured on the tasks themselves (sensor noise off, the same disturbance samples for every substep count)
against a 32x reference and printed with the same bounds: (c) the env default's error is below the bound and
the step converges at order >= 3.5 for the quad and the AUV (4; the AUV's current also enters the stages at
their times) and >= 1.8 for the ROV (whose current is held at the substep midpoint: its error at the default
is dominated by the C^1 |nu_r| nu_r damping, see (a)); (d) the scheme before, the end-of-substep output held over the substep
(``actuator_sampling="end"``), is first order, and its error at the default substeps is larger.

Run with ``-s`` to see the tables.
"""

from __future__ import annotations

import functools
import math
from typing import Any, Callable

import numpy as np
import pytest

from sixdof.dynamics import auv as av
from sixdof.dynamics import quadcopter as qd
from sixdof.dynamics import rov as rv
from sixdof.dynamics.mixer import rotor_speeds_from_wrench
from sixdof.dynamics.rotations import euler_to_quat, quat_multiply, quat_to_rotmat
from sixdof.dynamics.sensors.base import sample_interval
from sixdof.envs.auv import AUVTask
from sixdof.envs.quad import QuadTask
from sixdof.envs.rov import ROVTask

FACTORS = (1, 2, 4, 8)  # substeps = factor x the env's
CONJ = np.array([1.0, -1.0, -1.0, -1.0])


def _quat_angle(q1: np.ndarray, q2: np.ndarray) -> float:
    """Rotation angle [rad] between two unit quaternions (scalar first)."""
    d = quat_multiply(q1 * CONJ, q2)
    return float(2.0 * math.atan2(np.linalg.norm(d[1:]), abs(d[0])))


def _gyro_std(imu: Any, dt: float) -> np.ndarray:
    """1-sigma white noise of one gyro sample [rad/s], as imu_step draws it."""
    return np.asarray(imu.gyro_noise_density) / math.sqrt(float(sample_interval(imu.channel, dt)))


def _depth_std(depth: Any) -> float:
    """1-sigma white noise of one depth sample [m]: pressure noise / (rho g)."""
    return float(depth.noise_std) / (float(depth.rho) * float(depth.g))


QUAD_GROUPS = {"position": slice(0, 3), "velocity": slice(3, 6), "attitude": slice(6, 10), "rate": slice(10, 13)}
MARINE_GROUPS = {"position": slice(0, 3), "attitude": slice(3, 7), "velocity": slice(7, 10), "rate": slice(10, 13)}


def quad_bounds(p: Any) -> dict[str, np.ndarray]:
    """QuadHover observation noise: mocap position, estimator velocity and attitude, BMI088 gyro."""
    return {"position": np.asarray(p.position.white_std, float), "velocity": np.full(3, float(p.velocity_noise_std)),
            "attitude": np.array([float(p.attitude_noise_std)]), "rate": _gyro_std(p.imu, float(p.dt))}


def auv_bounds(p: Any) -> dict[str, np.ndarray]:
    """AUV (waypoint mode, all sensors): nav fix x, y and pressure depth z, DVL, AHRS attitude, gyro."""
    return {"position": np.array([*np.asarray(p.nav.white_std, float)[:2], _depth_std(p.depth)]),
            "velocity": np.full(3, float(p.dvl.noise_std)), "attitude": np.array([float(p.attitude_noise_std)]),
            "rate": _gyro_std(p.imu, float(p.dt))}


def rov_bounds(p: Any) -> dict[str, np.ndarray]:
    """ROV: USBL x, y and Bar30 depth z, DVL, compass heading (noise / horizontal field), gyro."""
    field = np.asarray(p.mag.field_world, float)
    return {"position": np.array([*np.asarray(p.usbl.white_std, float)[:2], _depth_std(p.depth)]),
            "velocity": np.full(3, float(p.dvl.noise_std)),
            "attitude": np.array([float(p.mag.noise_std) / math.hypot(field[0], field[1])]),
            "rate": _gyro_std(p.imu, float(p.dt))}


def errors(traj: np.ndarray, ref: np.ndarray, groups: dict[str, slice]) -> dict[str, np.ndarray]:
    """Max over the trajectory of |error| per component (attitude: the rotation angle [rad])."""
    out = {}
    for g, sl in groups.items():
        if g == "attitude":
            out[g] = np.array([max(_quat_angle(a[sl], b[sl]) for a, b in zip(traj, ref))])
        else:
            out[g] = np.max(np.abs(traj[:, sl] - ref[:, sl]), axis=0)
    return out


def worst_ratio(err: dict[str, np.ndarray], bounds: dict[str, np.ndarray]) -> tuple[float, str]:
    """Largest error / bound over all components, and the quantity it belongs to."""
    r = {g: float(np.max(err[g] / bounds[g])) for g in err}
    g = max(r, key=r.__getitem__)
    return r[g], g


def rms(traj: np.ndarray, ref: np.ndarray) -> float:
    return float(np.sqrt(np.mean((traj - ref) ** 2)))


def fitted_order(ns: list[int], e: list[float]) -> float:
    """Least-squares slope of log(error) against log(1 / substeps)."""
    return float(-np.polyfit(np.log(ns), np.log(e), 1)[0])


# --------------------------------------------------------------------------------------------------
# physics steps
# --------------------------------------------------------------------------------------------------


class Case:
    """One manoeuvre: ``step(x, k, substeps)`` advances one control period with the controls of period k."""

    def __init__(self, name: str, dt: float, substeps: int, steps: int, x0: np.ndarray,
                 step: Callable[[np.ndarray, int, int], np.ndarray], groups: dict[str, slice],
                 bounds: dict[str, np.ndarray], ref_factor: int):
        self.name, self.dt, self.substeps, self.steps, self.x0 = name, dt, substeps, steps, x0
        self.step, self.groups, self.bounds, self.ref_factor = step, groups, bounds, ref_factor

    def trajectory(self, substeps: int) -> np.ndarray:
        x = self.x0.copy()
        out = [x]
        for k in range(self.steps):
            x = self.step(x, k, substeps)
            out.append(x)
        return np.asarray(out)


def quad_attitude_controller(veh: Any, dt: float) -> Callable[[np.ndarray, int], np.ndarray]:
    """Rotor speeds [rad/s] for control period k from the state: a PD attitude loop (omega_n 10 rad/s, zeta
    0.7) tracking roll/pitch/yaw sinusoids of 0.3 rad at 1 / 0.7 / 0.5 Hz, altitude held at 1 m (run once per
    control period, like an agent)."""
    J = np.asarray(veh.inertia)
    wn, zeta = 10.0, 0.7

    def control(x: np.ndarray, k: int) -> np.ndarray:
        t = k * dt
        q_ref = euler_to_quat(0.3 * math.sin(2 * math.pi * 1.0 * t), 0.3 * math.sin(2 * math.pi * 0.7 * t + 1.0),
                              0.5 + 0.3 * math.sin(2 * math.pi * 0.5 * t))
        q_err = quat_multiply(q_ref * CONJ, x[6:10])
        e = 2.0 * np.sign(q_err[0]) * q_err[1:]
        om = x[10:13]
        tau = J @ (-wn * wn * e - 2 * zeta * wn * om) + np.cross(om, J @ om)
        R22 = 1.0 - 2.0 * (x[7] ** 2 + x[8] ** 2)
        T = veh.mass * (veh.gravity - 4.0 * (x[2] - 1.0) - 3.0 * x[5]) / max(R22, 0.5)
        return rotor_speeds_from_wrench(np.asarray(T), tau, veh)

    return control


def quad_case() -> Case:
    """Crazyflie at QuadHover-v0's (dt, substeps): 2 s of attitude manoeuvres in a 0.5 m/s wind, from the edge of
    the env's reset distribution (tilt 0.2 rad, 0.3 m/s, 1 rad/s)."""
    p = QuadTask(mode="hover").default_params()
    veh, dt = p.vehicle, float(p.dt)
    control = quad_attitude_controller(veh, dt)
    wind = np.array([0.5, 0.2, 0.0])
    x0 = np.concatenate([[0.0, 0.0, 1.0], [0.3, -0.2, 0.1], euler_to_quat(0.2, -0.15, 0.5), [1.0, -0.8, 0.5]])

    def step(x: np.ndarray, k: int, substeps: int) -> np.ndarray:
        return qd.quad_step(x, control(x, k), veh, dt, wind_world=wind, substeps=substeps)

    return Case("quad", dt, int(p.substeps), int(round(2.0 / dt)), x0, step, QUAD_GROUPS, quad_bounds(p), 16)


def auv_case() -> Case:
    """REMUS 100 at the AUV envs' (dt, substeps): 3 s turning and diving at 1.5 m/s in a 0.3 m/s current (rudder
    +-10 deg at 0.2 Hz, stern planes +-5 deg at 0.3 Hz, propeller at 1.1 x cruise rpm, held per period)."""
    p = AUVTask(mode="waypoint").default_params()
    veh, dt = p.vehicle, float(p.dt)
    v_c = np.array([0.2, 0.2, 0.05])
    x0 = np.concatenate([[0.0, 0.0, 5.0], euler_to_quat(0.05, 0.1, 0.3), [1.5, 0.05, 0.02], [0.05, 0.02, 0.05]])
    deg = math.radians(1.0)

    def step(x: np.ndarray, k: int, substeps: int) -> np.ndarray:
        t = k * dt
        u = np.array([10 * deg * math.sin(2 * math.pi * 0.2 * t), 5 * deg * math.cos(2 * math.pi * 0.3 * t),
                      1.1 * p.cruise_rpm])
        return av.auv_step(x, u, veh, dt, v_c, np.zeros(3), substeps=substeps)

    return Case("auv", dt, int(p.substeps), int(round(3.0 / dt)), x0, step, MARINE_GROUPS, auv_bounds(p), 16)


ROV_V_C = np.array([0.3, -0.1, 0.0])


def rov_case() -> Case:
    """BlueROV2 Heavy at ROVStationKeep-v0's (dt, substeps): 5 s of 8 thrusters at +-40 % of their limits
    (sinusoids 0.2-0.55 Hz, held per period) in a 0.3 m/s current: every axis moves and reverses."""
    p = ROVTask().default_params()
    veh, dt = p.vehicle, float(p.dt)
    x0 = np.concatenate([[0.0, 0.0, 2.0], euler_to_quat(0.05, -0.05, 1.0), [0.2, 0.1, 0.05], [0.1, -0.1, 0.2]])
    phase, freq = np.arange(8) * 0.8, 0.2 + 0.05 * np.arange(8)

    def step(x: np.ndarray, k: int, substeps: int) -> np.ndarray:
        f = rv.command_to_thrust(0.4 * np.sin(2 * math.pi * freq * k * dt + phase), veh)
        return rv.rov_step(x, f, veh, dt, ROV_V_C, np.zeros(3), substeps=substeps)

    return Case("rov", dt, int(p.substeps), int(round(5.0 / dt)), x0, step, MARINE_GROUPS, rov_bounds(p), 16)


ROV_SMOOTH_V_C = np.array([0.1, -0.05, 0.0])
ROV_SMOOTH_WRENCH = np.array([40.0, 30.0, 25.0, 2.0, 0.6, 3.0])  # N, N m (FRD)


def rov_smooth_case() -> Case:
    """BlueROV2 Heavy, 1 s under a wrench (40, 30, 25 N; 2, 0.6, 3 N m; +-20 % at 0.3 Hz, held per period) that
    keeps the sign of every relative velocity (checked by test_rov_smooth_manoeuvre_has_no_velocity_reversal)."""
    p = ROVTask().default_params()
    veh, dt = p.vehicle, float(p.dt)
    x0 = np.concatenate([[0.0, 0.0, 2.0], euler_to_quat(0.05, -0.05, 1.0), [0.3, 0.2, 0.15], [0.15, 0.1, 0.3]])

    def step(x: np.ndarray, k: int, substeps: int) -> np.ndarray:
        f = rv.allocate(ROV_SMOOTH_WRENCH * (1.0 + 0.2 * math.sin(2.0 * k * dt)), veh)
        return rv.rov_step(x, f, veh, dt, ROV_SMOOTH_V_C, np.zeros(3), substeps=substeps)

    return Case("rov (no velocity reversal)", dt, int(p.substeps), int(round(1.0 / dt)), x0, step, MARINE_GROUPS,
                rov_bounds(p), 32)


CASES = {"quad": quad_case, "auv": auv_case, "rov": rov_case, "rov_smooth": rov_smooth_case}


@functools.lru_cache(maxsize=None)
def physics_results(name: str) -> dict:
    case = CASES[name]()
    ref = case.trajectory(case.substeps * case.ref_factor)
    ns = sorted({*range(1, case.substeps + 1), *(case.substeps * f for f in FACTORS)})
    if name == "rov_smooth":
        ns = [case.substeps * f for f in FACTORS]
    res: dict = {"case": case, "ref": ref, "err": {}, "rms": {}}
    for n in ns:
        tr = case.trajectory(n)
        res["err"][n] = errors(tr, ref, case.groups)
        res["rms"][n] = rms(tr, ref)
    _print_table(f"{case.name} physics step (RK4), reference {case.substeps * case.ref_factor} substeps", case.dt,
                 case.substeps, case.steps, res["err"], case.bounds, res["rms"])
    return res


def _print_table(title: str, dt: float, substeps: int, steps: int, err: dict, bounds: dict, rms_err: dict) -> None:
    print(f"\n{title}: dt {dt} s, env substeps {substeps}, {steps * dt:g} s; max |error| per quantity (worst "
          "component), RMS state error (ratio to the previous row of the same family), worst error / bound")
    print("  bounds (1-sigma noise of one sample): " + ", ".join(f"{g} {np.min(b):.3g}" for g, b in bounds.items()))
    for n, e in err.items():
        r, g = worst_ratio(e, bounds)
        half = rms_err.get(n // 2) if n % 2 == 0 else None
        ratio = f" ({half / rms_err[n]:5.1f})" if half else " " * 8
        cols = ", ".join(f"{k} {np.max(v):.2e}" for k, v in e.items())
        print(f"  substeps {n:3d} (h {dt / n * 1e3:6.2f} ms): {cols}; RMS {rms_err[n]:.2e}{ratio} -> "
              f"{r:.2e} x bound ({g})")


@pytest.mark.parametrize("name", ["quad", "auv", "rov_smooth"])
def test_rk4_is_fourth_order(name):
    res = physics_results(name)
    case = res["case"]
    ns = [case.substeps * f for f in FACTORS]
    e = [res["rms"][n] for n in ns]
    scale = float(np.max(np.abs(res["ref"])))
    assert e[-1] > 100 * np.finfo(float).eps * scale, (name, e)  # above round-off: the ratios mean something
    for n, coarse, fine in zip(ns[1:], e[:-1], e[1:]):
        order = math.log2(coarse / fine)
        assert 3.5 <= order <= 4.5, (name, n, order, e)


def _nu_r(traj: np.ndarray, v_c: np.ndarray) -> np.ndarray:
    """Water-relative body velocities and rates (N, 6) of marine states."""
    return np.array([np.concatenate([x[7:10] - quat_to_rotmat(x[3:7]).T @ v_c, x[10:13]]) for x in traj])


def test_rov_smooth_manoeuvre_has_no_velocity_reversal():
    """Precondition of the ROV 4th-order check: no relative velocity component changes sign, on the grid of the
    reference's substeps (each period's state fed back one substep at a time)."""
    case = rov_smooth_case()
    n = case.substeps * case.ref_factor
    x, states = case.x0.copy(), [case.x0]
    for k in range(case.steps):
        sub = _SmoothSub(case, k, n)
        for _ in range(n):
            x = sub(x)
            states.append(x)
    nu_r = _nu_r(np.asarray(states), ROV_SMOOTH_V_C)
    assert np.all(np.sign(nu_r) == np.sign(nu_r[0])), np.min(np.abs(nu_r), axis=0)
    # ... while the general ROV manoeuvre reverses repeatedly (the case the smooth one stands in for)
    nu = _nu_r(physics_results("rov")["ref"], ROV_V_C)
    assert int(np.sum(np.diff(np.sign(nu), axis=0) != 0)) >= 6


class _SmoothSub:
    """One substep (dt / n) of the smooth ROV manoeuvre with the controls of period k: the same arithmetic as
    ``rov_step(..., dt, substeps=n)`` (h = dt / n)."""

    def __init__(self, case: Case, k: int, n: int):
        self.f = rv.allocate(ROV_SMOOTH_WRENCH * (1.0 + 0.2 * math.sin(2.0 * k * case.dt)), _ROV_VEHICLE)
        self.h = case.dt / n

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return rv.rov_step(x, self.f, _ROV_VEHICLE, self.h, ROV_SMOOTH_V_C, np.zeros(3))


_ROV_VEHICLE = ROVTask().default_params().vehicle


def test_rov_with_velocity_reversals_converges_at_least_third_order():
    res = physics_results("rov")
    case = res["case"]
    ns = [case.substeps * f for f in FACTORS]
    order = fitted_order(ns, [res["rms"][n] for n in ns])
    print(f"\nrov: fitted order over substeps {ns}: {order:.2f}")
    assert 2.5 <= order <= 4.5, order


@pytest.mark.parametrize("name", ["quad", "auv", "rov"])
def test_env_substeps_meet_sensor_noise_bound(name):
    res = physics_results(name)
    case, err = res["case"], res["err"]
    ratio, g = worst_ratio(err[case.substeps], case.bounds)
    ok = [n for n in err if worst_ratio(err[n], case.bounds)[0] < 1.0]
    print(f"\n{name}: env substeps {case.substeps}: RK4 error {ratio:.2e} x the sensor noise ({g}); smallest substep "
          f"count below the bound: {min(ok) if ok else 'none measured'}")
    assert ratio < 1.0, (name, g, ratio)
    ratios = [worst_ratio(err[n], case.bounds)[0] for n in sorted(err)]
    assert all(b <= a * 1.05 for a, b in zip(ratios, ratios[1:])), ratios  # more substeps never worse


# --------------------------------------------------------------------------------------------------
# the env tasks as they run: actuator lag per substep + RK4 (sensor noise off)
# --------------------------------------------------------------------------------------------------


def task_trajectory(task: Any, actions: Callable[[Any, int], np.ndarray], steps: int, seed: int = 3) -> np.ndarray:
    """Truth states of ``task.step`` (numpy) over ``steps`` periods with seeded reset/step samples (the same
    for every substep count: sizes do not depend on it); ``actions(state, k)`` gives the normalised action."""
    p = task.default_params()
    rng = np.random.default_rng(seed)
    rn, ru = task.reset_noise(p)
    s, _ = task.reset(p, rng.standard_normal(rn), rng.uniform(size=ru))
    sn, su = task.step_noise(p)
    xs = [np.asarray(s.x)]
    for k in range(steps):
        s = task.step(s, actions(s, k), p, rng.standard_normal(sn), rng.uniform(size=su)).state
        xs.append(np.asarray(s.x))
    return np.asarray(xs)


def _quad_task(n: int, sampling: str = "stages") -> Any:
    return QuadTask(mode="hover", substeps=n, sensor_noise=False, actuator_sampling=sampling)


def _quad_actions() -> Callable[[Any, int], np.ndarray]:
    veh = _quad_task(2).default_params().vehicle
    control = quad_attitude_controller(veh, 0.01)
    return lambda s, k: np.clip(2.0 * (control(np.asarray(s.x), k) / veh.w_max) ** 2 - 1.0, -1.0, 1.0)


def _auv_actions() -> Callable[[Any, int], np.ndarray]:
    return lambda s, k: np.array([0.5 * math.sin(2 * math.pi * 0.02 * k), 0.25 * math.cos(2 * math.pi * 0.03 * k),
                                  0.2])


def _rov_actions() -> Callable[[Any, int], np.ndarray]:
    phase, freq = np.arange(8) * 0.8, 0.2 + 0.05 * np.arange(8)
    return lambda s, k: 0.4 * np.sin(2 * math.pi * freq * k * 0.1 + phase)


TASKS = {  # name -> (task for n substeps, actions, control periods, groups, bounds)
    "quad": (_quad_task, _quad_actions, 100, QUAD_GROUPS, quad_bounds),
    "auv": (lambda n, sampling="stages": AUVTask(mode="waypoint", substeps=n, sensor_noise=False,
                                                 actuator_sampling=sampling), _auv_actions, 20, MARINE_GROUPS,
            auv_bounds),
    "rov": (lambda n, sampling="stages": ROVTask(substeps=n, sensor_noise=False, actuator_sampling=sampling),
            _rov_actions, 30, MARINE_GROUPS, rov_bounds),
}
TASK_REF_FACTOR = 32


@pytest.mark.parametrize("name", list(TASKS))
def test_env_step_converges(name):
    make, actions, steps, groups, bounds_of = TASKS[name]
    p = make(1).default_params()
    dt, bounds, S = float(p.dt), bounds_of(p), _env_substeps(name)
    act = actions()
    ref = task_trajectory(make(S * TASK_REF_FACTOR), act, steps)
    ns = [S * f for f in FACTORS]
    err, rms_err = {}, {}
    for n in ns:
        tr = task_trajectory(make(n), act, steps)
        err[n], rms_err[n] = errors(tr, ref, groups), rms(tr, ref)
    _print_table(f"{name} env task.step (actuator lag at the RK4 stage times + RK4), reference "
                 f"{S * TASK_REF_FACTOR} substeps", dt, S, steps, err, bounds, rms_err)
    ratio, g = worst_ratio(err[S], bounds)
    order = fitted_order(ns, [rms_err[n] for n in ns])
    # (d) the end-of-substep hold (the scheme before) at the default substeps and twice them
    held = {n: task_trajectory(make(n, "end"), act, steps) for n in (S, 2 * S)}
    held_rms = {n: rms(tr, ref) for n, tr in held.items()}
    held_ratio, held_g = worst_ratio(errors(held[S], ref, groups), bounds)
    held_order = math.log2(held_rms[S] / held_rms[2 * S])
    print(f"  {name}: env setting {ratio:.2e} x the sensor noise ({g}); fitted order {order:.2f}. "
          f"End-of-substep hold: {held_ratio:.2e} x ({held_g}), order {held_order:.2f}")
    assert all(b < a for a, b in zip([rms_err[n] for n in ns], [rms_err[n] for n in ns][1:]))
    assert ratio < 1.0, (ratio, g)
    assert order >= (1.8 if name == "rov" else 3.5), order
    assert 0.5 <= held_order <= 1.5, held_order
    assert rms_err[S] < held_rms[S], (rms_err[S], held_rms[S])


def _env_substeps(name: str) -> int:
    """The substeps of the registered env (the tasks' default)."""
    task = {"quad": QuadTask(mode="hover"), "auv": AUVTask(mode="waypoint"), "rov": ROVTask()}[name]
    return int(task.default_params().substeps)

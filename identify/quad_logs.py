"""Multirotor logs -> :class:`~sixdof.identify.model_data.ModelData` of the quad model: Crazyflie motor
logs (CrazyPAD layout or synthetic) and PX4 ULogs."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from sixdof.dynamics import quadcopter as qd
from sixdof.identify.model_data import ModelData, UnusableDataError, guard_mask, runs
from sixdof.identify.quad_model import CF_V_REF, QuadModel

__all__ = ["crazyflie_data", "px4_model", "px4_data", "px4_health", "QUAD_STATE_COLUMNS", "quad_state_data", "quad_log",
           "quad_log_data"]


def crazyflie_data(
    log: Any,
    *,
    params: qd.QuadParams | None = None,
    fc: Any = (4.0, 2.0, 2.0, 2.0),
    rate: float = 100.0,
    h_min: float = 0.05,
    idle: float = 0.1,
    trim: float = 0.3,
    min_duration: float = 1.0,
    guard: float = 0.25,
    max_jump_m: float = 1.0,
    max_dv: float = 2.0,
    jump_margin: float = 0.5,
) -> ModelData:
    """:class:`ModelData` of :class:`QuadModel` from a Crazyflie motor log (CrazyPAD layout) or a synthetic one.

    Inputs: ``cmd`` (N, 4) PWM (``pwm.mN_pwm``, else ``motor.mN``), ``vbat`` [V], ``vz`` [m/s, up], ``h`` height
    above the ground the run took off from [m]. Airborne segments: every motor above ``idle`` x 65535 and
    h > ``h_min``, ``trim`` s cut from each end, at least ``min_duration`` s. Measured channels (raw; the fit
    low-pass filters them at ``fc`` Hz, per channel: 4 Hz for the thrust, 2 Hz for the commanded pattern,
    below which the attitude loop's dynamic torques J omega_dot stay under ~0.1 mm of thrust-centre shift for
    the degree-level attitude motion of these flights, so the unlogged pitch rate does not matter, and above
    the 0.63 Hz of a 63 cm pendulum): f_thrust = |dv/dt + g e_z| and the commanded
    thrust centre / yaw arm of :meth:`QuadModel.measured_channels`. State-estimate jumps (height change >
    ``max_jump_m`` [m] or velocity change > ``max_dv`` [m/s] between two samples at ``rate``: 20 m/s, 50 m/s^2
    for a Crazyflie) are cut with ``jump_margin`` s either side (``meta["estimator_health"]``). Raises :class:`UnusableDataError` (one-line reason) when the log lacks what the
    model needs (e.g. controller-type records misfiled as a motor log) or has no airborne segment.
    """
    from sixdof.identify.prepare import find_intervals, prepare

    p = params if params is not None else qd.crazyflie()
    src = getattr(log, "source", None)
    names = set(log.names())
    cmd_names = [f"pwm.m{i}_pwm" for i in range(1, 5)]
    cmd_kind = "pwm"
    if not all(n in names for n in cmd_names):
        cmd_names = [f"motor.m{i}" for i in range(1, 5)]
        cmd_kind = "motor"
    need = cmd_names + ["stateEstimate.z", "stateEstimate.vx", "stateEstimate.vy", "stateEstimate.vz"]
    miss = [n for n in need if n not in names]
    if miss:
        kind = log.metadata.get("kind")
        what = f"its records are {kind}-type" if kind and kind != "motor" else "it is not a motor log"
        raise UnusableDataError(src, f"unusable for the motor model: {what}; missing {', '.join(miss)}")
    opt = [n for n in ("pm.vbat", "stateEstimate.roll", "stateEstimate.yaw") if n in names]
    if "pm.vbat" not in names and "pm.vbatMV" in names:
        opt.append("pm.vbatMV")
    chans = need + opt
    ds = prepare(log, chans, rate=rate, methods={n: ("zoh" if n in cmd_names else "linear") for n in chans},
                 min_duration=0.0)
    t = ds.t
    dt = 1.0 / rate
    cmd = np.stack([ds[n] for n in cmd_names], axis=1)
    z = ds["stateEstimate.z"]
    on = np.all(cmd > idle * 65535.0, axis=1) & ds.valid
    h = np.full(t.shape, -1.0)
    for a, b in runs(on):
        j0 = max(a - 3, 0)
        zg = float(np.median(z[j0:a + 1]))
        h[a:b] = z[a:b] - zg
    air = on & (h > h_min)
    # state-estimate jumps (Kalman resets, lost flow / lighthouse deck): cut +- jump_margin s around them
    P = np.stack([ds[f"stateEstimate.{c}"] for c in ("vx", "vy", "vz")], axis=1)
    dv = np.concatenate([[0.0], np.linalg.norm(np.diff(P, axis=0), axis=1)])
    dz = np.concatenate([[0.0], np.abs(np.diff(z))])
    jumps = np.flatnonzero((dz > max_jump_m) | (dv > max_dv) | ~np.isfinite(dz) | ~np.isfinite(dv))
    est_bad = np.zeros(t.shape, dtype=bool)
    k_m = int(round(jump_margin * rate))
    for j in jumps.tolist():
        est_bad[max(j - k_m, 0):j + k_m + 1] = True
    n_cut = int((air & est_bad).sum())
    air = air & ~est_bad
    kept, dropped = find_intervals(t, air, min_duration=min_duration, trim=trim)
    if not kept:
        raise UnusableDataError(src, f"no airborne segment (all motors > {idle:g} of full scale and height > "
                                     f"{h_min:g} m for >= {min_duration:g} s)")
    g = float(p.gravity)
    has_yaw = "stateEstimate.yaw" in ds
    in_keys = ("cmd", "vbat", "vz", "h") + (("v_body",) if has_yaw else ())
    parts_y: list[np.ndarray] = []
    parts_in: dict[str, list[np.ndarray]] = {k: [] for k in in_keys}
    segs: list[tuple[int, int]] = []
    srcs: list[dict[str, Any]] = []
    ts: list[np.ndarray] = []
    regs: dict[str, list] = {}
    off = 0
    has_v = "pm.vbat" in ds or "pm.vbatMV" in ds
    for t_a, t_b in kept:  # [s]
        i0 = int(np.searchsorted(t, t_a - 1e-9))
        i1 = int(np.searchsorted(t, t_b + 1e-9))
        sl = slice(i0, i1)
        v = np.stack([ds["stateEstimate.vx"][sl], ds["stateEstimate.vy"][sl], ds["stateEstimate.vz"][sl]], axis=1)
        acc = np.gradient(v, dt, axis=0)
        f = np.sqrt(acc[:, 0] ** 2 + acc[:, 1] ** 2 + (acc[:, 2] + g) ** 2)
        pat = QuadModel(p).measured_channels(cmd[sl])
        parts_y.append(np.concatenate([f[:, None], pat], axis=1))
        parts_in["cmd"].append(cmd[sl])
        if "pm.vbat" in ds:
            parts_in["vbat"].append(ds["pm.vbat"][sl])
        elif "pm.vbatMV" in ds:
            parts_in["vbat"].append(ds["pm.vbatMV"][sl] / 1000.0)
        else:
            parts_in["vbat"].append(np.full(i1 - i0, CF_V_REF))
        parts_in["vz"].append(v[:, 2])
        parts_in["h"].append(h[sl])
        if has_yaw:  # world ENU -> body FLU horizontal velocity (tilt of a few degrees neglected)
            psi = np.deg2rad(ds["stateEstimate.yaw"][sl])
            c_, s_ = np.cos(psi), np.sin(psi)
            parts_in["v_body"].append(np.stack([c_ * v[:, 0] + s_ * v[:, 1], -s_ * v[:, 0] + c_ * v[:, 1]], axis=1))
        for j in range(4):
            regs.setdefault(f"cmd_m{j + 1}", []).append(cmd[sl, j])
        regs.setdefault("vbat", []).append(parts_in["vbat"][-1])
        regs.setdefault("vx", []).append(v[:, 0])
        regs.setdefault("vy", []).append(v[:, 1])
        regs.setdefault("vz", []).append(v[:, 2])
        regs.setdefault("height", []).append(h[sl])
        n = i1 - i0
        segs.append((off, off + n))
        off += n
        ts.append(t[sl])
        srcs.append({"file": src, "t0": float(t[i0]), "t1": float(t[i1 - 1]), "duration_s": float(n * dt)})
    meta = {"model": "crazyflie", "command_signal": cmd_kind, "warnings": list(getattr(log, "warnings", [])),
            "drone": log.metadata.get("drone"), "condition": log.metadata.get("condition"), "has_vbat": has_v,
            "segments_dropped": dropped, "rate_hz": rate, "source": src,
            "has_h": True, "has_vz": True}
    if not has_yaw:
        meta["warnings"].append("stateEstimate.yaw not logged: rotor_drag_moment is not a candidate")
    if not has_v:
        meta["warnings"].append("battery voltage not logged: battery_thrust is not a candidate")
    if cmd_kind == "motor":
        meta["warnings"].append("pwm.mN_pwm not logged: using motor.mN (after any firmware battery compensation)")
    units = QuadModel(p).units
    meta["guard_s"] = guard
    meta["estimator_health"] = {"cut_s": n_cut / rate, "jumps": int(jumps.size)}
    if n_cut:
        meta["warnings"].append(f"state estimate jumps (height > {max_jump_m:g} m or velocity > {max_dv:g} m/s in "
                                f"one sample) at {jumps.size} sample(s): {n_cut / rate:.1f} s of airborne data cut")
    return ModelData(np.concatenate(parts_y), {k: np.concatenate(v) for k, v in parts_in.items()}, segs, rate, fc,
                     QuadModel(p).channels, units, np.concatenate(ts),
                     {k: np.concatenate(v) for k, v in regs.items()}, srcs, meta=meta,
                     use=guard_mask(off, segs, int(round(guard * rate))))



def px4_model(log: Any) -> QuadModel:
    """:class:`QuadModel` of a PX4 multirotor from its ULog parameters: rotor geometry CA_ROTORi_PX/PY [m,
    FRD], yaw moment coefficients CA_ROTORi_KM (PX4's sign convention), nominal hover thrust MPC_THR_HOVER,
    thrust-linear ``actuator_motors`` (PX4 >= 1.13 maps thrust to the output with THR_MDL_FAC after the
    allocation). Motor numbers 1..n are CA_ROTOR0..n-1 (PX4's motor 1..n)."""
    prm = log.metadata.get("parameters", {}) or {}
    src = getattr(log, "source", None)
    n = int(prm.get("CA_ROTOR_COUNT", 0) or 0)
    if n < 3:
        raise UnusableDataError(src, f"CA_ROTOR_COUNT = {n}: not a multirotor with control-allocation geometry")
    try:
        xy = np.array([[float(prm[f"CA_ROTOR{i}_PX"]), float(prm[f"CA_ROTOR{i}_PY"])] for i in range(n)])
        km = np.array([float(prm[f"CA_ROTOR{i}_KM"]) for i in range(n)])
    except KeyError as exc:
        raise UnusableDataError(src, f"rotor geometry parameter {exc.args[0]} missing") from None
    hover = float(prm.get("MPC_THR_HOVER", 0.5) or 0.5)
    if n != 4:
        raise UnusableDataError(src, f"CA_ROTOR_COUNT = {n}: the multirotor dynamics model has four rotors")
    p = qd.iris()
    name = f"px4-{log.metadata.get('sys_autostart', 'quad')}"
    m = QuadModel(p, thrust_map="normalized", rotor_xy=xy, spin_km=km, body_frame="FRD", hover_thrust=hover,
                  rotor_radius=0.12, name=name)
    # the nominal hover thrust of a PX4 airframe is a tuning value: allow a wide mass / thrust ratio
    i = m.index(["mass_change"])[0]
    s = m.specs[i]
    m.specs[i] = dataclasses.replace(s, lower=-0.9, upper=3.0, description="mass change as a fraction of the mass "
                                     "implied by MPC_THR_HOVER (equivalently a thrust-scale error)")
    return m


def px4_health(log: Any, t: np.ndarray, *, max_jump_m: float = 5.0, max_speed: float = 20.0,
               margin: float = 1.0) -> tuple[np.ndarray, list[str]]:
    """Estimator (EKF2) health on the grid ``t`` [s]: (bad (N,) bool, reasons [str]).

    Bad near (+- ``margin`` s of) a native ``vehicle_local_position`` sample where: the position moved more
    than ``max_jump_m`` [m] since the previous sample (a jump: 5 m in one 10 Hz sample is 50 m/s, far beyond
    these multirotors), the velocity magnitude exceeds ``max_speed`` [m/s] (implausible for them), the
    estimator says its position is invalid (``xy_valid`` / ``z_valid`` = 0), or a position reset happened
    (``xy_reset_counter`` / ``z_reset_counter`` changed); and where ``estimator_status.filter_fault_flags``
    is nonzero or ``estimator_status.innovation_check_flags`` has a velocity / position / height bit (0-3)
    set (when those topics are logged)."""
    t = np.asarray(t, dtype=float)
    bad = np.zeros(t.shape, dtype=bool)
    reasons: list[str] = []
    names = set(log.names())

    def mark(tb: np.ndarray, what: str) -> None:
        if tb.size == 0:
            return
        lo = np.searchsorted(t, tb - margin)
        hi = np.searchsorted(t, tb + margin, side="right")
        d = np.zeros(t.size + 1, dtype=int)
        np.add.at(d, lo, 1)
        np.add.at(d, hi, -1)
        bad[np.cumsum(d)[:-1] > 0] = True
        reasons.append(f"{what} ({tb.size} sample(s) from t = {tb[0]:.1f} s)")

    lp = "vehicle_local_position."
    pos = [lp + c for c in ("x", "y", "z")]
    if all(c in names for c in pos):
        ts = log[pos[0]].t
        P = np.stack([np.interp(ts, log[c].t, log[c].values) for c in pos], axis=1)
        jump = np.concatenate([[0.0], np.linalg.norm(np.diff(P, axis=0), axis=1)])
        mark(ts[jump > max_jump_m], f"EKF2 local position jumps > {max_jump_m:g} m per sample (largest "
                                    f"{float(jump.max()):.1f} m)")
        nonfin = ~np.all(np.isfinite(P), axis=1)
        mark(ts[nonfin], "EKF2 local position not finite")
    vel = [lp + c for c in ("vx", "vy", "vz")]
    if all(c in names for c in vel):
        ts = log[vel[0]].t
        V = np.stack([np.interp(ts, log[c].t, log[c].values) for c in vel], axis=1)
        sp = np.linalg.norm(V, axis=1)
        mark(ts[sp > max_speed], f"EKF2 speed > {max_speed:g} m/s (largest {float(np.nanmax(sp)):.1f} m/s)")
    for c, what in ((lp + "xy_valid", "EKF2 horizontal position invalid (xy_valid = 0)"),
                    (lp + "z_valid", "EKF2 height invalid (z_valid = 0)")):
        if c in names:
            sg = log[c]
            mark(sg.t[np.asarray(sg.values, float) < 0.5], what)
    for c, what in ((lp + "xy_reset_counter", "EKF2 horizontal position reset"),
                    (lp + "z_reset_counter", "EKF2 height reset")):
        if c in names:
            sg = log[c]
            v = np.asarray(sg.values, float)
            mark(sg.t[1:][np.diff(v) != 0], what)
    es = "estimator_status."
    if es + "filter_fault_flags" in names:
        sg = log[es + "filter_fault_flags"]
        mark(sg.t[np.asarray(sg.values, float) != 0], "EKF2 filter fault flags set (estimator_status)")
    if es + "innovation_check_flags" in names:
        sg = log[es + "innovation_check_flags"]
        v = np.nan_to_num(np.asarray(sg.values, float)).astype(np.int64)
        mark(sg.t[(v & 0xF) != 0], "EKF2 velocity / position / height innovation checks failed (estimator_status)")
    return bad, reasons


def px4_data(log: Any, *, model: QuadModel | None = None, fc: Any = (2.0, 1.0, 1.0, 1.0), rate: float = 10.0,
             h_min: float = 0.3, trim: float = 1.0, min_duration: float = 3.0, guard: float = 0.5,
             max_bad_fraction: float = 0.5) -> ModelData:
    """:class:`ModelData` of :class:`QuadModel` (normalized thrust map, FRD) from a PX4 ULog FlightLog.

    Grid: ``rate`` Hz (the ``actuator_motors`` rate). ``cmd``: actuator_motors.control[i] (zero-order hold);
    measured f_thrust: |specific force| from ``sensor_combined`` (200 Hz accelerometer vector averaged over
    each grid interval, then its magnitude; rotation invariant); ``vz``: up velocity (-vehicle_local_position.vz); ``h``: height above the take-off
    point; ``vbat``: battery_status.voltage_v (absent when the log says it was not measured). Airborne:
    armed, not landed, all motors > 0.05, height > ``h_min``. Estimator health (:func:`px4_health`: position
    jumps, implausible speeds, invalid / reset / fault flags): the bad stretches are cut from the airborne
    segments (``meta["estimator_health"]``, a warning); the log is unusable (:class:`UnusableDataError`, a
    one-line reason naming EKF2) when more than ``max_bad_fraction`` of the airborne time is bad or nothing
    airborne is left.
    """
    from sixdof.identify.prepare import find_intervals, resample

    src = getattr(log, "source", None)
    mdl = model or px4_model(log)
    n = mdl.n_rotors
    names = set(log.names())
    cmd_names = [f"actuator_motors.control[{i}]" for i in range(n)]
    need = cmd_names + ["vehicle_local_position.z", "vehicle_local_position.vz", "vehicle_status.armed"]
    acc_names = [f"sensor_combined.accelerometer_m_s2[{i}]" for i in range(3)]
    miss = [c for c in need + acc_names if c not in names]
    if miss:
        raise UnusableDataError(src, f"unusable for the multirotor model: missing {', '.join(miss)}")
    has_v = "battery_status.voltage_v" in names
    chans = need + (["battery_status.voltage_v"] if has_v else [])
    opt = [c for c in ("vehicle_land_detected.landed",) if c in names]
    meth = {c: "zoh" for c in cmd_names + ["vehicle_status.armed"] + opt}
    vb_names = ["vehicle_local_position.vx", "vehicle_local_position.vy"] + [f"vehicle_attitude.q[{i}]" for i in range(4)]
    has_vb = all(c in names for c in vb_names)
    if has_vb:
        chans = chans + vb_names
    ds = resample(log, chans + opt, rate=rate, methods={c: meth.get(c, "linear") for c in chans + opt})
    t = ds.t
    acc = np.stack([log[c].values for c in acc_names], axis=1)
    ta = log[acc_names[0]].t
    # average the 200 Hz specific-force vector over each grid interval (anti-alias, and vibration averages out
    # before the magnitude is taken), by cumulative sums
    cs = np.concatenate([np.zeros((1, 3)), np.cumsum(acc, axis=0)])
    lo = np.searchsorted(ta, t - 0.5 / rate)
    hi = np.searchsorted(ta, t + 0.5 / rate)
    cnt = np.maximum(hi - lo, 1)
    f_meas = np.linalg.norm((cs[hi] - cs[lo]) / cnt[:, None], axis=1)
    cmd = np.stack([ds[c] for c in cmd_names], axis=1)
    z_up = -ds["vehicle_local_position.z"]
    armed = ds["vehicle_status.armed"] > 0.5
    landed = ds["vehicle_land_detected.landed"] > 0.5 if opt else np.zeros(t.shape, bool)
    on = armed & np.all(cmd > 0.05, axis=1) & (hi - lo > 0) & ds.valid
    h = np.full(t.shape, -1.0)
    for a, b in runs(armed):
        j0 = a
        zg = float(np.median(z_up[j0:min(j0 + max(int(rate), 3), b)]))
        h[a:b] = z_up[a:b] - zg
    air = on & ~landed & (h > h_min)
    bad, health = px4_health(log, t)
    n_air = int(air.sum())
    n_bad = int((air & bad).sum())
    if n_bad and (n_bad > max_bad_fraction * n_air or not find_intervals(t, air & ~bad, min_duration=min_duration,
                                                                        trim=trim)[0]):
        raise UnusableDataError(src, f"estimator EKF2 unhealthy in {100 * n_bad / max(n_air, 1):.0f} % of the "
                                     "airborne time: " + "; ".join(health))
    air = air & ~bad
    kept, dropped = find_intervals(t, air, min_duration=min_duration, trim=trim)
    if not kept:
        raise UnusableDataError(src, f"no airborne segment (armed, not landed, motors > 0.05, height > {h_min:g} m, "
                                     f">= {min_duration:g} s)")
    ys: list[np.ndarray] = []
    ins: dict[str, list[np.ndarray]] = {k: [] for k in ("cmd", "vbat", "vz", "h") + (("v_body",) if has_vb else ())}
    segs: list[tuple[int, int]] = []
    srcs: list[dict[str, Any]] = []
    ts: list[np.ndarray] = []
    regs: dict[str, list] = {}
    off = 0
    for t_a, t_b in kept:  # [s]
        i0 = int(np.searchsorted(t, t_a - 1e-9))
        i1 = int(np.searchsorted(t, t_b + 1e-9))
        sl = slice(i0, i1)
        ys.append(np.concatenate([f_meas[sl, None], mdl.measured_channels(cmd[sl])], axis=1))
        ins["cmd"].append(cmd[sl])
        ins["vbat"].append(ds["battery_status.voltage_v"][sl] if has_v else np.full(i1 - i0, 1.0))
        ins["vz"].append(-ds["vehicle_local_position.vz"][sl])
        ins["h"].append(h[sl])
        if has_vb:  # NED -> body FRD horizontal velocity through the yaw of vehicle_attitude.q (w, x, y, z)
            qw, qx, qy, qz = (ds[f"vehicle_attitude.q[{i}]"][sl] for i in range(4))
            psi = np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
            vn, ve = ds["vehicle_local_position.vx"][sl], ds["vehicle_local_position.vy"][sl]
            c_, s_ = np.cos(psi), np.sin(psi)
            ins["v_body"].append(np.stack([c_ * vn + s_ * ve, -s_ * vn + c_ * ve], axis=1))
        for j in range(n):
            regs.setdefault(f"cmd_m{j + 1}", []).append(cmd[sl, j])
        if has_v:
            regs.setdefault("vbat", []).append(ins["vbat"][-1])
        regs.setdefault("vz", []).append(ins["vz"][-1])
        regs.setdefault("height", []).append(h[sl])
        k = i1 - i0
        segs.append((off, off + k))
        off += k
        ts.append(t[sl])
        srcs.append({"file": src, "t0": float(t[i0]), "t1": float(t[i1 - 1]), "duration_s": float(k / rate)})
    warns = list(getattr(log, "warnings", []))
    if not has_v:
        warns.append("battery voltage not measured: battery_thrust is not a candidate")
    if not has_vb:
        warns.append("horizontal velocity / attitude not logged: rotor_drag_moment is not a candidate")
    if n_bad:
        warns.append(f"estimator EKF2: {n_bad / rate:.1f} s of airborne data cut: " + "; ".join(health))
    meta = {"model": "px4", "warnings": warns, "estimator_health": {"cut_s": n_bad / rate, "reasons": health}, "has_vbat": has_v, "segments_dropped": dropped, "rate_hz": rate,
            "source": src, "hover_thrust": mdl.hover_thrust, "sys_autostart": log.metadata.get("sys_autostart"),
            "command_signal": "actuator_motors.control"}
    return ModelData(np.concatenate(ys), {k: np.concatenate(v) for k, v in ins.items()}, segs, rate, fc,
                     mdl.channels, dict(mdl.units), np.concatenate(ts), {k: np.concatenate(v) for k, v in regs.items()},
                     srcs, meta=meta, use=guard_mask(off, segs, int(round(guard * rate))))



# ------------------------------------------------------------------------------------ full-state quad logs
#: columns of a full-state quad log in the project schema (:mod:`sixdof.identify.csvlog`): 13-state (ENU
#: position and velocity, scalar-first body->world quaternion, FLU body rates), rotor speeds, battery voltage
QUAD_STATE_COLUMNS: tuple[tuple[str, str], ...] = (
    ("x", "m"), ("y", "m"), ("z", "m"), ("qw", "1"), ("qx", "1"), ("qy", "1"), ("qz", "1"),
    ("vx", "m/s"), ("vy", "m/s"), ("vz", "m/s"), ("p", "rad/s"), ("q", "rad/s"), ("r", "rad/s"),
    ("w1", "rad/s"), ("w2", "rad/s"), ("w3", "rad/s"), ("w4", "rad/s"), ("vbat", "V"))

_STATE_ORDER = ("x", "y", "z", "vx", "vy", "vz", "qw", "qx", "qy", "qz", "p", "q", "r")  # sixdof 13-state


def quad_state_data(X: np.ndarray, W: np.ndarray, dt: float, vbat: np.ndarray | None = None, *,
                    fc: float = 5.0, source: str | None = None, guard: float = 0.1,
                    params: qd.QuadParams | None = None) -> ModelData:
    """:class:`ModelData` of :class:`~sixdof.identify.quad_state_model.QuadStateModel` from 13-states ``X``
    (N, 13; [p, v, q, omega], ENU/FLU), rotor speeds ``W`` (N, 4) [rad/s] and battery voltage ``vbat`` (N,) [V]
    (None: the model's v_ref) at step ``dt`` [s]: channels v_dot, omega_dot by central differences, filtered at
    ``fc`` [Hz]."""
    from sixdof.identify.quad_state_model import QuadStateModel

    X = np.asarray(X, dtype=float)
    W = np.asarray(W, dtype=float)
    n = X.shape[0]
    if X.ndim != 2 or X.shape[1] != 13 or W.shape != (n, 4):
        raise ValueError(f"X must be (N, 13) and W (N, 4), got {X.shape} and {W.shape}")
    y = np.concatenate([np.gradient(X[:, 3:6], dt, axis=0), np.gradient(X[:, 10:13], dt, axis=0)], axis=1)
    t = np.arange(n) * dt
    inputs = {"x": X, "w": W}
    if vbat is not None:
        inputs["vbat"] = np.asarray(vbat, dtype=float)
    regs = {f"w{i + 1}": W[:, i] for i in range(4)}
    for j, nm in enumerate(("vx", "vy", "vz")):
        regs[nm] = X[:, 3 + j]
    regs["height"] = X[:, 2]
    m = QuadStateModel
    return ModelData(y, inputs, [(0, n)], 1.0 / dt, fc, m.channels, dict(m.units), t, regs,
                     [{"file": source, "t0": 0.0, "t1": float(t[-1]), "duration_s": float(n * dt)}],
                     meta={"model": "quad", "source": source, "warnings": [], "has_vbat": vbat is not None},
                     use=guard_mask(n, [(0, n)], int(round(guard / dt))))


def quad_log(X: np.ndarray, W: np.ndarray, dt: float, vbat: np.ndarray | None = None, *,
             source: str | None = None, t0: float = 0.0) -> Any:
    """A :class:`~sixdof.identify.logs.FlightLog` of 13-states ``X`` (N, 13; sixdof order [p, v, q, omega]),
    rotor speeds ``W`` (N, 4) [rad/s] and battery voltage ``vbat`` (N,) [V] (None: column left out) in the
    :data:`QUAD_STATE_COLUMNS` schema (write with :func:`sixdof.identify.csvlog.write_csv_log`, read back
    with :func:`quad_log_data`)."""
    from sixdof.identify.logs import FlightLog, Signal

    X = np.asarray(X, dtype=float)
    W = np.asarray(W, dtype=float)
    if X.ndim != 2 or X.shape[1] != 13 or W.shape != (X.shape[0], 4):
        raise ValueError(f"X must be (N, 13) and W (N, 4), got {X.shape} and {W.shape}")
    t = t0 + np.arange(X.shape[0]) * float(dt)
    units = dict(QUAD_STATE_COLUMNS)
    log = FlightLog(source=source or "quad:arrays", vehicle="quad")
    for j, name in enumerate(_STATE_ORDER):
        log.add(Signal(name, t, X[:, j], units[name]))
    for i in range(4):
        log.add(Signal(f"w{i + 1}", t, W[:, i], "rad/s"))
    if vbat is not None:
        log.add(Signal("vbat", t, np.asarray(vbat, dtype=float), "V"))
    log.metadata.update({"kind": "quad_state", "vehicle": "quad"})
    return log


def quad_log_data(log: Any, *, rate: float | None = None, fc: float = 5.0, guard: float = 0.1) -> ModelData:
    """:class:`ModelData` of the full-state quad model from a :func:`quad_log` schema log (e.g. a CSV in the
    project schema): states resampled linearly, rotor speeds and voltage held, units converted to SI. Raises
    :class:`UnusableDataError` naming every missing column, or on gaps / fewer than 50 samples."""
    from sixdof.identify.logs import MissingSignalsError
    from sixdof.identify.prepare import prepare

    src = getattr(log, "source", None)
    names = [n for n, _ in QUAD_STATE_COLUMNS if n != "vbat"]
    has_v = "vbat" in set(log.names())
    if has_v:
        names.append("vbat")
    held = {"w1", "w2", "w3", "w4", "vbat"}
    try:
        ds = prepare(log, names, rate=rate, methods={n: ("zoh" if n in held else "linear") for n in names},
                     to_units={n: u for n, u in QUAD_STATE_COLUMNS if n in names}, min_duration=0.0)
    except MissingSignalsError as exc:
        raise UnusableDataError(src, f"unusable for the full-state quad model: missing {', '.join(exc.missing)}") from None
    if ds.t.shape[0] < 50:
        raise UnusableDataError(src, f"only {ds.t.shape[0]} samples (need >= 50)")
    if not np.all(ds.valid):
        raise UnusableDataError(src, f"{int(np.sum(~ds.valid))} grid samples fall in gaps of the state signals")
    X = np.stack([ds[n] for n in _STATE_ORDER], axis=1)
    qn = np.linalg.norm(X[:, 6:10], axis=1)
    if np.any(qn < 0.5) or not np.all(np.isfinite(X)):
        raise UnusableDataError(src, "attitude quaternion (qw, qx, qy, qz) is not a unit quaternion")
    X[:, 6:10] /= qn[:, None]
    W = np.stack([ds[f"w{i}"] for i in range(1, 5)], axis=1)
    dt = float(ds.t[1] - ds.t[0])
    md = quad_state_data(X, W, dt, ds["vbat"] if has_v else None, fc=fc, source=src, guard=guard)
    md.meta["prepare"] = ds.report
    md.meta["warnings"] = list(getattr(log, "warnings", [])) + ([] if has_v else ["no vbat column: battery_thrust is not a candidate"])
    return md

"""Real-data figures of the calibration loop, through the CLI a user runs: ``python -m sixdof.benchmarks.identify_real``.

Runs ``python -m sixdof.identify`` (in-process ``main``) on the shared real logs (``../shared/data``):

* CrazyPAD E9 and E8: calibrate on the drone's normal flights (each flight's mass fitted per flight as a
  nuisance), diagnose every usable defect log of the drone one by one and, with ``--pool``, the logs of each
  condition together (E8's calibration fails the goodness-of-fit gate, so it runs with ``--force`` and the
  row says so);
* PX4 ``gps_interference.ulg`` as its own baseline.

Prints one table: per run the effects added with their values and their confidence against the normal
flights' spread (z, confidence, flights pooled), the per-flight mass shift when it is a finding, held-out
NRMSE before/after adding effects, and wall time (per run, and per log for the calibration + diagnosis
total). Then the figures recorded before this round (greedy loop, no per-flight nuisance, no pooling), for
comparison. ``--drone E9`` / ``E8`` runs one drone only; ``--loo`` adds the leave-one-out controls (every
normal flight against a calibration on the others; slower).

Truth (dataset README): every defect is at motor 3 (cut propeller 3, tape on propeller 3, a small mass near
motor 3, a mass hanging on a 63 cm thread near motor 3).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
CONDITIONS = ("cut_propeller_M3_2mm", "tape_on_propeller_M3", "add_weight_W1_near_M3", "weight_on_string_W2_near_M3")

#: recorded before this round (the loop of the previous round: greedy selection, spread test |change| / std of
#: single-effect fits on the normal flights, no per-flight nuisance, no pooling), same 2-core machine
BEFORE = [
    ("CrazyPAD E9 calibration (5 normal flights)", "mass_change 0.007956 kg; external_torque@z 1.361e-4; com_offset "
     "[-1.214, 0.036] mm; rotor_drag_moment 3.731e-4; battery_exponent 1.369", "39.6 s for 5 + 2 logs"),
    ("  diagnose tape_on_propeller_M3 E9_log00", "rotor_thrust_loss@3 0.9539; motor_time_constant 0.0705 s "
     "(motor_tau is what every normal flight shows: no test against the spread's mean)", ""),
    ("  diagnose add_weight_W1_near_M3 E9_log04", "rotor_thrust_loss@3 0.9371; motor_time_constant 0.0726 s", ""),
    ("CrazyPAD E8 calibration (7 normal flights)", "fails the gate (thrust_center_y 1.72): exit 3, nothing "
     "diagnosed; with --force per flight: cut_propeller log00 rotor 3 0.969, tape log01 mass + rotors 4 and 3, "
     "tape log02 rotor 4, the rest none (the consistent evidence only in best_rejected_candidate)", "41 s"),
    ("PX4 gps_interference (own baseline)", "com_offset [-98.4, -38.1] mm; mass_change -0.538; "
     "rotor_thrust_loss@2 1.124; ground_effect 8.30", "4.9 s"),
]


def _run(args: list[str]) -> tuple[int, float]:
    from sixdof.identify.__main__ import main

    t0 = time.perf_counter()
    rc = main(args)
    return rc, time.perf_counter() - t0


def _conf(c: dict[str, Any] | None) -> str:
    if not c or c.get("z") is None:
        return ""
    n = int(c.get("n_flights") or 1)
    return f" [z {c['z']:.1f}, {100 * c['confidence']:.1f} %{f', {n} pooled' if n > 1 else ''}]"


def _effects(rep: dict[str, Any]) -> str:
    out = []
    for e in rep.get("effects", []):
        vals = ", ".join(f"{p['name']}={p['value']:.4g}" for p in e.get("parameters", []))
        out.append(f"{e['key']} ({vals}){_conf(e.get('confidence'))}")
    for q, rec in (rep.get("nuisance") or {}).items():
        vb = rec.get("vs_baseline") or {}
        if vb.get("finding"):
            out.append(f"per-flight {q} shift {1000 * rec['mean_deviation']:+.2f} g{_conf(vb)}")
        elif vb and vb.get("z", 0.0) >= 2.0:
            out.append(f"(per-flight {q} shift {1000 * rec['mean_deviation']:+.2f} g, z {vb['z']:.1f}: not a finding)")
    return "; ".join(out) or "-"


def _nrmse(rep: dict[str, Any], which: str) -> str:
    try:
        return f"{rep[which]['overall']['nrmse_mean']:.3f}"
    except (KeyError, TypeError):
        return "-"


def _load(out: Path, rp: str | None) -> dict[str, Any]:
    p = Path(rp) if rp else None
    if p is not None and not p.is_absolute():
        p = out / p
    return json.loads(p.read_text()) if p is not None and p.is_file() else {}


def _drone(motor: Path, drone: str, tmp: Path, loo: bool) -> list[tuple]:
    base = sorted((motor / "normal_flight").glob(f"{drone}_log0*.bin"))
    diag = [f for c in CONDITIONS for f in sorted((motor / c).glob(f"{drone}_log0*.bin"))]
    out = tmp / drone
    args = ["--vehicle", "crazyflie", "--baseline", *map(str, base), "--out", str(out), "--no-plots", "--quiet",
            "--pool", "--force"] + (["--loo"] if loo else []) + ["--", *map(str, diag)]
    rc, dt = _run(args)
    summary = json.loads((out / "report.json").read_text())
    cal_p = out / "calibrated.json"
    cal = json.loads(cal_p.read_text()) if cal_p.is_file() else {}
    crep = json.loads((out / "calibration" / "report.json").read_text())
    gate = crep.get("gate") or {}
    nu = (cal.get("spread") or {}).get("mass_change") or {}
    note = "" if gate.get("passed", True) else f" GATE FAILED ({', '.join(f'{n} {v:.2f}' for n, v in gate.get('failed_channels', []))}; --force)"
    eff = "; ".join(f"{e['key']} (" + ", ".join(f"{p['name']}={p['value']:.4g}" for p in e["parameters"]) + ")"
                    for e in cal.get("effects", [])) or "-"
    if nu:
        eff += f"; per-flight mass nuisance: mean {1000 * cal['theta']['mass_change']:.2f} g, std {1000 * nu['std']:.2f} g"
    n_logs = len(base) + len(summary.get("logs", []))
    rows = [(f"CrazyPAD {drone} calibration ({len(base)} normal flights){note}", rc, eff,
             _nrmse(crep, "error_before"), _nrmse(crep, "error_after"),
             f"{crep.get('runtime_s', float('nan')):.1f}")]
    for c in summary.get("controls", []):
        rows.append((f"  control (LOO) {Path(c['file']).name}", rc, _effects(c), "-", "-", ""))
    for entry in summary.get("logs", []):
        name = f"{Path(entry.get('file', '?')).parent.name} {Path(entry.get('file', '?')).stem}"
        if entry.get("status") != "ok":
            rows.append((f"  {name}", rc, f"{entry.get('status')}: {entry.get('reason', '')[:80]}", "-", "-", ""))
            continue
        rep = _load(out, entry.get("report"))
        rows.append((f"  diagnose {name}", rc, _effects(rep), _nrmse(rep, "error_before"), _nrmse(rep, "error_after"),
                     f"{entry.get('runtime_s', float('nan')):.1f}"))
    for p in summary.get("pooled", []):
        rep = _load(out, p.get("report"))
        rows.append((f"  POOLED {Path(p['directory']).name} ({len(p['files'])} flights)", rc, _effects(rep),
                     _nrmse(rep, "error_before"), _nrmse(rep, "error_after"), f"{p.get('runtime_s', float('nan')):.1f}"))
    rows.append((f"  {drone} total: calibration + {len(summary.get('logs', []))} diagnoses + "
                 f"{len(summary.get('pooled', []))} pooled{' + LOO controls' if loo else ''}", rc, "-", "-", "-",
                 f"{dt:.1f} ({dt / max(n_logs, 1):.1f} per log)"))
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drone", default="both", choices=["E8", "E9", "both"])
    ap.add_argument("--loo", action="store_true", help="also the leave-one-out controls of the normal flights")
    ap.add_argument("--data", default=str(DATA))
    a = ap.parse_args(argv)
    motor = Path(a.data) / "crazypad" / "motor"
    rows: list[tuple] = []
    with tempfile.TemporaryDirectory() as tmp:
        for drone in (("E9", "E8") if a.drone == "both" else (a.drone,)):
            rows += _drone(motor, drone, Path(tmp), a.loo)
        px4 = Path(a.data) / "px4" / "gps_interference.ulg"
        if px4.is_file():
            o2 = Path(tmp) / "px4"
            rc2, dt2 = _run(["--vehicle", "px4", "--baseline", str(px4), "--out", str(o2), "--no-plots", "--quiet"])
            cal2 = json.loads((o2 / "calibrated.json").read_text()) if (o2 / "calibrated.json").is_file() else {}
            crep = json.loads((o2 / "calibration" / "report.json").read_text())
            rows.append(("PX4 gps_interference (own baseline)", rc2, _effects(cal2), _nrmse(crep, "error_before"),
                         _nrmse(crep, "error_after"), f"{dt2:.1f}"))
    print("| run | exit | effects (values) [z, confidence vs normal flights] | NRMSE before | NRMSE after | wall s |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]} | {r[3]} | {r[4]} | {r[5]} |")
    print("\nRecorded before this round (greedy loop, no per-flight nuisance, no pooling):\n")
    print("| run | effects | wall |")
    print("|---|---|---|")
    for r in BEFORE:
        print(f"| {r[0]} | {r[1]} | {r[2]} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

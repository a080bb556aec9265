"""Real-data figures of the calibration loop, through the CLI a user runs: ``python -m sixdof.benchmarks.identify_real``.

Runs ``python -m sixdof.identify`` (in-process ``main``) on the shared real logs (``../shared/data``):

* CrazyPAD E9: calibrate on the five normal flights, diagnose the taped-propeller-M3 flight and the
  added-weight-near-M3 flight (first log of each that exists for the drone);
* PX4 ``gps_interference.ulg`` as its own baseline.

Prints one table: the effects each run added with their values, held-out NRMSE before/after, wall time.
``--drone E8`` uses the E8 flights (seven normal flights: slower).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def _run(args: list[str]) -> tuple[int, float]:
    from sixdof.identify.__main__ import main

    t0 = time.perf_counter()
    rc = main(args)
    return rc, time.perf_counter() - t0


def _effects(rep: dict[str, Any]) -> str:
    out = []
    for e in rep.get("effects", []):
        vals = ", ".join(f"{p['name']}={p['value']:.4g}" for p in e.get("parameters", []))
        out.append(f"{e['key']} ({vals})")
    return "; ".join(out) or "-"


def _nrmse(rep: dict[str, Any], which: str) -> str:
    try:
        return f"{rep[which]['overall']['nrmse_mean']:.3f}"
    except (KeyError, TypeError):
        return "-"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drone", default="E9", choices=["E8", "E9"])
    ap.add_argument("--data", default=str(DATA))
    a = ap.parse_args(argv)
    motor = Path(a.data) / "crazypad" / "motor"
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "cf"
        base = sorted((motor / "normal_flight").glob(f"{a.drone}_log0*.bin"))
        diag = [sorted((motor / c).glob(f"{a.drone}_log0*.bin"))[0]
                for c in ("tape_on_propeller_M3", "add_weight_W1_near_M3") if list((motor / c).glob(f"{a.drone}_log0*.bin"))]
        rc, dt = _run(["--vehicle", "crazyflie", "--baseline", *map(str, base), "--out", str(out), "--no-plots",
                       "--quiet", "--", *map(str, diag)])
        summary = json.loads((out / "report.json").read_text())
        cal = json.loads((out / "calibrated.json").read_text())
        rows.append((f"CrazyPAD {a.drone} calibration ({len(base)} normal flights)", rc,
                     _effects(cal), "-", "-", dt))
        for entry in summary.get("logs", []):
            rp = entry.get("report")
            p = Path(rp) if rp else None
            if p is not None and not p.is_absolute():
                p = out / p
            rep = json.loads(p.read_text()) if p is not None and p.is_file() else {}
            rows.append((f"  diagnose {Path(entry.get('file', '?')).parent.name}", rc, _effects(rep),
                         _nrmse(rep, "error_before"), _nrmse(rep, "error_after"), float("nan")))
        px4 = Path(a.data) / "px4" / "gps_interference.ulg"
        if px4.is_file():
            o2 = Path(tmp) / "px4"
            rc2, dt2 = _run(["--vehicle", "px4", "--baseline", str(px4), "--out", str(o2), "--no-plots", "--quiet"])
            cal2 = json.loads((o2 / "calibrated.json").read_text()) if (o2 / "calibrated.json").is_file() else {}
            rows.append(("PX4 gps_interference (own baseline)", rc2, _effects(cal2), "-", "-", dt2))
    print(f"| run | exit | effects (values) | NRMSE before | NRMSE after | wall s |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]} | {r[3]} | {r[4]} | {'' if r[5] != r[5] else f'{r[5]:.1f}'} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

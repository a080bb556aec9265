"""The before/after residual figures of identify.report.plot_result show a residual that shrank."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sixdof.identify import report  # noqa: E402
from sixdof.identify.model_data import ModelData  # noqa: E402
from sixdof.identify.residuals import error_metrics  # noqa: E402

FS = 50.0
N = 6000
CH = ("shrank", "same", "bias")


def fake_result() -> SimpleNamespace:
    """Residuals: "shrank" after = before / 4 (same shape, so a variance-normalised ACF is identical),
    "same" unchanged, "bias" before = 0.5 + noise, after = the noise (mean-removed spectra identical)."""
    rng = np.random.default_rng(1)
    t = np.arange(N) / FS
    y = np.stack([np.sin(0.3 * t), np.cos(0.2 * t), 0.1 * t], axis=1)
    w = rng.standard_normal(N)
    ar = np.zeros(N)
    for k in range(1, N):
        ar[k] = 0.95 * ar[k - 1] + w[k]
    white = 0.1 * rng.standard_normal(N)
    res_b = np.stack([ar, 0.3 * w, 0.5 + white], axis=1)
    res_a = np.stack([ar / 4.0, 0.3 * w, white], axis=1)
    d = ModelData(y, {}, [(0, N)], FS, None, CH, {"shrank": "m/s^2", "same": "rad/s^2", "bias": "m/s^2"}, t)
    diag = {"channels": {c: {"periodic": False} for c in CH}}
    return SimpleNamespace(data=d, cv_pred_before=y - res_b, cv_pred_after=y - res_a,
                           diagnostics_before=diag, diagnostics_after=diag)


def test_curves_in_channel_units() -> None:
    r = fake_result()
    cur = report._residual_curves(r)
    b, a = cur["shrank"]["before"], cur["shrank"]["after"]
    assert abs(b["rmse"] / a["rmse"] - 4.0) < 1e-9
    assert np.allclose(b["acov"], 16.0 * a["acov"]) and np.allclose(b["psd"], 16.0 * a["psd"])
    # the case: normalised per curve, before and after would coincide
    assert np.allclose(b["acov"] / b["acov"][0], a["acov"] / a["acov"][0])
    s = cur["same"]
    assert np.array_equal(s["before"]["acov"], s["after"]["acov"]) and s["before"]["rmse"] == s["after"]["rmse"]
    c = cur["bias"]
    assert np.allclose(c["before"]["psd"], c["after"]["psd"])  # a bias is invisible in a mean-removed spectrum ...
    assert c["before"]["cum"][0] > 0.2 > 100 * c["after"]["cum"][0]  # ... but not in mean^2 + cumulative power
    assert np.allclose(c["before"]["acov"], c["after"]["acov"] + 0.25, atol=0.01)  # nor about zero
    # cumulative power ends near the mean square (the PSD integrates to the variance)
    for ch in CH:
        for which in ("before", "after"):
            e = cur[ch][which]
            assert abs(e["cum"][-1] / e["rmse"] ** 2 - 1.0) < 0.1
            assert abs(e["acov"][0] - e["rmse"] ** 2) < 1e-12 * max(1.0, e["rmse"] ** 2)


def test_figure_lines_differ_and_legend_states_rmse() -> None:
    r = fake_result()
    em_b = error_metrics(r.data.y_filtered, r.cv_pred_before, CH, r.data.use)["channels"]
    em_a = error_metrics(r.data.y_filtered, r.cv_pred_after, CH, r.data.use)["channels"]
    figs = dict((name, fig) for fig, name in report._residual_figures(r))
    try:
        acf = figs["residual_acf.png"].axes
        spec = figs["residual_spectrum.png"].axes
        C = len(CH)

        def lines(ax):
            return {ln.get_label().split()[0].rstrip(":"): np.asarray(ln.get_ydata(), float) for ln in ax.get_lines()
                    if ln.get_label().startswith(("before", "after"))}

        j = CH.index("shrank")
        ac = lines(acf[C + j])  # bottom row: autocovariance
        assert abs(ac["before"][0] / ac["after"][0] - 16.0) < 1e-6
        ps = lines(spec[j])
        assert np.allclose(ps["before"], 16.0 * ps["after"])
        assert spec[j].get_yscale() == "log"
        ts = lines(acf[j])  # top row: residual in channel units
        assert abs(np.std(ts["before"]) / np.std(ts["after"]) - 4.0) < 1e-6
        labels = [t.get_text() for t in acf[j].get_legend().get_texts()]
        assert any(f"RMSE {report._fmt(em_b['shrank']['rmse'], 3)} m/s^2" in s for s in labels)
        assert any(f"RMSE {report._fmt(em_a['shrank']['rmse'], 3)} m/s^2" in s for s in labels)
        k = CH.index("bias")
        cum = lines(spec[C + k])
        assert cum["before"][0] > 100 * cum["after"][0]
        assert "rad/s^2" in acf[C + CH.index("same")].get_ylabel()
    finally:
        for f in figs.values():
            plt.close(f)


def test_plot_result_writes_figures(tmp_path: Path) -> None:
    names = report.plot_result(fake_result(), tmp_path)
    assert names == ["measured_vs_model.png", "residual_acf.png", "residual_spectrum.png"]
    assert all((tmp_path / n).stat().st_size > 1000 for n in names)

"""Every figure of the report and of ``simulate`` keeps its text inside the canvas, with readable ticks.

Each plotting function runs on a short run; ``plt.close`` is intercepted so the test gets the
figure after the function saved it (the savefig drew it, so every text artist has its final
window extent; the test draws it again at the figure's dpi). Checked: every drawn text (titles, axis labels, drawn tick labels, legends,
colorbar labels) lies inside the figure's bbox, and the drawn tick labels of one axis do not overlap.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from ptp_drake import global_analysis as ga  # noqa: E402
from ptp_drake import maps as mp  # noqa: E402
from ptp_drake import plotting  # noqa: E402
from ptp_drake.config import load_scenario  # noqa: E402
from ptp_drake.simulate import simulate  # noqa: E402


def _drawn_ticks(axis):
    lo, hi = sorted(axis.get_view_interval())
    span = hi - lo
    return [
        t
        for t, loc in zip(axis.get_major_ticks(), axis.get_majorticklocs())
        if lo - 1e-9 * span <= loc <= hi + 1e-9 * span
    ]


def _axes_of(ax):
    return [ax.xaxis, ax.yaxis] + ([ax.zaxis] if hasattr(ax, "zaxis") else [])


def drawn_texts(fig) -> list:
    """The text artists a reader sees: figure texts, titles, axis labels, drawn tick labels, legends."""
    out = list(fig.texts) + ([fig._suptitle] if fig._suptitle is not None else [])
    for ax in fig.axes:
        out += [ax.title, ax._left_title, ax._right_title, *ax.texts]
        if ax.get_legend() is not None:
            out += list(ax.get_legend().get_texts())
        for axis in _axes_of(ax):
            out.append(axis.label)
            for t in _drawn_ticks(axis):
                out += [t.label1, t.label2]
    return [t for t in out if t.get_visible() and t.get_text().strip()]


def outside_canvas(fig, tol_px: float = 1.0) -> list[str]:
    """Texts whose window extent leaves the figure (after a draw)."""
    bb = fig.bbox
    bad = []
    for t in drawn_texts(fig):
        e = t.get_window_extent()
        if e.x0 < bb.x0 - tol_px or e.y0 < bb.y0 - tol_px or e.x1 > bb.x1 + tol_px or e.y1 > bb.y1 + tol_px:
            bad.append(f"{t.get_text()!r} at {np.round(e.extents).tolist()}")
    return bad


def overlapping_ticks(fig) -> list[str]:
    """Pairs of drawn tick labels of one axis whose boxes overlap."""
    bad = []
    for ax in fig.axes:
        for axis in _axes_of(ax):
            labels = [t.label1 for t in _drawn_ticks(axis) if t.label1.get_visible() and t.label1.get_text()]
            boxes = [lab.get_window_extent() for lab in labels]
            for i in range(len(boxes)):
                for j in range(i + 1, len(boxes)):
                    if boxes[i].overlaps(boxes[j]):
                        bad.append(f"{labels[i].get_text()!r} / {labels[j].get_text()!r}")
    return bad


@pytest.fixture
def figures(monkeypatch):
    """Every figure closed during the test, kept open."""
    kept = []
    monkeypatch.setattr(plt, "close", lambda fig=None: kept.append(fig))
    yield kept
    monkeypatch.undo()
    plt.close("all")


@pytest.fixture(scope="module")
def camera_run():
    sc = load_scenario("misaligned")
    sc.duration = 2.0
    return simulate(sc, "corrected", "constant")


@pytest.fixture(scope="module")
def arm_run():
    sc = load_scenario("large-misalignment")
    sc.duration = 1.0
    return simulate(sc, "corrected", "constant", plant="arm")


def _check(figs, n):
    assert len(figs) == n
    for fig in figs:
        fig.canvas.draw()  # at the figure's dpi (savefig drew at its own dpi)
        assert not outside_canvas(fig), outside_canvas(fig)
        assert not overlapping_ticks(fig), overlapping_ticks(fig)


def test_the_check_sees_a_clipped_label(figures):
    fig, ax = plt.subplots(figsize=(3, 2))
    ax.set_xlabel("u (px)")
    fig.subplots_adjust(bottom=0.0)  # no room below the axes: the x-label leaves the canvas
    fig.canvas.draw()
    assert any("u (px)" in b for b in outside_canvas(fig))
    ax.set_xticks(np.linspace(0, 1, 60))  # 60 ticks on 3 inches
    fig.canvas.draw()
    assert overlapping_ticks(fig)


def test_servo_image_and_experiment_figures(figures, camera_run, arm_run, tmp_path):
    plotting.plot_result(camera_run, tmp_path)  # servo.png, image.png of ``simulate``
    plotting.plot_result(arm_run, tmp_path / "arm")  # the arm's servo.png has the joint angles
    plotting.plot_experiment_figure(arm_run, tmp_path / "exp.png", "Fig. 36 analogue: corrected / constant")
    _check(figures, 5)
    titles = [ax.get_title() for ax in figures[2].axes]
    assert "e) joint angles" in titles
    assert any(t.startswith("c) camera trajectory") for t in titles)


@pytest.mark.parametrize("scenario", ["coarse", "large-misalignment"])
def test_image_traces_of_figs_29_and_34(figures, arm_run, scenario, tmp_path):
    run = arm_run
    if scenario == "coarse":
        sc = load_scenario("coarse")
        sc.duration = 0.5
        run = simulate(sc, "points", "constant", plant="arm")
    plotting.plot_image_traces(run, tmp_path / "t.png", f"Fig. 29/34 analogue: {scenario}")
    _check(figures, 1)


def test_maps_figures(figures, tmp_path):
    m = mp.translation_map("points", 15, 0.45, "constant", 0.6, 0.15)
    mp.plot_translation_map(m, tmp_path / "fig12.png")
    sw = mp.rotation_sweep("decoupled", "x", np.linspace(-89, 89, 37), np.array([0.3, 0.6, 1.1, 1.5]), "constant", 0.15)
    mp.plot_rotation_sweep(sw, tmp_path / "fig18_19.png")
    _check(figures, 2)
    cbars = [ax.get_ylabel() for ax in figures[1].axes if ax.get_label() == "<colorbar>"]
    assert cbars == ["Re σ1 (> 0: stable)", "Re σ2 (> 0: stable)", "Re σ3 (> 0: stable)"]
    assert min(ax.title.get_fontsize() for ax in figures[1].axes if ax.get_title()) >= 10


def test_global_analysis_figures(figures, tmp_path):
    ga.plot_fig42_43(tmp_path, n=31)
    ga.plot_fig26(tmp_path, duration=2.0)
    _check(figures, 2)


def test_campaign_figures(figures, tmp_path):
    """The campaign figures (success rate per drawn parameter, domain of attraction) on synthetic rows."""
    from ptp_drake.campaign.figures import LABELS, plot_campaign
    from ptp_drake.campaign.spec import CampaignSpec

    rng = np.random.default_rng(3)
    spec = CampaignSpec(features=["corrected", "points"], laws=["constant"])
    rows = []
    for f in spec.features:
        for _ in range(60):
            r = {p: float(rng.normal()) for p in LABELS}
            r.update(features=f, law="constant", tilt=float(rng.uniform(0, 40)), distance=float(rng.uniform(0.7, 1.5)))
            r["reason"] = "converged" if r["tilt"] < 30 else "diverged"
            rows.append(r)
    files = plot_campaign(rows, spec, tmp_path)
    assert [p.name for p in files] == ["success_vs_parameters.png", "domain_of_attraction.png"]
    _check(figures, 2)


def test_sensing_report_figure(figures, tmp_path):
    """The report's rendered-vs-analytic figure (report.sensing), on two synthetic run pairs."""
    from types import SimpleNamespace

    from ptp_drake.report.sensing import _plot_pairs

    t = np.linspace(0.0, 4.0, 101)
    e = np.exp(-0.3 * t)[:, None] * np.array([[8.6, 0.54, 1.15]])
    pairs = []
    for f in ("corrected", "area-angles"):
        rec = {"features": f, "law": "constant", "scenario": "coarse", "max_abs_de": 0.0123}
        pairs.append((rec, SimpleNamespace(t=t, e=e * 1.01), SimpleNamespace(t=t, e=e)))
    _plot_pairs(pairs, tmp_path / "sensing.png", 80)
    _check(figures, 1)

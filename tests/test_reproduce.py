"""``ptp-drake reproduce --quick``: report contents, numbers against independent computations, determinism."""

import json
import re

import numpy as np
import pytest

from ptp_drake.cli import main
from ptp_drake.config import load_scenario
from ptp_drake.geometry import plane_in_camera
from ptp_drake.poses import D_W, N_W, initial_camera_pose
from ptp_drake.servo import MakeFreeCameraServoDiagram
from ptp_drake.simulate import simulate

#: Every test here shares two quick reports (about a minute on the 2-core machine).
pytestmark = pytest.mark.slow

#: Paper figures of Sections 5-8 the report must regenerate.
EXPECTED_FIGURES = (6, 7, 8, 9, 10, 11, 13, 15, 16, 24, 25, 26, 27, 28)
FIGURE_RE = re.compile(
    r'<figure id="[^"]*" data-paper-figure="([^"]*)"><img src="([^"]*)"[^>]*>'
    r"<figcaption>(.*?)</figcaption></figure>",
    re.S,
)


@pytest.fixture(scope="module")
def reports(tmp_path_factory):
    """Two quick reports with the same seed (the second checks determinism)."""
    out = []
    for k in range(2):
        d = tmp_path_factory.mktemp(f"report{k}")
        assert main(["reproduce", "--quick", "--quiet", "--out", str(d)]) == 0
        out.append(d)
    return out


@pytest.fixture(scope="module")
def report(reports):
    d = reports[0]
    return d, (d / "index.html").read_text(), json.loads((d / "results.json").read_text())


def _run(results, scenario, features, law):
    (rec,) = [
        r
        for r in results["runs"]
        if (r["scenario"], r["features"], r["law"], r["plant"]) == (scenario, features, law, "camera")
    ]
    return rec


def test_index_lists_every_paper_figure_with_caption(report):
    d, page, _ = report
    figs = {p: (src, cap) for p, src, cap in FIGURE_RE.findall(page)}
    for n in EXPECTED_FIGURES:
        src, cap = figs[f"Fig. {n}"]
        assert cap.startswith(f"Fig. {n} analogue.")
        assert "Scenario:" in cap and "Paper" in cap and "Ours:" in cap and "Differences:" in cap
        png = d / src
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
    # The misaligned captions carry the image-bounds difference of the README.
    assert "(490, 981)" in figs["Fig. 9"][1] and "(490, 981)" in figs["Fig. 28"][1]
    assert "diagram" in figs and (d / figs["diagram"][0]).stat().st_size > 5000


def test_table2_has_ours_beside_the_paper(report):
    """Rendering: every cell of ``table2()`` (decided numerically, checked against the closed forms in
    test_stability.py) appears in the report with the paper's verdict beside it."""
    import html

    from ptp_drake.table2 import COLUMNS, table2

    _, page, results = report
    table = re.search(r'<table class="table2">(.*?)</table>', page, re.S).group(1)
    assert table.count("<th>ours</th><th>paper</th>") == len(COLUMNS)
    rows = re.findall(r"<tr><td>(.*?)</tr>", table, re.S)
    expected = table2(n=7, seed=0)
    assert results["table2"] == json.loads(json.dumps(expected, ensure_ascii=False))
    assert len(rows) == len(expected)
    for row, cells in zip(rows, expected):
        tds = re.findall(r"<td[^>]*>(.*?)</td>", "<td>" + row)
        tds = [html.unescape(t) for t in tds]
        assert tds[0] == cells["label"]
        for j, (key, _) in enumerate(COLUMNS):
            assert tds[1 + 2 * j] == cells["ours"][key]
            assert tds[2 + 2 * j] == cells["paper"].get(key, "—")


def test_initial_error_matches_the_plane_geometry(report):
    """e(0) of s' (ideal) from eqs. 122-124 inverted at the initial plane, and the paper's Section 8.7.1 value."""
    _, _, results = report
    sc = load_scenario("ideal")
    X = initial_camera_pose(sc)
    (A, B, C), D = plane_in_camera(X.rotation().matrix(), X.translation(), N_W, D_W)
    L, Zs = sc.cross.baseline, sc.depth
    e0 = np.array([(-2 * D / C - 2 * Zs) / L, -2 * B / C, -2 * A / C])
    for feat in ("decoupled", "corrected"):
        np.testing.assert_allclose(_run(results, "ideal", feat, "constant")["e0"], e0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(results["fig26"]["e0"], e0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(e0, [8.5953, 0.5359, 1.1547], atol=5e-5)


def test_run_numbers_match_a_direct_simulation(report):
    _, _, results = report
    sc = load_scenario("misaligned")
    sc.duration = results["duration_s"]
    sc.seed = results["seed"]
    res = simulate(sc, "corrected", "constant")
    rec = _run(results, "misaligned", "corrected", "constant")
    assert rec["reason"] == res.reason and rec["samples"] == len(res.t)
    np.testing.assert_allclose(rec["e0"], res.e[0], rtol=1e-12, atol=0)
    np.testing.assert_allclose(rec["eT"], res.e[-1], rtol=1e-12, atol=0)
    np.testing.assert_allclose(rec["s_star"], res.s_star, rtol=1e-12, atol=0)
    assert rec["ratio"] == pytest.approx(np.linalg.norm(res.e[-1]) / np.linalg.norm(res.e[0]), rel=1e-12)
    assert len(results["runs"]) >= 24
    # Section 6.4.2 says diverged: the report marks our converging-or-not outcome as a difference.
    pts = _run(results, "misaligned", "points", "constant")
    assert pts["paper"]["expected"] == "diverged" and pts["agrees"] is False


def test_fig26_uses_the_closed_form_and_its_limits(report):
    """Fig. 26 data: closed form vs simulation, limit Z = D(0) + Z* (eq. 158), closed form at 300 s = limit."""
    _, _, results = report
    sc = load_scenario("ideal")
    f26 = results["fig26"]
    lim = f26["fixed_point_limit_eqs154_158"]
    assert lim[2] == pytest.approx(-sc.initial_distance + sc.depth, abs=1e-12)
    np.testing.assert_allclose(f26["analytic_fixed_point_300s"], lim, atol=1e-6)
    assert f26["max_error"]["e"] < 1e-6 * np.linalg.norm(f26["e0"])
    assert f26["max_error"]["X"] < 1e-8 and f26["T"] == results["duration_s"]


def test_epipolar_lines_meet_at_the_principal_point_in_the_ideal_image(report):
    _, _, results = report
    sc = load_scenario("ideal")
    epi = results["epipolar"]["Fig. 6"]
    np.testing.assert_allclose(epi["point_px"], [sc.intrinsics.u0, sc.intrinsics.v0], atol=1e-9)
    assert epi["angle_1_2_deg"] == pytest.approx(90.0, abs=1e-9)


def test_same_seed_gives_identical_results_json(reports):
    a, b = ((d / "results.json").read_bytes() for d in reports)
    assert a == b
    assert "wall" not in a.decode()


def test_out_pointing_at_a_file_exits_2(tmp_path, capsys):
    f = tmp_path / "file.txt"
    f.write_text("x")
    assert main(["reproduce", "--quick", "--quiet", "--out", str(f)]) == 2
    assert "--out" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:  # refused by the parser (validation.seed_arg)
        main(["reproduce", "--quick", "--quiet", "--seed", "-1", "--out", str(tmp_path / "r")])
    assert exc.value.code == 2 and "--seed" in capsys.readouterr().err


def test_diagram_fallback_draws_every_system_and_connection(tmp_path, monkeypatch):
    import ptp_drake.report.diagram as rd
    from ptp_drake.reproduce import diagram_blocks, render_diagram  # the README's import path

    monkeypatch.setattr(rd.shutil, "which", lambda name: None)
    d = MakeFreeCameraServoDiagram(load_scenario("misaligned").validate(), "corrected", "constant").diagram
    path, how = render_diagram(tmp_path / "d.png", d)
    assert how.startswith("matplotlib") and path.stat().st_size > 5000
    blocks, edges = diagram_blocks(d)
    assert sorted(blocks) == sorted(s.get_name() for s in d.GetSystems())
    pairs = {(src.get_name(), dst.get_name()) for (dst, _), (src, _) in d.connection_map().items()}
    assert {(a, b) for a, b, _ in edges} == pairs
    assert ("features", "controller", "e, s, x") in edges and ("controller", "camera", "V_C") in edges
    assert blocks.index("camera") < blocks.index("laser_cross") < blocks.index("projection")


def test_maps_section_lists_figs_12_17_to_21_42_43(report):
    _, page, results = report
    for fig in ("Fig. 12", "Fig. 17", "Figs. 18-19", "Figs. 20-21", "Figs. 42-43"):
        assert f'data-paper-figure="{fig}"' in page
    assert results["maps"]["fig12"]["agreement_with_paper_region"] > 0.9


def test_arm_section_has_figs_29_36_and_the_section9_claim_runs(report):
    from ptp_drake.report.figures import agrees

    d, page, results = report
    figs = {p: (src, cap) for p, src, cap in FIGURE_RE.findall(page)}
    for n in range(29, 37):
        src, cap = figs[f"Fig. {n}"]
        assert cap.startswith(f"Fig. {n} analogue (simulated arm") and "Paper (" in cap and "Ours:" in cap
        assert (d / src).stat().st_size > 5000
    arm = {(r["scenario"], r["features"], r["law"]): r for r in results["runs"] if r["plant"] == "arm"}
    claims = {
        ("large-misalignment", "corrected", "current"): "joint_limit",
        ("large-misalignment", "points", "constant"): "diverged",
    }
    for key, expected in claims.items():
        rec = arm[key]
        assert rec["paper"]["expected"] == expected and rec["paper"]["where"] == "Section 9"
        assert rec["agrees"] == agrees(expected, rec["reason"])
        assert f"fig/{rec['id']}.png" in page
    table = re.search(r'<section id="arm">.*?<table class="runs">(.*?)</table>', page, re.S).group(1)
    assert table.count("<tr>") == len(arm) + 1 and "reached a joint limit" in table
    # e(0) of a claim run against a direct arm simulation.
    sc = load_scenario("large-misalignment")
    sc.duration, sc.seed = results["duration_s"], results["seed"]
    res = simulate(sc, "corrected", "current", plant="arm", arm_mode="kinematic")
    rec = arm[("large-misalignment", "corrected", "current")]
    np.testing.assert_allclose(rec["e0"], res.e[0], rtol=1e-12, atol=0)
    assert rec["reason"] == res.reason and rec["samples"] == len(res.t)


def test_shape_checks_against_closed_forms():
    """The report's shape checks: the current law at period 0 is e(0) exp(-λt) (eq. 129); points with
    the constant law has non-monotonic rotations (Fig. 13)."""
    import numpy as np

    from ptp_drake.config import load_scenario
    from ptp_drake.report.runs import is_monotonic, shape_agrees, shape_record
    from ptp_drake.simulate import simulate

    t = np.linspace(0, 5, 200)
    assert is_monotonic(np.exp(-t)) and not is_monotonic(np.sin(t))
    sc = load_scenario("ideal")
    sc.period, sc.duration = 0.0, 10.0
    shape = shape_record(simulate(sc.validate(), "corrected", "current"))
    assert shape["max_deviation_from_exp"] < 1e-6 and all(shape["monotonic_e"])
    assert shape_agrees("pure exponential decrease", shape) is True
    assert shape_agrees("not pure exponential", shape) is False
    pts = shape_record(simulate(load_scenario("ideal"), "points", "constant"))
    assert shape_agrees("not pure exponential; non-monotonic rotations", pts) is True
    assert shape_agrees("strictly monotonic e and v", pts) is False


def test_curved_section_numbers_are_the_closed_forms(report):
    """Curved and moving parts. On a sphere the equilibrium's depth offset is R - sqrt(R^2 - L^2) (nearer when
    convex, farther when concave) and the tilt sigma is 1 + Z*/a (convex) or 1 - Z*/a (concave), a = sqrt(R^2 - L^2),
    so a concave sphere is unstable below sqrt(Z*^2 + L^2) (docs/surfaces.md). The receding plane's depth lag with
    the proportional law is r / lambda (sigma = 1: ideal sensor, corrected features, linear in Z) within the 2 % of
    tests/test_tracking.py, and below 2 % of it with the Kalman feedforward."""
    import math

    from ptp_drake.tracking import TABLE_MOTIONS

    d, page, results = report
    figs = {p: src for p, src, _ in FIGURE_RE.findall(page)}
    for name in ("curved parts", "moving parts"):
        png = d / figs[name]
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
    section = re.search(r'<section id="curved">(.*?)</section>', page, re.S).group(1)
    assert '<table class="curvature">' in section and '<table class="lag">' in section
    sc = load_scenario("ideal")
    L, Zs = sc.cross.baseline, sc.depth
    curv = results["curved"]["curvature"]
    spheres = [r for r in curv["rows"] if r["family"].startswith("sphere")]
    assert {r["family"] for r in spheres} == {"sphere", "sphere, concave"}
    for r in spheres:
        R, concave = r["radius_m"], "concave" in r["family"]
        a = math.sqrt(R * R - L * L)
        offset_mm = 1e3 * (R - a) * (1.0 if concave else -1.0)
        assert r["goal_depth_error_mm"] == pytest.approx(offset_mm, abs=1e-9)
        tilt = 1.0 - Zs / a if concave else 1.0 + Zs / a
        assert sum(abs(re_ - tilt) < 1e-6 and abs(im) < 1e-9 for re_, im in r["sigma"]) == 2
        assert r["linearized_stable"] == (not concave or R > math.hypot(Zs, L))
        if r["simulated_stable"]:  # the 2 cm start decays as exp(-0.5 t): about 0.01 mm left after 15 s
            assert r["final_depth_error_mm"] == pytest.approx(offset_mm, abs=0.05)
    trk = results["curved"]["tracking"]
    speed = {label: -twist[5] for label, twist in TABLE_MOTIONS if not any(twist[:3])}
    rows = [r for r in trk["rows"] if r["features"] == "corrected" and r["motion"] in speed]
    assert {r["feedforward"] for r in rows} == {"none", "kalman"} and len(rows) >= 4
    for r in rows:
        closed_mm = 1e3 * speed[r["motion"]] / trk["gain"]
        assert r["closed_form"] == pytest.approx(closed_mm, rel=1e-8)
        assert trk["steady_lag_mm"][r["motion"]] == pytest.approx(closed_mm, rel=1e-12)
        if r["feedforward"] == "none":
            assert r["measured"] == pytest.approx(closed_mm, rel=0.02) and r["reason"] == "time_limit"
        else:
            assert abs(r["measured"]) < 0.02 * closed_mm

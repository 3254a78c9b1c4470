"""The layout designer: tolerance files, the objective against a campaign on the same draws, the draws of N lasers
and of a box against the unit stream, resume, Dask against in-process, the sensor file written."""

import dataclasses as dc
import json

import numpy as np
import pytest
from scipy.stats import norm

from ptp_drake.campaign.run import read_rows, run_campaign
from ptp_drake.campaign.spec import CampaignSpec, UniformBox, draw_runs
from ptp_drake.cli.main import main
from ptp_drake.config import LaserCross, ring_layout
from ptp_drake.config.sensor import load_sensor_file
from ptp_drake.design.objective import evaluate_layout
from ptp_drake.design.run import OUTPUTS, run_design
from ptp_drake.design.search import JOURNAL
from ptp_drake.design.tolerances import DesignBounds, Tolerances, cross_params, layout_scenario, scenario_yaml

#: The large-misalignment scenario's errors as half-widths of a uniform box (config/scenario.py, _section9).
PAPER_BOX = dict(
    translation=[0.06, 0.004, 0.01], rpy_deg=[1.0, 1.0, 7.0], direction_deg=0.5, intrinsics=[0.03, 0.03, 0.01, 0.01]
)


def _tol(**kw) -> Tolerances:
    args = dict(features="points", noise=0.5, max_tilt=20.0, runs=12, seed=3, verify_runs=2, **PAPER_BOX)
    args["bounds"] = DesignBounds(n_lasers=[4, 4], central=[0, 0], slant_deg=[-5.0, 5.0])
    args.update(kw)
    return Tolerances(**args).validate()


def _yaml(path, text: str):
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    "body, field",
    [
        ("runs: 0\n", "runs"),
        ("translation: [0.01, 0.02]\n", "tolerances.translation"),
        ("direction_deg: -1.0\n", "tolerances.direction_deg"),
        ("features: nope\n", "features"),
        ("bounds:\n  radius: [0.3, 0.1]\n", "bounds.radius"),
        ("bounds:\n  n_lasers: [2, 6]\n", "bounds.n_lasers"),
        ("surface_radius: [2.0, 1.0]\n", "surface_radius"),
        ("colour: red\n", "colour"),
    ],
)
def test_a_bad_tolerance_file_is_one_line_and_exit_2_before_any_work(tmp_path, capsys, body, field):
    tol = _yaml(tmp_path / "t.yaml", body)
    out = tmp_path / "out"
    assert main(["design", "--tolerances", str(tol), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ptp-drake design: error:") and field in err[0]
    assert not out.exists()


def test_a_box_maps_the_campaign_unit_stream_to_uniforms():
    """Run i's 18 normals z (SeedSequence([seed, i])) become h (2 Phi(z) - 1): computed here with scipy.stats."""
    box = UniformBox(**PAPER_BOX)
    spec = CampaignSpec(scenario="ideal", runs=5, seed=11, box=box, workers=0).validate()
    base = spec.base_scenario()
    d = draw_runs(spec, range(5), base)
    for i in range(5):
        z = np.random.default_rng(np.random.SeedSequence([11, i])).standard_normal(18)
        u = 2.0 * norm.cdf(z) - 1.0
        np.testing.assert_allclose(d.translation[i], np.asarray(PAPER_BOX["translation"]) * u[0:3], rtol=1e-12)
        np.testing.assert_allclose(d.rpy_deg[i], np.asarray(PAPER_BOX["rpy_deg"]) * u[3:6], rtol=1e-12)
        np.testing.assert_allclose(d.direction_deg[i], 0.5 * u[6:14].reshape(4, 2), rtol=1e-12)
        np.testing.assert_allclose(
            d.intrinsics_error[i], [1, 1, 0, 0] + np.array(PAPER_BOX["intrinsics"]) * u[14:], rtol=1e-12
        )
    assert np.all(np.abs(d.translation) <= PAPER_BOX["translation"])


def test_six_lasers_draw_the_cross_stream_then_two_more_normals_per_extra_laser():
    spec = CampaignSpec(scenario="ideal", runs=3, seed=5, direction_std=0.3, workers=0).validate()
    cross = spec.base_scenario()
    six = dc.replace(cross, cross=LaserCross(baseline=0.1, layout=ring_layout(6, 0.1)))
    three = dc.replace(cross, cross=LaserCross(baseline=0.1, layout=ring_layout(3, 0.1)))
    d4, d6, d3 = (draw_runs(spec, range(3), b) for b in (cross, six, three))
    for i in range(3):
        rng = np.random.default_rng(np.random.SeedSequence([5, i]))
        z = rng.standard_normal(18)
        rng.random(3), rng.integers(0, 2**31 - 1)
        extra = rng.standard_normal(4)
        np.testing.assert_array_equal(d6.direction_deg[i], 0.3 * np.concatenate([z[6:14], extra]).reshape(6, 2))
        np.testing.assert_array_equal(d3.direction_deg[i], 0.3 * z[6:12].reshape(3, 2))
    np.testing.assert_array_equal(d4.translation, d6.translation)
    np.testing.assert_array_equal(d4.seed, d6.seed)


def test_the_objective_of_the_cross_is_the_success_of_a_campaign_on_the_same_draws(tmp_path):
    """evaluate_layout against run_campaign (batched route, workers 0) of the centred scenario with the box."""
    tol = _tol(runs=40)
    ev = evaluate_layout(tol, cross_params(), "success")
    sc_file = _yaml(tmp_path / "sc.yaml", scenario_yaml(layout_scenario(tol.base_scenario(), cross_params())))
    spec = dc.replace(tol.campaign_specs(tol.base_scenario())[0], scenario=str(sc_file), route="batched")
    summary = run_campaign(spec.validate(), tmp_path / "c", progress=False, figures=False)
    g = summary["groups"][0]
    assert (ev.converged, ev.runs, ev.reasons) == (g["converged"], g["runs"], g["reasons"])
    assert ev.objective == -g["success_rate"]
    assert 0 < g["converged"] < 40  # the box makes some runs fail: the comparison is not all-or-nothing


def test_a_rotated_four_laser_ring_gets_its_own_campaign_numbers(tmp_path):
    """Another layout on the same draws: the campaign of its scenario file gives the evaluation's counts."""
    tol = _tol(runs=20)
    params = dict(cross_params(), rotation_deg=60.0, radius=0.13, aspect=0.8)
    ev = evaluate_layout(tol, params, "success")
    sc_file = _yaml(tmp_path / "sc.yaml", scenario_yaml(layout_scenario(tol.base_scenario(), params)))
    spec = dc.replace(tol.campaign_specs(tol.base_scenario())[0], scenario=str(sc_file), route="batched")
    g = run_campaign(spec.validate(), tmp_path / "c", progress=False, figures=False)["groups"][0]
    assert (ev.converged, ev.reasons) == (g["converged"], g["reasons"])


def _outputs(out) -> dict:
    return {name: (out / name).read_bytes() for name in OUTPUTS if (out / name).exists()}


def test_a_rerun_evaluates_nothing_and_writes_the_same_outputs(tmp_path):
    tol = _tol()
    first = run_design(tol, "success", tmp_path / "d", budget=8)
    files = _outputs(tmp_path / "d")
    journal = (tmp_path / "d" / JOURNAL).read_bytes()
    again = run_design(tol, "success", tmp_path / "d", budget=8)
    assert first["new_evaluations"] == len(journal.splitlines()) > 0 and again["new_evaluations"] == 0
    assert _outputs(tmp_path / "d") == files and set(files) == set(OUTPUTS)
    assert (tmp_path / "d" / JOURNAL).read_bytes() == journal
    rows = json.loads(files["ranking.json"])
    assert [r["objective"] for r in rows] == sorted(r["objective"] for r in rows)
    assert any(r["params"] == cross_params() for r in rows)  # x0: the search starts from the cross


def test_a_journal_cut_by_an_interruption_loses_only_its_last_evaluation(tmp_path):
    """The journal's last line cut in the middle (a run killed while writing it): the rerun skips that line, evaluates
    that layout again and only it, and ranks as the uninterrupted search did."""
    tol = _tol()
    run_design(tol, "success", tmp_path / "d", budget=8, verify_drake=False)
    ranking = (tmp_path / "d" / "ranking.csv").read_bytes()
    path = tmp_path / "d" / JOURNAL
    lines = path.read_bytes().splitlines(keepends=True)
    path.write_bytes(b"".join(lines[:-1]) + lines[-1][: len(lines[-1]) // 2])
    again = run_design(tol, "success", tmp_path / "d", budget=8, verify_drake=False)
    assert again["new_evaluations"] == 1
    assert (tmp_path / "d" / "ranking.csv").read_bytes() == ranking


def test_two_dask_workers_give_the_in_process_ranking(tmp_path):
    tol = _tol()
    run_design(tol, "success", tmp_path / "here", budget=8, verify_drake=False)
    run_design(tol, "success", tmp_path / "dask", budget=8, workers=2, verify_drake=False)
    assert (tmp_path / "dask" / "ranking.csv").read_bytes() == (tmp_path / "here" / "ranking.csv").read_bytes()


def test_the_best_sensor_file_runs_in_simulate(tmp_path):
    tol = _tol(bounds=DesignBounds(n_lasers=[4, 4], central=[0, 0], rotation_deg=[30.0, 30.0]))
    run_design(tol, "success", tmp_path / "d", budget=4, verify_drake=False)
    sensor = load_sensor_file(tmp_path / "d" / "best_sensor.yaml")
    assert sensor.model == "cross" and sensor.cross is not None and sensor.cross.layout is not None
    best = json.loads((tmp_path / "d" / "design.json").read_text())["best"]["params"]
    expect = ring_layout(4, best["radius"], aspect=best["aspect"], rotation_deg=30.0, slant_deg=best["slant_deg"])
    np.testing.assert_allclose(sensor.cross.layout.p_LO(), expect.p_LO(), atol=1e-15)
    d = tmp_path / "d"
    for flag, name in (("--sensor", "best_sensor.yaml"), ("--layout", "best_layout.yaml")):
        out = tmp_path / flag.strip("-")
        argv = ["simulate", "--scenario", "ideal", "--features", "points", flag, str(d / name), "--duration", "1"]
        assert main([*argv, "--no-plots", "--out", str(out)]) in (0, 1)  # 1 s: converged or not, the run completes
        assert json.loads((out / "summary.json").read_text())["complete"] is True


def test_the_margin_is_the_worst_direct_route_margin_over_the_draws():
    """The batched margin of a 5-laser ring against stability.direct_sigma draw by draw (no direction errors: the
    scalar route's StabilityConfig has none)."""
    from ptp_drake.stability import StabilityConfig, direct_sigma

    tol = _tol(runs=6, direction_deg=0.0, features="points")
    params = dict(cross_params(), n_lasers=5, radius=0.12)
    ev = evaluate_layout(tol, params, "margin")
    sc = layout_scenario(tol.base_scenario(), params)
    draws = draw_runs(tol.campaign_specs(tol.base_scenario())[0], range(6), sc)
    worst = min(
        min(
            np.real(
                direct_sigma(
                    StabilityConfig(
                        features="points", depth=sc.depth, baseline=0.12, layout=sc.cross.layout,
                        translation=list(draws.translation[i]), rotation_deg=list(draws.rpy_deg[i]),
                        intrinsics_error=list(draws.intrinsics_error[i]),
                    )
                ).sigma
            )
        )
        for i in range(6)
    )  # fmt: skip
    assert ev.margin == pytest.approx(worst, rel=1e-9) and ev.margin > 0


def test_a_curvature_range_splits_the_runs_between_spheres_each_as_its_campaign(tmp_path):
    """surface_radius [1, 2], 2 samples: runs 0-4 meet the 1 m sphere, runs 5-9 the 2 m one; a 10-run batched campaign
    of each sphere's scenario file gives the rows of its runs."""
    tol = _tol(runs=10, surface_radius=[1.0, 2.0], curvature_samples=2)
    ev = evaluate_layout(tol, cross_params(), "success")
    base = tol.base_scenario()
    total: dict = {}
    for (surface, n), spec in zip(tol.surfaces(base), tol.campaign_specs(base)):
        assert n == 5 and surface.kind == "sphere"
        sc = scenario_yaml(layout_scenario(base, cross_params(), surface))
        sc_file = _yaml(tmp_path / f"sc{surface.radius}.yaml", sc)
        spec = dc.replace(spec, scenario=str(sc_file), route="batched", runs=10)
        out = tmp_path / f"c{surface.radius}"
        run_campaign(spec.validate(), out, progress=False, figures=False)
        rows = read_rows(out / "runs.csv")
        for r in rows[:5] if surface.radius == 1.0 else rows[5:]:
            total[r["reason"]] = total.get(r["reason"], 0) + 1
    assert total == ev.reasons and ev.runs == 10

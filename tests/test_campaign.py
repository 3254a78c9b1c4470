"""Robustness campaigns: the batched route against the Drake diagram, Dask execution, resume, bad input."""

import contextlib
import csv
import json
import math
import socket
import time

import numpy as np
import pytest

from ptp_drake.campaign.batched import simulate_batch
from ptp_drake.campaign.drake_route import simulate_drake
from ptp_drake.campaign.replay import replay_run
from ptp_drake.campaign.run import read_rows, run_campaign
from ptp_drake.campaign.spec import CampaignSpec, draw_runs
from ptp_drake.campaign.stats import wilson_interval
from ptp_drake.cli.main import main
from ptp_drake.errors import ConfigError, ServoTermination
from ptp_drake.features import FEATURE_SETS, FeatureContext, make_feature_set
from ptp_drake.geometry import intersect_plane, intersect_plane_batch

BATCHED_SETS = [name for name, cls in FEATURE_SETS.items() if cls.batched]

#: Deviations of the order of the paper's misalignment (Section 5.1.2) around the scenario's cross.
DEVIATIONS = dict(
    translation_std=0.03, rotation_std=8.0, direction_std=0.3, intrinsics_std=0.03, max_tilt=35.0, distance=[0.8, 1.3]
)


def _spec(**kw) -> CampaignSpec:
    args = dict(features=["corrected"], scenario="misaligned", runs=20, seed=7, noise=0.0, workers=0, **DEVIATIONS)
    args.update(kw)
    return CampaignSpec(**args).validate()


def _compare(spec: CampaignSpec, features: str, runs) -> list:
    base = spec.base_scenario()
    draws = draw_runs(spec, runs, base)
    b = simulate_batch(base, features, "constant", draws)
    d = simulate_drake(base, features, "constant", draws)
    return list(zip(b.reason, d.reason, b.final_error_ratio, d.final_error_ratio, b.t_end, d.t_end))


def test_batched_rows_replayed_through_drake_noise_free():
    """7 random noise-free rows per batched set and 15 more: same end reason and t_end, ||e(T)||/||e(0)|| within 1e-6 relative."""
    rng = np.random.default_rng(2024)
    cases = []
    # 35 rows on the misaligned sensor (no image bounds), 15 on the ideal one with image bounds and wide tilts.
    for i, f in enumerate(BATCHED_SETS):
        runs = rng.choice(1000, 7, replace=False)
        cases += _compare(_spec(features=[f]), f, runs)
    ideal = _spec(
        scenario="ideal",
        translation_std=0.005,
        rotation_std=1.0,
        intrinsics_std=0.005,
        max_tilt=50.0,
        distance=[0.5, 1.0],
    )
    cases += _compare(ideal, "corrected", rng.choice(1000, 8, replace=False))
    cases += _compare(ideal, "points", rng.choice(1000, 7, replace=False))
    assert len(cases) == 7 * len(BATCHED_SETS) + 15
    reasons = {c[1] for c in cases}
    assert {"converged", "time_limit", "laser_missed_plane", "spot_left_image"} <= reasons, reasons
    for rb, rd, qb, qd, tb, td in cases:
        assert rb == rd
        assert tb == pytest.approx(td, abs=1e-12)
        if math.isnan(qd):
            assert math.isnan(qb)
        else:
            assert abs(qb / qd - 1.0) < 1e-6


def _rates_agree(spec, features, runs):
    base = spec.base_scenario()
    draws = draw_runs(spec, range(runs), base)
    b = simulate_batch(base, features, "constant", draws)
    d = simulate_drake(base, features, "constant", draws)
    kb, kd = int(np.sum(b.reason == "converged")), int(np.sum(d.reason == "converged"))
    lo_b, hi_b = wilson_interval(kb, runs)
    lo_d, hi_d = wilson_interval(kd, runs)
    print(f"{runs} noisy runs: batched {kb} converged [{lo_b:.3f}, {hi_b:.3f}], drake {kd} [{lo_d:.3f}, {hi_d:.3f}]")
    assert lo_b <= kd / runs <= hi_b and lo_d <= kb / runs <= hi_d, (kb, kd)
    return kb, kd


def test_noisy_success_rates_agree_small():
    """With 0.5 px noise (numpy stream vs Drake's RandomSource), 60 runs: each rate inside the other's interval."""
    kb, kd = _rates_agree(_spec(features=["points"], noise=0.5), "points", 60)
    assert 0 < kd < 60  # an informative rate


@pytest.mark.slow
def test_noisy_success_rates_agree_500():
    """Agreement in distribution: 500 noisy runs per route, each success rate inside the other's Wilson 95 % interval."""
    kb, kd = _rates_agree(_spec(features=["points"], noise=0.5), "points", 500)
    assert 0 < kd < 500


def test_value_batch_matches_scalar_values():
    """FeatureSet.value_batch row by row against value (and its singular check) on random images."""
    rng = np.random.default_rng(3)
    x_star = np.array([[0.0, 0.25], [-0.25, 0.0], [0.0, -0.25], [0.25, 0.0]])
    xs = x_star + 0.05 * rng.standard_normal((40, 4, 2))
    xs[0, 0, 1] = 1e-8  # y1 ~ 0: decoupled singular
    xs[1] = xs[1][[0, 3, 2, 1]]  # clockwise polygon: area-angles singular
    stars = x_star + 0.02 * rng.standard_normal((40, 4, 2))
    for name in BATCHED_SETS:
        fs = make_feature_set(name)
        s, sing = fs.value_batch(xs, fs.prepare(FeatureContext(0.15, 0.6, x_star=stars)))
        for i in range(len(xs)):
            try:
                ref = fs.value(xs[i], fs.prepare(FeatureContext(0.15, 0.6, x_star=stars[i])))
            except ServoTermination as exc:
                assert exc.reason == "singular_features" and sing[i], (name, i)
                continue
            assert not sing[i]
            np.testing.assert_allclose(s[i], ref, rtol=1e-13, atol=1e-13)
        if name in ("area-angles", "decoupled"):  # the corrected features take the inverses of other points
            assert sing.any()


def test_intersect_plane_batch_matches_intersect_plane():
    rng = np.random.default_rng(5)
    N = 30
    n = rng.standard_normal((N, 3)) + [0, 0, 2.0]
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    D = -rng.uniform(-0.2, 1.0, N)
    p_CO = 0.1 * rng.standard_normal((N, 4, 3))
    u = rng.standard_normal((N, 4, 3)) * 0.3 + [0, 0, 1.0]
    u /= np.linalg.norm(u, axis=2, keepdims=True)
    p, reach = intersect_plane_batch(n, D, p_CO, u)
    assert 0 < reach.sum() < N
    for i in range(N):
        try:
            ref = intersect_plane(n[i], D[i], p_CO[i], u[i])
        except ServoTermination:
            assert not reach[i]
            continue
        assert reach[i]
        np.testing.assert_allclose(p[i], ref, rtol=1e-14, atol=1e-15)


def test_draws_depend_on_seed_and_run_only():
    spec = _spec()
    a = draw_runs(spec, range(12))
    b = draw_runs(spec, [7, 3])
    for name in ("translation", "rpy_deg", "direction_deg", "intrinsics_error", "tilt_deg", "distance", "seed"):
        np.testing.assert_array_equal(getattr(a, name)[[7, 3]], getattr(b, name))
    c = draw_runs(_spec(seed=8), [7])
    assert not np.array_equal(a.translation[7], c.translation[0])


def test_wilson_interval_closed_form():
    z = 1.959963984540054
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(z * z / (10 + z * z), rel=1e-12)
    lo, hi = wilson_interval(10, 10)
    assert hi == pytest.approx(1.0, rel=1e-15) and lo == pytest.approx(10 / (10 + z * z), rel=1e-12)


def _cli(out, *extra) -> list:
    args = ["campaign", "--features", "corrected", "points", "--law", "constant", "--scenario", "misaligned"]
    args += ["--runs", "30", "--seed", "11", "--translation-std", "0.03", "--rotation-std", "8", "--noise", "0.5"]
    args += ["--max-tilt", "35", "--distance", "0.8", "1.3", "--duration", "8", "--chunk-size", "8", "--quiet"]
    args += ["--no-figures", "--out", str(out), *extra]
    assert main(args) == 0
    return read_rows(out / "runs.csv")


def test_rows_do_not_depend_on_chunking_or_route_order(tmp_path):
    a = _cli(tmp_path / "a", "--workers", "0")
    b = _cli(tmp_path / "b", "--workers", "0", "--chunk-size", "500")
    assert a == b and len(a) == 60
    s = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert [g["route"] for g in s["groups"]] == ["batched", "batched"]
    for g in s["groups"]:
        assert g["runs"] == 30 and sum(g["reasons"].values()) == 30
        lo, hi = g["success_rate_wilson95"]
        assert lo <= g["success_rate"] <= hi


def test_local_cluster_two_workers_via_scheduler(tmp_path):
    """A LocalCluster with two worker processes on 127.0.0.1: --scheduler gives the in-process rows."""
    from distributed import LocalCluster

    ref = _cli(tmp_path / "ref", "--workers", "0")
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        rows = _cli(tmp_path / "dask", "--scheduler", cluster.scheduler_address)
    assert rows == ref
    info = json.loads((tmp_path / "dask" / "summary.json").read_text())["execution"]
    assert info["executor"] == "scheduler" and info["workers"] == 2


class _Interrupt(RuntimeError):
    pass


def test_interrupted_and_resumed_campaign_gives_the_uninterrupted_rows(tmp_path):
    spec = _spec(features=["corrected", "decoupled"], runs=40, chunk_size=6, noise=0.5, duration=6.0)
    run_campaign(spec, tmp_path / "full", progress=False, figures=False)
    first, second = [], []

    def stop_after_three(res):
        first.append(res.key)
        if len(first) == 3:
            raise _Interrupt

    with pytest.raises(_Interrupt):
        run_campaign(spec, tmp_path / "cut", progress=False, figures=False, on_chunk=stop_after_three)
    assert not (tmp_path / "cut" / "runs.csv").exists()
    with pytest.raises(ConfigError, match="--resume"):
        run_campaign(spec, tmp_path / "cut", progress=False, figures=False)
    run_campaign(
        spec, tmp_path / "cut", resume=True, progress=False, figures=False, on_chunk=lambda r: second.append(r.key)
    )
    assert not set(first) & set(second) and len(first) + len(second) == 14  # 2 x ceil(40 / 6) chunks
    assert (tmp_path / "cut" / "runs.csv").read_text() == (tmp_path / "full" / "runs.csv").read_text()
    with pytest.raises(ConfigError, match="runs"):
        run_campaign(_spec(features=["corrected", "decoupled"], runs=41), tmp_path / "cut", resume=True)


def test_yaml_config_gives_the_command_line_rows(tmp_path):
    ref = _cli(tmp_path / "ref", "--workers", "0")
    cfg = tmp_path / "c.yaml"
    cfg.write_text(
        "features: [corrected, points]\nlaws: [constant]\nscenario: misaligned\nruns: 30\nseed: 11\n"
        "translation_std: 0.03\nrotation_std: 8\nnoise: 0.5\nmax_tilt: 35\ndistance: [0.8, 1.3]\nduration: 8\n"
        "workers: 0\n"
    )
    out = tmp_path / "y"
    assert main(["campaign", "--config", str(cfg), "--quiet", "--no-figures", "--out", str(out)]) == 0
    assert read_rows(out / "runs.csv") == ref


def test_replay_prints_both_results(tmp_path, capsys):
    out = tmp_path / "c"
    spec = _spec(features=["corrected", "plane"], runs=3, duration=4.0)
    summary = run_campaign(spec, out, progress=False)
    assert [g["route"] for g in summary["groups"]] == ["batched", "drake"]
    assert (out / "success_vs_parameters.png").is_file() and (out / "domain_of_attraction.png").is_file()
    capsys.readouterr()
    assert main(["campaign", "--replay", str(out), "--run", "2"]) == 0
    text = capsys.readouterr().out
    assert "campaign (batched)" in text and "campaign (drake)" in text and text.count("drake replay") == 2
    rows = {r["features"]: r for r in read_rows(out / "runs.csv") if r["run"] == "2"}
    assert f"{rows['corrected']['reason']}, ||e(T)||/||e(0)|| = " in text
    for r in replay_run(out, 2):  # noise-free: the Drake replay gives the stored outcome
        assert r["drake"]["reason"] == r["stored"]["reason"]
        assert r["drake"]["final_error_ratio"] == pytest.approx(r["stored"]["final_error_ratio"], rel=1e-6)
    with open(out / "runs.csv") as f:
        assert "nan" not in f.read().lower()
    # --replay --out: each row as a run.yaml that simulate --config runs again, to the same stored outcome
    rows_out = tmp_path / "rows"
    assert main(["campaign", "--replay", str(out), "--run", "2", "--out", str(rows_out)]) == 0
    assert "run file: " in capsys.readouterr().out
    for f in ("corrected", "plane"):
        again = tmp_path / f"again_{f}"
        main(["simulate", "--config", str(rows_out / f"{f}_constant" / "run.yaml"), "--no-plots", "--out", str(again)])
        s = json.loads((again / "summary.json").read_text())
        assert s["reason"] == rows[f]["reason"]
        ratio = s["final_error_norm"] / s["initial_error_norm"]
        assert ratio == pytest.approx(float(rows[f]["final_error_ratio"]), rel=1e-6)
        replayed = json.loads((rows_out / f"{f}_constant" / "summary.json").read_text())
        assert replayed["final_error_norm"] == s["final_error_norm"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize(
    "extra, match",
    [
        (["--translation-std", "-0.01"], "translation-std"),
        (["--rotation-std", "-1"], "rotation-std"),
        (["--noise", "-0.5"], "noise"),
        (["--runs", "0"], "runs"),
        (["--runs", "-3"], "runs"),
        (["--distance", "1.2", "0.8"], "distance"),
        (["--max-tilt", "95"], "max-tilt"),
        (["--drop-rate", "1.5"], "drop_rate"),
        (["--latency", "-1"], "latency_frames"),
        (["--features", "plane", "--route", "batched"], "batched route does not support plane"),
    ],
)
def test_bad_input_exit_2(tmp_path, capsys, extra, match):
    args = ["campaign", "--runs", "5", "--out", str(tmp_path / "o"), "--quiet", "--workers", "0", *extra]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert match in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("out", ["", "/proc/ptp-drake-campaign", "FILE"])
def test_bad_output_location_exit_2(tmp_path, capsys, out):
    """--out "" (the current directory), under /proc, or an existing file: exit 2, nothing written."""
    if out == "FILE":
        out = str(tmp_path / "f")
        (tmp_path / "f").write_text("x")
    with pytest.raises(SystemExit) if out == "" else contextlib.nullcontext():
        assert main(["campaign", "--runs", "2", "--out", out, "--quiet", "--workers", "0"]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == (["f"] if out.endswith("/f") else [])


def test_unknown_yaml_field_is_bad_input(tmp_path, capsys):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("features: [corrected]\nruns: 5\nrotation_stdev: 3\n")
    assert main(["campaign", "--config", str(cfg), "--out", str(tmp_path / "o")]) == 2
    assert "rotation_stdev" in capsys.readouterr().err


def test_unreachable_scheduler_is_bad_input(tmp_path, capsys):
    t0 = time.monotonic()
    address = f"tcp://127.0.0.1:{_free_port()}"
    assert main(["campaign", "--runs", "5", "--scheduler", address, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "cannot reach the Dask scheduler" in err and address in err
    assert time.monotonic() - t0 < 20  # a bounded wait (3 s connect timeout), not a hang
    assert not (tmp_path / "o").exists()


def test_runs_csv_columns(tmp_path):
    rows = _cli(tmp_path / "a", "--workers", "0")
    with open(tmp_path / "a" / "runs.csv") as f:
        header = next(csv.reader(f))
    required = "run,features,law,tx,ty,tz,roll,pitch,yaw,ku,kv,u0,v0,tilt_x,tilt_y,distance,seed,reason,converged"
    assert set(required.split(",") + ["final_error_ratio", "t_end"]) <= set(header)
    assert {r["reason"] for r in rows} <= {"converged", "time_limit", "diverged", "laser_missed_plane"}


def test_batched_current_law_of_the_decoupled_sets_matches_drake():
    """The current law (eqs. 122-125 in e) on the batched route: 12 noise-free rows replayed through Drake."""
    rng = np.random.default_rng(11)
    for f in ("decoupled", "corrected"):
        spec = _spec(features=[f], laws=["current"])
        base = spec.base_scenario()
        draws = draw_runs(spec, rng.choice(1000, 6, replace=False), base)
        b = simulate_batch(base, f, "current", draws)
        d = simulate_drake(base, f, "current", draws)
        assert list(b.reason) == list(d.reason)
        np.testing.assert_allclose(b.final_error_ratio, d.final_error_ratio, rtol=1e-6)
        np.testing.assert_allclose(b.t_end, d.t_end, atol=1e-12)


def test_cli_resume_with_out_alone_redoes_only_missing_chunks(tmp_path):
    d = tmp_path / "a"
    _cli(d, "--workers", "0")
    full = (d / "runs.csv").read_text()
    chunks = sorted((d / "chunks").glob("*.json"))
    assert len(chunks) == 8  # 2 groups x ceil(30 / 8)
    lost = chunks[3]
    lost.unlink()  # as if the run had stopped before this chunk came back
    (d / "runs.csv").unlink()
    kept = {p: p.stat().st_mtime_ns for p in (d / "chunks").glob("*.csv") if p.stem != lost.stem}
    assert main(["campaign", "--resume", "--out", str(d), "--workers", "0", "--quiet", "--no-figures"]) == 0
    assert (d / "runs.csv").read_text() == full
    assert all(p.stat().st_mtime_ns == t for p, t in kept.items())


@pytest.mark.slow
def test_report_section_counts_its_runs_csv(tmp_path, monkeypatch):
    """The report's campaign section: its table numbers recounted from campaign/runs.csv, same seed same data."""
    from ptp_drake.report import campaign as rc
    from ptp_drake.report.config import ReproduceConfig

    monkeypatch.setattr(rc, "QUICK_RUNS", 12)
    cfg = ReproduceConfig(out=tmp_path / "r", quick=True, seed=3)
    sec = rc.campaign_section(cfg)
    rows = read_rows(tmp_path / "r" / "campaign" / "runs.csv")
    assert [g["features"] for g in sec.data["groups"]] == BATCHED_SETS
    for g in sec.data["groups"]:
        mine = [r for r in rows if r["features"] == g["features"]]
        assert g["runs"] == len(mine) == 12
        assert g["converged"] == sum(r["reason"] == "converged" for r in mine)
        assert g["success_rate_wilson95"] == list(wilson_interval(g["converged"], 12))
    for f in sec.figures:
        assert (tmp_path / "r" / f.file).read_bytes()[:4] == b"\x89PNG"
    assert rc.campaign_section(cfg).data == sec.data


def test_faults_are_campaign_fields_on_both_routes(tmp_path):
    """Image latency and lost frames (Scenario.faults) apply to every run: latency rows replayed through Drake
    exactly; with lost frames (numpy's stream vs Drake's RandomSource) the success rates agree."""
    for f in ("corrected", "points"):
        spec = _spec(features=[f], latency_frames=3, duration=12.0)
        base = spec.base_scenario()
        draws = draw_runs(spec, range(6), base)
        b, d = simulate_batch(base, f, "constant", draws), simulate_drake(base, f, "constant", draws)
        assert list(b.reason) == list(d.reason)
        np.testing.assert_allclose(b.final_error_ratio, d.final_error_ratio, rtol=1e-6)
    _rates_agree(_spec(features=["points"], drop_rate=0.3, latency_frames=2, duration=20.0), "points", 40)
    spec = _spec(features=["corrected"], runs=4, duration=3.0, latency_frames=2, drop_rate=0.2)
    summary = run_campaign(spec, tmp_path / "f", progress=False, figures=False)
    assert summary["groups"][0]["route"] == "batched"
    rows = read_rows(tmp_path / "f" / "runs.csv")
    assert {(r["latency_frames"], r["drop_rate"]) for r in rows} == {("2", "0.2")}


def test_rendered_sensing_is_a_campaign_field_on_the_drake_route(tmp_path, capsys):
    spec = CampaignSpec(features=["corrected"], runs=2, duration=1.0, sensing="rendered", workers=0).validate()
    summary = run_campaign(spec, tmp_path / "r", progress=False, figures=False)
    assert summary["groups"][0]["route"] == "drake"
    rows = read_rows(tmp_path / "r" / "runs.csv")
    assert [r["sensing"] for r in rows] == ["rendered", "rendered"] and all(r["steps"] == "25" for r in rows)
    args = ["campaign", "--runs", "2", "--sensing", "rendered", "--route", "batched", "--workers", "0"]
    assert main([*args, "--out", str(tmp_path / "b")]) == 2
    assert "sensing rendered" in capsys.readouterr().err

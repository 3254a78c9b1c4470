"""Faults in the loop: exact latency, lost frames, the sampled-loop stability with latency."""

import json

import numpy as np
import pytest
from pydrake.systems.primitives import Linearize

from ptp_drake.cli import main
from ptp_drake.config import load_scenario
from ptp_drake.faults.stability import (
    _discrete_loop,
    closed_form_gain_bound,
    delayed_roots,
    direct_sampled_latency,
    discrete_linearization,
    linearized_sampled_latency,
    max_stable_gain_delayed,
)
from ptp_drake.features import FEATURE_SETS
from ptp_drake.simulate import simulate
from ptp_drake.stability import StabilityConfig, linearized_sampled

T = 0.04
MISALIGNED = dict(translation=(0.04, 0.10, 0.09), rotation_deg=(-15.0, 9.0, 12.0))


def match_distance(a, b) -> float:
    """Largest distance between the roots of ``a`` and ``b`` paired greedily (repeated roots sort unstably)."""
    left = list(np.asarray(b, complex))
    worst = 0.0
    for z in np.asarray(a, complex):
        i = int(np.argmin([abs(z - w) for w in left]))
        worst = max(worst, abs(z - left.pop(i)))
    return worst


def _quiet(name="ideal", duration=3.0, **faults):
    sc = load_scenario(name)
    sc.duration, sc.pixel_noise_std = duration, 0.0
    for k, v in faults.items():
        setattr(sc.faults, k, v)
    return sc


def _gain_matrix(run):
    """G with v_k = G e_k, fitted on a run without faults (the constant law is linear in e)."""
    G, *_ = np.linalg.lstsq(run.e, run.v, rcond=None)
    assert np.abs(run.e @ G - run.v).max() < 1e-12 * np.abs(run.v).max()
    return G


@pytest.mark.parametrize(
    "plant, discrete",
    [("camera", True), ("camera", False), ("arm", None)],
    ids=["discrete-camera", "mixed-camera", "kinematic-arm"],
)
@pytest.mark.parametrize("latency", [1, 3])
def test_latency_applies_the_command_of_the_image_n_periods_ago(plant, discrete, latency):
    kw = dict(plant=plant) if plant == "arm" else dict(discrete_camera=discrete)
    G = _gain_matrix(simulate(_quiet(), "corrected", **kw))
    run = simulate(_quiet(latency_frames=latency), "corrected", **kw)
    scale = np.abs(run.v).max()
    assert len(run.t) == 75 and np.all(run.v[:latency] == 0.0)  # nothing processed yet
    assert np.abs(run.v[latency:] - run.e[:-latency] @ G).max() < 1e-12 * scale
    assert np.abs(run.v[latency:] - run.e[latency:] @ G).max() > 1e-3 * scale  # not the current image


@pytest.mark.parametrize("plant", ["camera", "arm"])
def test_a_lost_frame_keeps_the_last_command(plant):
    """The controller applies the law to the last received image: a lost frame repeats the last command."""
    P = 0.3
    G = _gain_matrix(simulate(_quiet(), "corrected", plant=plant))
    run = simulate(_quiet(duration=8.0, drop_rate=P), "corrected", plant=plant)
    assert np.abs(run.v - run.e @ G).max() < 1e-12 * np.abs(run.v).max()  # the law of the received image
    held = np.all(run.v[1:] == run.v[:-1], axis=1)  # a moving noise-free loop never repeats a new command
    n = len(held)
    assert abs(held.mean() - P) < 4 * np.sqrt(P * (1 - P) / n)  # binomial, 4 sigma
    assert np.array_equal(held, np.all(run.e[1:] == run.e[:-1], axis=1))  # the image was the last one
    f = run.summary()["faults"]
    assert f["drop_rate"] == P and abs(f["dropped_frames"] / f["frames"] - P) < 4 * np.sqrt(P * (1 - P) / n)
    again = simulate(_quiet(duration=8.0, drop_rate=P), "corrected", plant=plant)
    sc = _quiet(duration=8.0, drop_rate=P)
    sc.seed = 7
    other = simulate(sc, "corrected", plant=plant)
    assert np.array_equal(again.v, run.v) and not np.array_equal(other.v, run.v)  # seeded


def test_discrete_linearization_is_drakes_linearize_without_latency():
    cfg = StabilityConfig(features="corrected", period=T, **MISALIGNED)
    diagram, ctx, _, _ = _discrete_loop(cfg, 0, cfg.gain)
    A, period = discrete_linearization(diagram, ctx)
    lin = Linearize(diagram, ctx, equilibrium_check_tolerance=1e-9)
    assert period == lin.time_period() == T and np.abs(A - lin.A()).max() < 1e-13


@pytest.mark.parametrize("features", list(FEATURE_SETS))
def test_latency_routes_agree_for_every_feature_set(features):
    for law in ("constant", "current"):
        cfg = StabilityConfig(features=features, law=law, period=T, **MISALIGNED)
        sigma = linearized_sampled(cfg).sigma
        for latency in (0, 1, 2, 3):
            a = linearized_sampled_latency(cfg, latency)
            b = direct_sampled_latency(cfg, latency)
            assert len(a.z) == 3 * (latency + 1) and match_distance(a.z, b.z) < 1e-8
            assert match_distance(a.z, delayed_roots(sigma, cfg.gain, T, latency)) < 1e-8
            assert a.max_stable_gain == pytest.approx(b.max_stable_gain, rel=1e-7)
            assert a.stable == b.stable is True and a.extra["latency_frames"] == latency


@pytest.mark.parametrize("latency", [0, 1, 2, 3])
def test_max_stable_gain_with_latency_has_the_closed_form_for_real_sigma(latency):
    """sigma = 1 (ideal sensor): lambda* T = 2 sin(pi / (2 (2N + 1))): 2, 1, 0.618, 0.445."""
    expected = closed_form_gain_bound(latency) / T
    assert closed_form_gain_bound(2) == pytest.approx((np.sqrt(5) - 1) / 2, rel=1e-12)
    assert max_stable_gain_delayed([1.0, 1.0, 1.0], T, latency) == pytest.approx(expected, rel=1e-8)
    got = linearized_sampled_latency(StabilityConfig(features="corrected", period=T), latency)
    assert got.max_stable_gain == pytest.approx(expected, rel=1e-8)


@pytest.mark.parametrize("latency", [1, 2])
def test_max_stable_gain_with_latency_against_simulation(latency):
    """0.99 x the predicted gain decays, 1.01 x grows (started near the goal, noise-free)."""
    cfg = StabilityConfig(features="corrected", period=T)
    lam = linearized_sampled_latency(cfg, latency).max_stable_gain
    ratios = {}
    for k in (0.99, 1.01):
        sc = _quiet(duration=30.0, latency_frames=latency)
        sc.initial_distance, sc.initial_tilt_deg, sc.gain = 0.61, [-1.0, 0.5], k * lam
        r = simulate(sc, "corrected")
        en = np.linalg.norm(r.e, axis=1)
        ratios[k] = (r.reason, en[-1] / en[0], en.max() / en[0])
    assert ratios[0.99][0] != "spot_left_image" and ratios[0.99][1] < 0.2 and ratios[0.99][2] < 1.5
    assert ratios[1.01][0] in ("diverged", "spot_left_image") and ratios[1.01][2] > 3.0


@pytest.mark.parametrize("features", ["corrected", "area-angles", "plane"])
def test_robust_features_converge_with_latency_and_lost_frames(features):
    """Must show: lambda = 0.12, 2 frames of latency, 20 % of frames lost, `misaligned` (with its noise)."""
    sc = load_scenario("misaligned")
    sc.faults.latency_frames, sc.faults.drop_rate = 2, 0.2
    r = simulate(sc, features)
    assert r.converged and r.summary()["faults"]["latency_frames"] == 2


def test_faults_on_the_arm_and_in_summary_json(tmp_path):
    out = tmp_path / "o"
    argv = ["simulate", "--plant", "arm", "--scenario", "coarse", "--latency", "2", "--drop-rate", "0.2"]
    assert main([*argv, "--no-plots", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["plant"] == "arm" and s["faults"]["latency_frames"] == 2 and s["faults"]["drop_rate"] == 0.2
    assert 0.1 < s["faults"]["dropped_frames"] / s["faults"]["frames"] < 0.3


def test_cli_stability_latency(capsys):
    assert main(["stability", "--features", "corrected", "--period", "0.04", "--latency", "2", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["latency_frames"] == 2 and len(d["z"]) == 9 and d["stable"] is True
    assert d["max_stable_gain"] == pytest.approx(2 * np.sin(np.pi / 10) / 0.04, rel=1e-8)
    assert main(["stability", "--features", "corrected", "--period", "0.04", "--latency", "2", "--gain", "16"]) == 0
    assert "NOT locally stable" in capsys.readouterr().out


@pytest.mark.parametrize("period", [1e-6, 100.0])
def test_latency_analysis_at_any_period(period):
    """The analysis is not a simulation: no run-length bound on T (max gain scales as 1 / T)."""
    cfg = StabilityConfig(features="corrected", period=period)
    got = linearized_sampled_latency(cfg, 1)
    assert got.max_stable_gain == pytest.approx(closed_form_gain_bound(1) / period, rel=1e-8)
    assert linearized_sampled(cfg).max_stable_gain == pytest.approx(2 / period, rel=1e-8)

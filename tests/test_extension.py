"""The feature set is the only extension point: a toy set defined here alone reaches simulate, stability,
the maps and the report.

The toy set is s_toy = 2 s of the decoupled features (eq. 115), written against the generic interface only
(its interaction matrix comes from the base class, ds/dx composed with eq. 18, not from eq. 116). Scaling
the features scales L* and e by 2, so M(e*) and the constant-law twist are those of ``decoupled``: the
toy's sigma equals decoupled's and its simulated e(t) is exactly twice decoupled's. Those are the
independent numbers the test asserts.
"""

import json

import numpy as np
import pytest

from ptp_drake.cli import main
from ptp_drake.config import load_scenario
from ptp_drake.features import (
    FEATURE_SETS,
    DecoupledFeatures,
    FeatureSet,
    make_feature_set,
    register_feature_set,
    unregister_feature_set,
)
from ptp_drake.maps import STABLE, translation_map
from ptp_drake.simulate import simulate
from ptp_drake.stability import StabilityConfig, direct_sigma, direct_sigma_batch, linearized_sigma

TOY = "toy-twice-decoupled"


class TwiceDecoupled(FeatureSet):
    """Toy: s = 2 (1/y1 - 1/y3, 1/y1 + 1/y3, 1/x2 + 1/x4)."""

    name = TOY
    label = "2 s (toy, eq. 115 doubled)"
    _base = DecoupledFeatures()

    def value(self, x, ctx):
        """Twice eq. 115."""
        return 2.0 * self._base.value(x, ctx)

    def jacobian(self, x, ctx):
        """Twice the decoupled ds/dx."""
        return 2.0 * self._base.jacobian(x, ctx)


@pytest.fixture
def toy():
    register_feature_set(TwiceDecoupled)
    yield TOY
    unregister_feature_set(TOY)


MISALIGNED = dict(translation=(0.02, -0.03, 0.01), rotation_deg=(4.0, -6.0, 9.0))


def test_toy_is_registered_and_removed(toy):
    assert toy in FEATURE_SETS and make_feature_set(toy).symbol == toy
    unregister_feature_set(toy)
    assert toy not in FEATURE_SETS
    register_feature_set(TwiceDecoupled)


def test_stability_of_the_toy_equals_decoupled(toy):
    for route in (direct_sigma, linearized_sigma):
        got = route(StabilityConfig(toy, **MISALIGNED)).sigma
        ref = route(StabilityConfig("decoupled", **MISALIGNED)).sigma
        np.testing.assert_allclose(got, ref, atol=1e-8)
    rc = main(["stability", "--features", toy, "--translation", "0.02", "-0.03", "0.01", "--json"])
    assert rc == 0


def test_stability_cli_prints_the_toy(toy, capsys):
    assert main(["stability", "--features", toy, "--rotation", "4", "-6", "9", "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    ref = direct_sigma(StabilityConfig("decoupled", rotation_deg=(4, -6, 9))).to_json()
    np.testing.assert_allclose(got["sigma"], ref["sigma"], atol=1e-8)


def test_simulated_error_of_the_toy_is_twice_decoupled(toy):
    sc = load_scenario("ideal")
    sc.pixel_noise_std = 0.0
    sc.duration = 6.0
    a, b = simulate(sc.validate(), toy, "constant"), simulate(sc.validate(), "decoupled", "constant")
    assert a.reason == b.reason and len(a.e) == len(b.e)
    np.testing.assert_allclose(a.e, 2.0 * b.e, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(a.v, b.v, rtol=1e-9, atol=1e-12)


def test_simulate_cli_runs_the_toy(toy, tmp_path):
    rc = main(["simulate", "--features", toy, "--duration", "2", "--no-plots", "--out", str(tmp_path)])
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert rc in (0, 1) and summary["features"] == toy


def test_maps_of_the_toy_equal_decoupled(toy, tmp_path):
    a, b = translation_map(toy, n=15), translation_map("decoupled", n=15)
    np.testing.assert_array_equal(a.status, b.status)
    assert a.predicted is None and np.any(a.status == STABLE)
    batch = direct_sigma_batch(toy, [[0.0, 0.0, 0.0], [0.2, 0.0, 0.0]], np.zeros((2, 3)))
    assert batch.stable.tolist() == [True, False]  # outside the square |t_x| < L of eq. 161
    rc = main(
        ["maps", "--out", str(tmp_path), "--features", toy, "--n", "9", "--angles", "7", "--no-global", "--quiet"]
    )
    assert rc == 0 and toy in json.loads((tmp_path / "maps_summary.json").read_text())["features"]


@pytest.mark.slow
def test_report_picks_up_the_toy(toy, tmp_path):
    assert main(["reproduce", "--quick", "--quiet", "--out", str(tmp_path)]) == 0
    results = json.loads((tmp_path / "results.json").read_text())
    toy_runs = [r for r in results["runs"] if r["features"] == toy]
    assert {(r["scenario"], r["law"]) for r in toy_runs} >= {("ideal", "constant"), ("ideal", "current")}
    (row,) = [r for r in results["table2"] if r["features"] == toy]
    assert row["ours"]["local"] == "✓" and row["paper"] == {}
    page = (tmp_path / "index.html").read_text()
    assert TwiceDecoupled.label in page

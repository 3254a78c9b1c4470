"""Property-based tests (Hypothesis): random valid configurations give finite outputs and agreeing
routes; random invalid ones raise ConfigError before any work."""

import dataclasses as dc
import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from test_interaction import L, ideal_ctx, true_interaction

from ptp_drake.config import load_scenario
from ptp_drake.errors import REASONS, ConfigError
from ptp_drake.faults.stability import direct_sampled_latency, linearized_sampled_latency
from ptp_drake.features import FEATURE_SETS, make_feature_set
from ptp_drake.geometry import intersect_plane, laser_rays_C, plane_from_tilt, reference_points_X0
from ptp_drake.interaction import spots_interaction
from ptp_drake.simulate import simulate
from ptp_drake.stability import NoEquilibriumError, StabilityConfig, direct_sigma, linearized_sigma

SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
features = st.sampled_from(list(FEATURE_SETS))
laws = st.sampled_from(["constant", "current"])


def floats(lo, hi):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


#: The documented ranges of the combined-errors column of Table 2: |t| < 0.5 L, +-20 deg, K in (0.7, 1.4).
sensor_errors = st.fixed_dictionaries(
    {
        "translation": st.tuples(floats(-0.5 * L, 0.5 * L), floats(-0.5 * L, 0.5 * L), floats(-0.05, 0.05)),
        "rotation_deg": st.tuples(floats(-20, 20), floats(-20, 20), floats(-20, 20)),
        "intrinsics_error": st.tuples(floats(0.7, 1.4), floats(0.7, 1.4), floats(-0.03, 0.03), floats(-0.03, 0.03)),
        "depth": floats(0.4, 1.0),
        "gain": floats(0.01, 1.0),
    }
)


def _sigma_or_none(route, cfg):
    try:
        return route(cfg)
    except NoEquilibriumError:
        return None


@SETTINGS
@given(name=features, law=laws, err=sensor_errors)
def test_the_two_stability_routes_agree(name, law, err):
    cfg = StabilityConfig(features=name, law=law, **err)
    a, b = _sigma_or_none(linearized_sigma, cfg), _sigma_or_none(direct_sigma, cfg)
    assert (a is None) == (b is None)  # both routes see the same equilibrium, or none
    assume(a is not None)
    assert np.all(np.isfinite(a.sigma)) and np.all(np.isfinite(a.A_eigenvalues))
    scale = max(1.0, float(np.abs(b.sigma).max()))
    assert np.abs(a.sigma - b.sigma).max() < 1e-7 * scale
    assert a.stable == b.stable
    json.dumps(a.to_json(), allow_nan=False)


@settings(max_examples=10, deadline=None)
@given(name=st.sampled_from(["corrected", "points", "area-angles"]), err=sensor_errors, latency=st.integers(1, 3))
def test_the_two_latency_routes_agree(name, err, latency):
    cfg = StabilityConfig(features=name, period=0.04, **err)
    a = _sigma_or_none(lambda c: linearized_sampled_latency(c, latency), cfg)
    assume(a is not None)
    b = direct_sampled_latency(cfg, latency)
    # the characteristic polynomials (well conditioned even where sigma is repeated and the roots are not)
    assert np.abs(np.poly(a.z) - np.poly(b.z)).max() < 1e-9 and a.stable == b.stable
    assert a.max_stable_gain == pytest.approx(b.max_stable_gain, rel=1e-6)


@SETTINGS
@given(
    rpy=st.tuples(floats(-15, 15), floats(-15, 15), floats(-15, 15)),
    t=st.tuples(floats(-0.05, 0.05), floats(-0.05, 0.05), floats(-0.05, 0.05)),
    dirs=st.lists(floats(-2, 2), min_size=8, max_size=8),
    tilt=st.tuples(floats(-25, 25), floats(-25, 25)),
    dist=floats(0.4, 1.3),
)
def test_point_interaction_eq18_equals_autodiff(rpy, t, dirs, tilt, dist):
    from pydrake.math import RollPitchYaw

    R = RollPitchYaw(np.radians(rpy)).ToRotationMatrix().matrix()
    p_CO, u_C = laser_rays_C(L, R, np.array(t), np.radians(np.reshape(dirs, (4, 2))))
    n, D = plane_from_tilt(*np.radians(tilt), dist)
    analytic = spots_interaction(reference_points_X0(p_CO, u_C), intersect_plane(n, D, p_CO, u_C), n)
    truth = true_interaction(lambda x: x.reshape(8), n, D, p_CO, u_C)
    np.testing.assert_allclose(analytic, truth, atol=1e-12, rtol=1e-9)


@SETTINGS
@given(name=features, tilt=st.tuples(floats(-25, 25), floats(-25, 25)), dist=floats(0.4, 1.3))
def test_ideal_model_interaction_equals_autodiff(name, tilt, dist):
    fs = make_feature_set(name)
    ctx, p_CO, u_C = ideal_ctx()
    fs.prepare(ctx)
    n, D = plane_from_tilt(*np.radians(tilt), dist)
    truth = true_interaction(lambda x: fs.value(x, ctx), n, D, p_CO, u_C)
    np.testing.assert_allclose(fs.interaction_model(n, D, ctx), truth, atol=1e-10, rtol=1e-8)


scenarios = st.fixed_dictionaries(
    {
        "gain": floats(0.01, 2.0),
        "depth": floats(0.5, 0.9),
        "initial_distance": floats(0.7, 1.3),
        "initial_tilt_deg": st.lists(floats(-30, 30), min_size=2, max_size=2),
        "period": st.sampled_from([0.01, 0.04, 0.1]),
        "pixel_noise_std": floats(0.0, 1.0),
        "seed": st.integers(0, 2**32 - 1),
    }
)
faults = st.fixed_dictionaries({"latency_frames": st.integers(0, 3), "drop_rate": floats(0.0, 0.5)})


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(name=st.sampled_from([n for n in FEATURE_SETS if n != "plane"]), law=laws, kw=scenarios, fk=faults)
def test_random_valid_runs_give_finite_outputs(name, law, kw, fk):
    sc = dc.replace(load_scenario("misaligned"), duration=0.5, **kw)
    sc.faults = dc.replace(sc.faults, **fk)
    r = simulate(sc, name, law)
    assert r.reason in REASONS and r.reason not in ("integrator_failed", "interrupted")
    for a in (r.t, r.e, r.v, r.X_WC, r.pixels):
        assert np.all(np.isfinite(a))
    json.dumps(r.summary(), allow_nan=False)


BAD_VALUES = {
    "period": [-0.04, math.nan, math.inf, "fast", None, True],
    "duration": [0.0, -1.0, math.nan, True, None, 1e12],
    "gain": [0.0, -0.1, math.inf, "0.12", None],
    "depth": [0.0, -0.6, math.nan, [0.6]],
    "initial_distance": [0.0, -1.0, math.inf, None],
    "initial_tilt_deg": [[90.0, 0.0], [0.0], [math.nan, 0.0], None, "flat"],
    "pixel_noise_std": [-0.5, math.nan, "0.5"],
    "seed": [-1, 2**32, 1.5, True, None, "0"],
    "convergence_ratio": [0.0, 1.0, math.nan, None],
    "image_bounds": ["yes", 1, None],
    "name": [None, 3],
    "intrinsics_error": [[0.0, 1.0, 0.0, 0.0], [1.0, 1.0], None, [1.0, "a", 0.0, 0.0]],
}


@SETTINGS
@given(data=st.data(), name=features)
def test_random_invalid_scenarios_raise_config_error_before_any_work(data, name):
    field = data.draw(st.sampled_from(sorted(BAD_VALUES)))
    value = data.draw(st.sampled_from(BAD_VALUES[field]))
    sc = load_scenario("misaligned")
    setattr(sc, field, value)
    with pytest.raises(ConfigError) as info:
        simulate(sc, name)
    assert field in str(info.value) or "period" in str(info.value)


@SETTINGS
@given(
    data=st.data(),
    field=st.sampled_from(["latency_frames", "drop_rate"]),
)
def test_random_invalid_faults_raise_config_error(data, field):
    bad = {"latency_frames": [-1, 51, 1.5, True, None], "drop_rate": [-0.1, 1.0, math.nan, "0.2", None]}
    sc = load_scenario("misaligned")
    setattr(sc.faults, field, data.draw(st.sampled_from(bad[field])))
    with pytest.raises(ConfigError, match=f"faults.{field}"):
        simulate(sc, "corrected")


@SETTINGS
@given(
    field=st.sampled_from(["depth", "baseline", "gain", "translation", "features", "law", "period"]),
    data=st.data(),
)
def test_random_invalid_stability_configs_raise_config_error(field, data):
    bad = {
        "depth": [0.0, -1.0, math.nan, None],
        "baseline": [0.0, math.inf, "0.15"],
        "gain": [0.0, -1.0, None],
        "translation": [(1e9, 0.0, 0.0), (0.0, -2.0, 0.0), (0.0, 0.0, 0.7), (math.nan, 0, 0), (0.0, 0.0)],
        "features": [None, "nope", 3],
        "law": [None, "pid"],
        "period": [-0.04, math.nan, "x"],
    }
    cfg = StabilityConfig(**{field: data.draw(st.sampled_from(bad[field]))})
    route = data.draw(st.sampled_from([linearized_sigma, direct_sigma]))
    with pytest.raises(ConfigError):
        route(cfg)

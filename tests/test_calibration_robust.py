"""Calibration that never fails silently: the canonical cross, spots written under the wrong laser, undetermined
lines, standard errors against a Monte Carlo spread, and the bounds and refusals of ``ptp-drake calibrate``.

The observation files are made here with numpy (ray-plane intersection and the pinhole projection written out),
not with the project's simulator."""

import dataclasses as dc
import gzip
import json
import math

import numpy as np
import pytest

from ptp_drake.calibration import observations as obs_mod
from ptp_drake.calibration.fit import (
    calibrate,
    canonical_cross_theta,
    cross_theta_in_gauge,
    line_theta,
    rays_from_theta,
)
from ptp_drake.calibration.observations import Observations, read_observations, write_observations
from ptp_drake.cli.main import main
from ptp_drake.config import load_scenario
from ptp_drake.config.sensor import LaserLine, SensorFile, load_sensor_file, save_sensor_file
from ptp_drake.errors import ConfigError
from ptp_drake.sensor import resolve_sensor

SCENARIO = load_scenario("misaligned-in-image")
INTR = SCENARIO.intrinsics
CROSS = SCENARIO.cross
GAUGE = CROSS.translation[2]
P_TRUE, U_TRUE = CROSS.rays_C()


def numpy_observations(n_views: int, seed: int, noise: float = 0.3, depths=(0.65, 1.2), tilt_deg=15.0):
    """Observations of the true cross: planes at evenly spaced depths with random tilts, spots by numpy."""
    rng = np.random.default_rng(seed)
    tilt = np.radians(rng.uniform(0.0, tilt_deg, n_views))
    az = rng.uniform(0.0, 2.0 * np.pi, n_views)
    n = np.column_stack([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)])
    d = -np.linspace(*depths, n_views)
    view, k = np.repeat(np.arange(n_views), 4), np.tile(np.arange(4), n_views)
    mu = -(np.sum(n[view] * P_TRUE[k], axis=1) + d[view]) / np.sum(n[view] * U_TRUE[k], axis=1)
    P = P_TRUE[k] + mu[:, None] * U_TRUE[k]
    uv = np.column_stack([INTR.fku * P[:, 0] / P[:, 2] + INTR.u0, INTR.fkv * P[:, 1] / P[:, 2] + INTR.v0])
    uv = uv + noise * rng.standard_normal(uv.shape)
    return Observations(view, n[view], d[view], k + 1, uv)


def _swap(obs: Observations, view: int, a: int, b: int) -> Observations:
    lab = obs.laser.copy()
    ia, ib = (
        np.flatnonzero((obs.view == view) & (obs.laser == a)),
        np.flatnonzero((obs.view == view) & (obs.laser == b)),
    )
    lab[ia], lab[ib] = b, a
    return dc.replace(obs, laser=lab)


def _mislabel_one(obs: Observations, view: int, spot_of: int, written: int) -> tuple[Observations, Observations]:
    """(file, truth): laser ``spot_of``'s spot of ``view`` written as ``written``, whose own spot is absent."""
    keep = ~((obs.view == view) & (obs.laser == written))
    clean = obs.subset(keep)
    lab = clean.laser.copy()
    lab[(clean.view == view) & (clean.laser == spot_of)] = written
    return dc.replace(clean, laser=lab), clean


def _line_shift(res_a, res_b) -> np.ndarray:
    """Per laser: distance (m) between the two fits' lines at Z*."""
    pa, ua = res_a.sensor().p_CO, res_a.sensor().u_C
    pb, ub = res_b.sensor().p_CO, res_b.sensor().u_C
    Z = SCENARIO.depth
    at = lambda p, u: p + ((Z - p[:, 2]) / u[:, 2])[:, None] * u  # noqa: E731
    return np.linalg.norm(at(pa, ua) - at(pb, ub), axis=1)


# --- canonical cross ---------------------------------------------------------------------------------------------


def _rot(rpy):
    r, p, y = rpy
    Rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    Ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    Rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def _numpy_lines(theta, gauge):
    """Laser k at t + L R a_k, a = (0,1,0), (-1,0,0), (0,-1,0), (1,0,0) (eqs. 202-203), written out."""
    R = _rot(theta[:3])
    a = np.array([[0, 1, 0], [-1, 0, 0], [0, -1, 0], [1, 0, 0]], float)
    p = np.array([theta[3], theta[4], gauge]) + theta[5] * a @ R.T
    return line_theta(p, np.tile(R[:, 2], (4, 1)))


def test_canonical_form_removes_every_symmetry_of_the_cross():
    """L -> -L with yaw + 180 deg (roll, pitch negated), the second roll-pitch-yaw solution and 2 pi periods give
    the same four labelled lines (numpy, eqs. 202-203); each canonicalises to the one L > 0, Drake-RPY form."""
    rng = np.random.default_rng(0)
    for _ in range(20):
        th = np.concatenate([rng.uniform(-0.5, 0.5, 2), rng.uniform(-np.pi, np.pi, 1), rng.uniform(-0.05, 0.05, 2)])
        th = np.append(th, rng.uniform(0.1, 0.2))
        r, p, y = th[:3]
        mirror = np.array([-r, -p, y + np.pi, th[3], th[4], -th[5]])
        second = np.array([r + np.pi, np.pi - p, y + np.pi, th[3], th[4], th[5]])
        wrapped = th + np.array([2 * np.pi, -2 * np.pi, 4 * np.pi, 0, 0, 0])
        for alt in (mirror, second, wrapped, np.array([-r, -p, y - np.pi, th[3], th[4], -th[5]])):
            np.testing.assert_allclose(_numpy_lines(alt, GAUGE), _numpy_lines(th, GAUGE), atol=1e-12)
            np.testing.assert_allclose(canonical_cross_theta(alt), th, atol=1e-12)


def test_negative_L_fit_is_accepted_and_saved_canonical(tmp_path):
    """The optimiser started on the mirrored cross (yaw + 180 deg, L < 0: the same lines) ends on it; the result
    is the canonical cross, equal to the fit from the default start, and its sensor file saves and loads."""
    obs = numpy_observations(10, 3)
    truth = cross_theta_in_gauge(CROSS, GAUGE)
    r, p, y = truth[:3]
    mirror = np.array([-r, -p, y + np.pi, truth[3], truth[4], -truth[5]])
    res = calibrate(obs, INTR, "cross", GAUGE, depth=SCENARIO.depth, theta0=mirror)
    ref = calibrate(obs, INTR, "cross", GAUGE, depth=SCENARIO.depth)
    assert res.theta[5] > 0 and abs(np.degrees(res.theta[2]) - CROSS.rpy_deg[2]) < 0.1
    np.testing.assert_allclose(res.theta, ref.theta, atol=1e-8)
    np.testing.assert_allclose(res.standard_errors, ref.standard_errors, rtol=1e-5)
    save_sensor_file(res.sensor_file(), tmp_path / "s.yaml")
    back = load_sensor_file(tmp_path / "s.yaml")
    assert back.cross.baseline == pytest.approx(ref.theta[5], rel=1e-12)


# --- spots written under the wrong laser -------------------------------------------------------------------------


@pytest.mark.parametrize("model", ["cross", "lines"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_swapped_lasers_in_one_view_are_relabelled_and_reported(model, seed):
    """Lasers 1 and 2 swapped in one view: both spots are relabelled (reported with their view), no good spot is
    rejected, and the fit equals the fit of the correctly labelled file, so no line moves by more than its stated
    1-sigma (here by < 1e-6 of it)."""
    clean = numpy_observations(8, seed)
    bad = _swap(clean, 5, 1, 2)
    res = calibrate(bad, INTR, model, GAUGE, depth=SCENARIO.depth)
    ref = calibrate(clean, INTR, model, GAUGE, depth=SCENARIO.depth)
    assert sorted((r.view, r.written, r.assigned) for r in res.relabelled) == [(5, 1, 2), (5, 2, 1)]
    assert res.rejected == ref.rejected and res.n_observations == len(clean)
    se = np.array([u.position_m for u in ref.line_uncertainty])
    assert np.all(_line_shift(res, ref) <= 1e-6 * se)


@pytest.mark.parametrize("model", ["cross", "lines"])
def test_single_mislabelled_spot_is_relabelled(model):
    """Laser 1's spot written as laser 3 (whose own spot is not in that view): moved back to laser 1, reported,
    and the fit is that of the correct file."""
    bad, clean = _mislabel_one(numpy_observations(8, 4), 2, 1, 3)
    res = calibrate(bad, INTR, model, GAUGE, depth=SCENARIO.depth)
    ref = calibrate(clean, INTR, model, GAUGE, depth=SCENARIO.depth)
    assert [(r.view, r.written, r.assigned) for r in res.relabelled] == [(2, 3, 1)]
    assert res.relabelled[0].residual_written_px > 50 and res.relabelled[0].residual_assigned_px < 2
    se = np.array([u.position_m for u in ref.line_uncertainty])
    assert not res.rejected and np.all(_line_shift(res, ref) <= 1e-6 * se)


def test_a_spot_that_fits_no_laser_is_rejected_and_moves_no_line_beyond_its_uncertainty():
    """A spot 40 px off (a reflection): rejected (not relabelled); the lines move by less than their 1-sigma."""
    clean = numpy_observations(8, 5)
    bad = dc.replace(clean, uv=clean.uv.copy())
    bad.uv[13] += [40.0, 25.0]
    res = calibrate(bad, INTR, "lines", GAUGE, depth=SCENARIO.depth)
    ref = calibrate(clean, INTR, "lines", GAUGE, depth=SCENARIO.depth)
    assert [(r.view, r.laser) for r in res.rejected] == [(int(clean.view[13]), int(clean.laser[13]))]
    assert not res.relabelled
    se = np.array([u.position_m for u in ref.line_uncertainty])
    assert np.all(_line_shift(res, ref) <= se)


def test_cli_reports_relabelled_spots_and_exits_0(tmp_path, capsys):
    """Documented: exit 0, each relabelled spot on stdout and in calibration JSON / sensor.yaml, a summary line on
    stderr."""
    write_observations(_swap(numpy_observations(8, 0), 5, 1, 2), tmp_path / "OBS.csv")
    args = ["calibrate", "--observations", str(tmp_path / "OBS.csv"), "--scenario", "misaligned-in-image"]
    assert main(args + ["--model", "lines", "--out", str(tmp_path / "s.yaml"), "--json"]) == 0
    cap = capsys.readouterr()
    out = json.loads(cap.out)
    assert sorted((r["view"], r["written"], r["assigned"]) for r in out["relabelled"]) == [(5, 1, 2), (5, 2, 1)]
    assert cap.err.strip() == f"calibrate: 2 observation(s) relabelled and 0 rejected (listed in {tmp_path / 's.yaml'})"
    fit = load_sensor_file(tmp_path / "s.yaml").fit
    assert sorted((r.view, r.written, r.assigned) for r in fit.relabelled) == [(5, 1, 2), (5, 2, 1)]


# --- undetermined lines ------------------------------------------------------------------------------------------


def test_line_with_too_few_views_is_refused_by_the_lines_model():
    """`lines`: a line seen in 2 views is fitted exactly (4 equations, 4 parameters), so a wrong spot could not
    be detected: refused; the `cross` model ties it to the other lasers and accepts it."""
    obs = numpy_observations(8, 6)
    obs = obs.subset(~((obs.laser == 2) & (obs.view >= 2)))
    with pytest.raises(ConfigError, match=r"laser 2 is seen in 2 view\(s\); its line needs at least 3 views"):
        calibrate(obs, INTR, "lines", GAUGE, depth=SCENARIO.depth)
    calibrate(obs, INTR, "cross", GAUGE, depth=SCENARIO.depth)


def test_views_too_close_in_depth_are_refused_with_the_uncertainty(tmp_path, capsys):
    """Views 2.5 cm apart in depth around 1.1 m: the lines at Z* = 0.6 m are extrapolated; the `lines` model's
    1-sigma there exceeds 0.5 mm: refused naming the laser, its uncertainty and its views' depths (exit 2, one
    line, no file)."""
    obs = numpy_observations(6, 7, depths=(1.1, 1.125), tilt_deg=3.0)
    with pytest.raises(ConfigError, match=r"laser \d's line is not determined: its 1-sigma position at Z\* = 0.6 m"):
        calibrate(obs, INTR, "lines", GAUGE, depth=SCENARIO.depth)
    write_observations(obs, tmp_path / "OBS.csv")
    args = ["calibrate", "--observations", str(tmp_path / "OBS.csv"), "--scenario", "misaligned-in-image"]
    assert main(args + ["--model", "lines", "--out", str(tmp_path / "o" / "s.yaml")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "depths 1.1" in err and "--max-line-se" in err
    assert not (tmp_path / "o").exists()


# --- standard errors against the spread over seeds ---------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("model", ["cross", "lines"])
def test_standard_errors_match_the_spread_over_seeds(model):
    """40 seeds (10 views, 0.3 px): for each line, the sample standard deviation of its point at Z* (x and y) and
    of its slopes over the seeds is within a factor 1.4 of the mean stated standard error. The sample standard
    deviation of 40 draws has a relative standard error 1/sqrt(2 x 39) = 11 % and the stated ones vary by a few
    %, so 1.4 (and 1/1.4) is about 3 of those standard errors."""
    Z = SCENARIO.depth
    vals, ses = [], []
    for seed in range(40):
        res = calibrate(numpy_observations(10, 100 + seed), INTR, model, GAUGE, depth=Z)
        lt, C = res.line_theta.reshape(4, 4), res.line_cov
        J = np.array([[1, 0, Z, 0], [0, 1, 0, Z], [0, 0, 1, 0], [0, 0, 0, 1]], float)
        vals.append([J @ lt[k] for k in range(4)])
        ses.append([np.sqrt(np.diag(J @ C[4 * k : 4 * k + 4, 4 * k : 4 * k + 4] @ J.T)) for k in range(4)])
    ratio = np.std(vals, axis=0, ddof=1) / np.mean(ses, axis=0)
    assert np.all((ratio > 1 / 1.4) & (ratio < 1.4)), ratio


# --- bounds and refusals -----------------------------------------------------------------------------------------

SIM = ["calibrate", "--simulate", "--scenario", "misaligned-in-image"]


def _exit_code(argv: list[str]) -> int:
    """main's exit code, also when argparse refuses an argument (SystemExit(2) after its one line)."""
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code)


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--views", "1000000000", "--seed", "1"], "views: must be an integer in [2, 500000]"),
        (["--views", "100000", "--seed", "1", "--sensing", "rendered"], "--views: at most 2000 rendered views"),
        (["--views", "10", "--seed", "-1"], "--seed: must be an integer in [0, 4294967295]"),
        (["--views", "10", "--seed", str(2**32)], "--seed: must be an integer in [0, 4294967295]"),
        (["--views", "10", "--seed", "1", "--noise", "nan"], "--noise: must be in [0, 100] px"),
        (["--views", "10", "--seed", "1", "--plane", "target"], "--plane target: a calibration target"),
        (["--views", "10", "--seed", "1", "--max-line-se", "0"], "--max-line-se: must be > 0 mm"),
        (["--views", "2", "--seed", "1", "--depths", "0.9", "0.9", "--max-tilt", "0"], "every view has the same plane"),
    ],
)
def test_simulate_refusals_leave_no_output(extra, message, tmp_path, capsys):
    out = tmp_path / "new" / "dir"
    assert _exit_code(SIM + extra + ["--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "new").exists()


@pytest.mark.parametrize(
    "extra, option",
    [
        (["--sensing", "rendered"], "--sensing"),
        (["--plane", "kinematics"], "--plane"),
        (["--depths", "0.6", "1.0"], "--depths"),
        (["--max-tilt", "10"], "--max-tilt"),
        (["--seed", "0"], "--seed"),
    ],
)
def test_options_of_simulate_are_refused_with_observations(extra, option, tmp_path, capsys):
    write_observations(numpy_observations(6, 0), tmp_path / "OBS.csv")
    args = ["calibrate", "--observations", str(tmp_path / "OBS.csv"), "--scenario", "misaligned-in-image"]
    assert main(args + extra + ["--out", str(tmp_path / "s.yaml")]) == 2
    assert capsys.readouterr().err.strip().endswith(f"{option}: only with --simulate (OBS.csv carries its views)")
    assert not (tmp_path / "s.yaml").exists()


def test_gzip_is_read_and_binary_refused(tmp_path):
    """A gzip file (whatever its name) reads as the same rows; another binary file is refused in one line."""
    obs = numpy_observations(6, 1)
    write_observations(obs, tmp_path / "OBS.csv")
    (tmp_path / "z.csv").write_bytes(gzip.compress((tmp_path / "OBS.csv").read_bytes()))
    back = read_observations(tmp_path / "z.csv")
    for f in dc.fields(Observations):
        np.testing.assert_array_equal(getattr(back, f.name), getattr(obs, f.name))
    (tmp_path / "b.csv").write_bytes(bytes(range(256)) * 4)
    with pytest.raises(ConfigError, match="is a binary file, not CSV text"):
        read_observations(tmp_path / "b.csv")
    (tmp_path / "t.csv").write_bytes(gzip.compress(b"view,nx,ny,nz,d,laser,u,v\n")[:-6])
    with pytest.raises(ConfigError, match="cannot read"):
        read_observations(tmp_path / "t.csv")


def test_row_limit_is_checked_before_parsing(tmp_path, monkeypatch):
    monkeypatch.setattr(obs_mod, "MAX_OBSERVATION_ROWS", 20)
    write_observations(numpy_observations(6, 2), tmp_path / "OBS.csv")  # 24 rows
    with pytest.raises(ConfigError, match="has more than 20 rows"):
        read_observations(tmp_path / "OBS.csv")
    monkeypatch.setattr(obs_mod, "MAX_OBSERVATION_ROWS", 24)
    assert len(read_observations(tmp_path / "OBS.csv")) == 24


def test_malformed_rows_are_named_by_line_and_column(tmp_path):
    text = "view,nx,ny,nz,d,laser,u,v\n0,0,0,1,-1,1,3,4\n\n1,0,0,1,-1,2,x,4\n"
    (tmp_path / "a.csv").write_text(text)
    with pytest.raises(ConfigError, match=r"line 4, column u: 'x' is not a number"):
        read_observations(tmp_path / "a.csv")
    (tmp_path / "b.csv").write_text("view,nx,ny,nz,d,laser,u,v\n0,0,0,1,-1,1,3\n")
    with pytest.raises(ConfigError, match="line 2 has 7 fields, expected 8"):
        read_observations(tmp_path / "b.csv")


def test_sensor_file_whose_line_leaves_the_image_is_refused(tmp_path, capsys):
    """`simulate --sensor`: a model whose laser 1 is 170 mm and 21 deg off (the mislabelled fit of a user) puts
    that spot outside the 782x582 image at the scenario's depths: refused naming the laser (exit 2)."""
    p, u = P_TRUE.copy(), U_TRUE.copy()
    p[0] += [0.12, 0.12, 0.0]
    c, s = math.cos(math.radians(21)), math.sin(math.radians(21))
    u[0] = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]) @ u[0]
    sf = SensorFile("lines", dc.replace(INTR), None, [])
    sf.lines = [
        LaserLine(k + 1, list(p[k] - p[k, 2] / u[k, 2] * u[k]), list(u[k] / np.linalg.norm(u[k]))) for k in range(4)
    ]
    save_sensor_file(sf, tmp_path / "bad.yaml")
    with pytest.raises(ConfigError, match="laser 1's line leaves the 782x582 image"):
        resolve_sensor(str(tmp_path / "bad.yaml"), SCENARIO)
    code = main(["simulate", "--scenario", "misaligned-in-image", "--sensor", str(tmp_path / "bad.yaml")]
                + ["--out", str(tmp_path / "run")])  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert code == 2 and "laser 1's line leaves" in err and len(err.splitlines()) == 1
    good = SensorFile("lines", dc.replace(INTR), None, [])
    good.lines = [
        LaserLine(k + 1, list(P_TRUE[k] - P_TRUE[k, 2] / U_TRUE[k, 2] * U_TRUE[k]), list(U_TRUE[k])) for k in range(4)
    ]
    save_sensor_file(good, tmp_path / "good.yaml")
    assert resolve_sensor(str(tmp_path / "good.yaml"), SCENARIO) is not None


def test_rays_of_the_canonical_fit_are_the_numpy_lines():
    """The fitted cross's rays (rays_from_theta) are the lines written out with numpy for the same parameters."""
    res = calibrate(numpy_observations(10, 9), INTR, "cross", GAUGE, depth=SCENARIO.depth)
    np.testing.assert_allclose(
        line_theta(*rays_from_theta("cross", res.theta, GAUGE)), _numpy_lines(res.theta, GAUGE), atol=1e-12
    )


@pytest.mark.parametrize("model", ["cross", "lines"])
def test_large_file_route_equals_the_small_file_route(model, monkeypatch):
    """A large file's route (consensus rounds on a sample of views, then Gauss-Newton on the normal equations
    accumulated over chunks, the covariance from them) forced on 300 views gives the fit of the thin-SVD
    least-squares route: the same parameters to 1e-9 and standard errors to 1e-6; a swapped view is still
    relabelled."""
    from ptp_drake.calibration import fit

    obs = _swap(numpy_observations(300, 11), 250, 3, 4)
    small = calibrate(obs, INTR, model, GAUGE, depth=SCENARIO.depth)
    monkeypatch.setattr(fit, "LARGE_ROWS", 200)
    monkeypatch.setattr(fit, "CHUNK_ROWS", 170)
    monkeypatch.setattr(fit, "ROBUST_SAMPLE_VIEWS", 40)
    large = calibrate(obs, INTR, model, GAUGE, depth=SCENARIO.depth)
    assert sorted((r.view, r.written, r.assigned) for r in large.relabelled) == [(250, 3, 4), (250, 4, 3)]
    assert [(r.view, r.laser) for r in large.rejected] == [(r.view, r.laser) for r in small.rejected]
    np.testing.assert_allclose(large.theta, small.theta, rtol=0, atol=1e-9)
    np.testing.assert_allclose(large.standard_errors, small.standard_errors, rtol=1e-6)

"""Command line: outputs, early stops and bad input."""

import csv
import json
import math
import subprocess
import sys

import pytest

from ptp_drake.cli import main
from ptp_drake.config import load_scenario
from ptp_drake.errors import ConfigError
from ptp_drake.simulate import simulate


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "ptp_drake.cli", *args], capture_output=True, text=True)


def read_csv(path):
    with open(path) as f:
        rows = list(csv.reader(f))
    return rows[0], [[float(v) for v in r] for r in rows[1:]]


def test_simulate_writes_trajectory_summary_and_figures(tmp_path):
    assert main(["simulate", "--features", "points", "--duration", "2", "--out", str(tmp_path)]) == 1
    header, rows = read_csv(tmp_path / "trajectory.csv")
    assert header == ["t", "e1", "e2", "e3", "e4", "vx", "vy", "vz", "wx", "wy", "wz", "X", "Y", "Z"]
    assert len(rows) == 50 and rows[0][0] == 0.0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["reason"] == "time_limit" and s["converged"] is False and s["plant"] == "camera"
    assert (tmp_path / "servo.png").stat().st_size > 10000 and (tmp_path / "image.png").exists()


def test_default_run_converges(tmp_path):
    assert main(["simulate", "--no-plots", "--out", str(tmp_path)]) == 0
    assert json.loads((tmp_path / "summary.json").read_text())["reason"] == "converged"


def test_spot_leaving_the_image_stops_cleanly(tmp_path):
    r = run_cli(
        "simulate",
        "--features",
        "points",
        "--initial-distance",
        "0.5",
        "--initial-tilt",
        "-30",
        "15",
        "--out",
        str(tmp_path),
    )
    assert r.returncode == 1 and "Traceback" not in r.stderr
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["reason"] == "spot_left_image"
    _, rows = read_csv(tmp_path / "trajectory.csv")
    assert 1 < len(rows) < 750 and all(math.isfinite(v) for row in rows for v in row)
    assert "spot 3" in s["message"]


def test_spots_outside_the_image_at_start_or_goal(tmp_path):
    r = run_cli("simulate", "--initial-distance", "0.42", "--initial-tilt", "0", "0", "--out", str(tmp_path))
    s = json.loads((tmp_path / "summary.json").read_text())
    assert r.returncode == 1 and s["reason"] == "spot_left_image" and s["initial_error_norm"] is None
    r = run_cli("simulate", "--depth", "0.3", "--out", str(tmp_path))
    assert r.returncode == 2 and "no valid desired image at Z* = 0.3 m" in r.stderr


def test_decoupled_under_misalignment_ends_with_a_reason(tmp_path):
    r = run_cli("simulate", "--features", "decoupled", "--scenario", "misaligned", "--no-plots", "--out", str(tmp_path))
    s = json.loads((tmp_path / "summary.json").read_text())
    assert r.returncode == 1 and s["reason"] in ("laser_missed_plane", "diverged", "singular_features")
    assert "Traceback" not in r.stderr


@pytest.mark.parametrize(
    "args, message",
    [
        (["--features", "nope"], "invalid choice"),
        (["--scenario", "nope"], "unknown scenario 'nope'"),
        (["--law", "bad"], "invalid choice"),
        (["--initial-distance", "-1"], "initial_distance: must be a positive number"),
        (["--depth", "0"], "depth: must be a positive number"),
        (["--initial-tilt", "95", "0"], "initial_tilt_deg"),
        (["--gain", "-0.1"], "gain: must be a positive number"),
        (["--period", "-1"], "period: must be >= 0"),
    ],
)
def test_bad_input_gives_clear_error_and_nonzero_exit(tmp_path, args, message):
    r = run_cli("simulate", *args, "--out", str(tmp_path))
    assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr


def test_bad_intrinsics_and_cross_in_yaml(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\nintrinsics: {fku: -5.0}\n")
    r = run_cli("simulate", "--scenario", str(bad), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "intrinsics.fku: focal length in pixels must be > 0" in r.stderr
    bad.write_text("name: bad\ncross: {rpy_deg: [90.0, 0.0, 0.0]}\n")
    r = run_cli("simulate", "--scenario", str(bad), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "roll and pitch must be in (-90, 90)" in r.stderr
    bad.write_text("name: bad\nperiod: fast\n")
    r = run_cli("simulate", "--scenario", str(bad), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "cannot read" in r.stderr


def test_plane_behind_camera_and_lasers_missing_plane():
    sc = load_scenario("ideal")
    sc.initial_distance = -0.5
    with pytest.raises(ConfigError, match="initial_distance"):
        sc.validate()
    # Cross pitched 89 deg and pushed 1 m forward: the lasers run almost parallel to the
    # plane, and with the origins beyond it they cannot reach it.
    sc = load_scenario("ideal")
    sc.cross.rpy_deg = [0.0, 89.0, 0.0]
    sc.cross.translation = [0.0, 0.0, 1.0]
    sc.image_bounds = False
    with pytest.raises(ConfigError, match="no valid desired image.*laser 1 does not reach the plane"):
        simulate(sc, "corrected", "constant")


def test_yaml_scenario_round_trip(tmp_path):
    from pydrake.common.yaml import yaml_dump_typed

    sc = load_scenario("misaligned")
    path = tmp_path / "s.yaml"
    path.write_text(yaml_dump_typed(sc))
    assert load_scenario(str(path)) == sc


@pytest.mark.parametrize(
    "args, field",
    [
        (["--rotation", "0", "nan", "0"], "cross.rpy_deg"),
        (["--translation", "nan", "0", "0"], "translation t_x: must be a finite number"),
        (["--plant", "arm", "--rotation", "0", "nan", "0"], "cross.rpy_deg"),
    ],
)
def test_stability_rejects_non_finite_cross(args, field):
    r = run_cli("stability", "--features", "corrected", *args, "--json")
    assert r.returncode == 2 and field in r.stderr and "Traceback" not in r.stderr


@pytest.mark.slow
def test_maps_one_depth_and_no_nan_in_csv(tmp_path):
    """One depth used to crash the contour; cells without an equilibrium are empty, never NaN."""
    rc = main(
        [
            "maps",
            "--out",
            str(tmp_path),
            "--features",
            "plane",
            "decoupled",
            "--n",
            "5",
            "--angles",
            "21",
            "--depths",
            "0.6",
            "--no-global",
            "--quiet",
        ]
    )
    assert rc == 0
    text = (tmp_path / "rotation_x_decoupled.csv").read_text()
    assert "nan" not in text.lower()
    rows = list(csv.DictReader(text.splitlines()))
    empty = [r for r in rows if r["status"] == "no_equilibrium"]
    full = [r for r in rows if r["status"] in ("stable", "unstable")]
    assert full and all(r["sigma1_re"] for r in full) and all(not r["sigma1_re"] for r in empty)
    s = json.loads((tmp_path / "maps_summary.json").read_text())
    assert list(s["features"]["decoupled"]["rotation"]["x"]) == ["0.600"]


def test_stability_arm_refuses_direct_route():
    r = run_cli("stability", "--features", "corrected", "--plant", "arm", "--route", "direct")
    assert r.returncode == 2 and "route" in r.stderr and "Traceback" not in r.stderr

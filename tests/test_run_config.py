"""RunConfig: one run as data, validated once, overrides in one place, replayed from its own run.yaml."""

import dataclasses as dc
import json
import re
from pathlib import Path

import numpy as np
import pytest
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

from ptp_drake.cli.main import main
from ptp_drake.config import SCENARIO_NAMES, LaserCross, RunConfig, apply_overrides, load_run, load_scenario
from ptp_drake.config.sensor import cross_sensor_file, save_sensor_file
from ptp_drake.errors import ConfigError
from ptp_drake.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]


def _summary_without_timing(path: Path) -> str:
    """summary.json's text without its wall-time line (the one field a replay cannot reproduce)."""
    return "\n".join(line for line in path.read_text().splitlines() if '"wall_time_s"' not in line)


def _replay(tmp_path: Path, argv: list[str]) -> tuple[Path, Path]:
    first, second = tmp_path / "first", tmp_path / "second"
    main(["simulate", *argv, "--no-plots", "--out", str(first)])
    main(["simulate", "--config", str(first / "run.yaml"), "--no-plots", "--out", str(second)])
    return first, second


@pytest.mark.parametrize(
    "argv",
    [
        ["--scenario", "misaligned", "--features", "points", "--law", "current", "--duration", "3", "--depth",
         "0.65", "--initial-tilt", "-12", "7", "--seed", "5", "--latency", "1", "--drop-rate", "0.1"],
        ["--plant", "arm", "--scenario", "coarse", "--duration", "1.5", "--no-limits", "--initial-distance", "1.0"],
    ],
    ids=["camera", "arm"],
)  # fmt: skip
def test_simulate_replays_a_run_from_its_own_output(tmp_path, argv):
    first, second = _replay(tmp_path, argv)
    assert _summary_without_timing(first / "summary.json") == _summary_without_timing(second / "summary.json")
    assert (first / "trajectory.csv").read_bytes() == (second / "trajectory.csv").read_bytes()
    assert (first / "run.yaml").read_bytes() == (second / "run.yaml").read_bytes()
    run = load_run(first / "run.yaml")
    # the overrides are in the file, not only the scenario's name
    if "--depth" in argv:
        sc = run.scenario
        assert (sc.depth, sc.initial_tilt_deg, sc.seed, sc.duration) == (0.65, [-12.0, 7.0], 5, 3.0)
        assert (sc.faults.latency_frames, sc.faults.drop_rate, run.features, run.law) == (1, 0.1, "points", "current")
        assert sc.cross == load_scenario("misaligned").cross
    else:
        assert (run.plant, run.arm.limits, run.scenario.initial_distance, run.scenario.name) == (
            "arm",
            False,
            1.0,
            "coarse",
        )
    s = json.loads((first / "summary.json").read_text())
    assert len((first / "trajectory.csv").read_text().splitlines()) > 10 and s["initial_error_norm"] > 0


def test_flags_override_a_config_file_and_leave_the_rest(tmp_path):
    first = tmp_path / "first"
    main(["simulate", "--scenario", "misaligned", "--features", "area-angles", "--duration", "2", "--no-plots",
          "--out", str(first)])  # fmt: skip
    second = tmp_path / "second"
    main(["simulate", "--config", str(first / "run.yaml"), "--duration", "1", "--no-plots", "--out", str(second)])
    a, b = load_run(first / "run.yaml"), load_run(second / "run.yaml")
    assert b.scenario.duration == 1.0
    assert dc.replace(b, scenario=dc.replace(b.scenario, duration=2.0)) == a


def test_a_sensor_file_travels_inside_run_yaml(tmp_path):
    """The replay reads the sensor model from run.yaml: the original file may be gone."""
    sc = load_scenario("misaligned-in-image")
    path = tmp_path / "sensor.yaml"
    save_sensor_file(cross_sensor_file(sc.cross, sc.estimated_intrinsics()), path)
    first, second = tmp_path / "first", tmp_path / "second"
    argv = ["--scenario", "misaligned-in-image", "--sensor", str(path), "--duration", "2", "--no-plots"]
    main(["simulate", *argv, "--out", str(first)])
    path.unlink()
    main(["simulate", "--config", str(first / "run.yaml"), "--no-plots", "--out", str(second)])
    assert _summary_without_timing(first / "summary.json") == _summary_without_timing(second / "summary.json")
    run = load_run(second / "run.yaml")
    assert run.sensor == str(path) and run.sensor_file is not None
    np.testing.assert_array_equal(run.sensor_file.rays()[1], cross_sensor_file(sc.cross, sc.intrinsics).rays()[1])
    assert json.loads((first / "summary.json").read_text())["sensor_model"] == str(path)


def test_apply_overrides_merges_nested_fields_and_keeps_the_input():
    base = RunConfig(scenario=load_scenario("coarse"), features="points")
    out = apply_overrides(
        base, {"scenario": {"duration": 4.0, "faults": {"latency_frames": 2}}, "arm": {"limits": False}}
    )
    assert (out.scenario.duration, out.scenario.faults.latency_frames, out.scenario.faults.drop_rate) == (4.0, 2, 0.0)
    assert out.arm.limits is False and out.arm.on_limit == base.arm.on_limit and out.features == "points"
    assert out.scenario.cross == base.scenario.cross and base.scenario.duration == 30.0
    # period 0 has no pixel noise (drawn at the control period)
    assert apply_overrides(base, {"scenario": {"period": 0.0}}).scenario.pixel_noise_std == 0.0
    with pytest.raises(ConfigError, match="for 'limits'"):  # typed: 0 is not a boolean
        apply_overrides(base, {"arm": {"limits": 0}})
    with pytest.raises(ConfigError, match="no_such_field"):
        apply_overrides(base, {"scenario": {"no_such_field": 1}})


@pytest.mark.parametrize("name", SCENARIO_NAMES)
def test_run_round_trips_through_yaml(name):
    run = RunConfig(scenario=load_scenario(name), plant="arm", arm_mode="dynamic", discrete_camera=None)
    assert yaml_load_typed(schema=RunConfig, data=yaml_dump_typed(run)) == run


@pytest.mark.parametrize(
    "fields,match",
    [
        ({"law": "fast"}, "law: 'fast' is not one of constant, current"),
        ({"plant": "robot"}, "plant:"),
        ({"sensing": "lidar"}, "sensing:"),
        ({"save_frames": 3}, "save_frames: a count >= 0 of rendered frames"),
        ({"save_frames": 10**12, "sensing": "rendered"}, "save_frames: at most the run's 751 frames"),
        ({"sensor": "my.yaml"}, "sensor: 'my.yaml' is neither"),
        ({"discrete_camera": True, "plant": "arm"}, "discrete_camera: the discrete camera model"),
        ({"accuracy": 1e-6, "plant": "arm", "arm_mode": "dynamic"}, "accuracy: the dynamic arm"),
        ({"accuracy": 2.0}, "accuracy: must be a finite number in (0, 1)"),
        ({"log_period": -1.0}, "log_period"),
        ({"features": 3}, "features: expected a string"),
    ],
)
def test_validate_names_the_field(fields, match):
    with pytest.raises(ConfigError, match=re.escape(match)):
        RunConfig(**fields).validate()


def test_cli_refuses_bad_input_before_any_output(tmp_path, capsys):
    out = tmp_path / "never"
    assert main(["simulate", "--save-frames", "2", "--out", str(out)]) == 2
    assert main(["simulate", "--config", str(tmp_path / "missing.yaml"), "--out", str(out)]) == 2
    (tmp_path / "bad.yaml").write_text("scenario: {duration: -3}\n")
    assert main(["simulate", "--config", str(tmp_path / "bad.yaml"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "save_frames" in err and "does not exist" in err and "duration: must be a positive number" in err
    assert not out.exists()


def test_the_example_run_yaml_is_the_misaligned_run():
    run = load_run(ROOT / "docs" / "run.yaml").validate()
    assert run == RunConfig(scenario=load_scenario("misaligned"), features="corrected", law="constant")


def test_simulate_takes_a_run_or_a_scenario_and_both_agree():
    sc = load_scenario("ideal")
    sc.duration = 2.0
    a = simulate(RunConfig(scenario=sc, features="decoupled", law="current"))
    b = simulate(sc, "decoupled", "current")
    np.testing.assert_array_equal(a.e, b.e)
    assert a.run == b.run
    with pytest.raises(ConfigError, match="with a RunConfig"):
        simulate(a.run, "points")
    cross = LaserCross(baseline=0.2)
    assert RunConfig(scenario=dc.replace(sc, cross=cross)).validate().scenario.cross.baseline == 0.2

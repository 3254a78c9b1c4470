"""Bad input refused before any work (exit 2, one line), clean ends, no stale or half-written output."""

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pydrake.common.yaml import yaml_dump_typed
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, LeafSystem

from ptp_drake import outputs
from ptp_drake.cli import main
from ptp_drake.config import SCENARIO_NAMES, load_scenario
from ptp_drake.errors import ConfigError
from ptp_drake.simulate import advance, simulate
from ptp_drake.validation import MAX_SEED

PREFIX = "ptp-drake {}: error: "


def run_cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "ptp_drake.cli", *args], capture_output=True, text=True, **kw)


def cli(argv, capsys):
    """main() in process: (exit code, stdout, stderr); argparse errors give SystemExit(2)."""
    try:
        rc = main(argv)
    except SystemExit as exc:
        rc = exc.code
    out = capsys.readouterr()
    return rc, out.out, out.err


def one_error_line(err: str, command: str, text: str) -> bool:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    return lines[-1].startswith(PREFIX.format(command)) and text in lines[-1] and "Traceback" not in err


# --- 1. output locations, for every command that writes -------------------------------------------------------


def _bad_outputs(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("keep me")
    return afile, [
        (str(afile), "exists and is a file"),
        (str(afile / "sub"), "which is a file"),
        ("/proc/ptp_drake_out", "pseudo file system /proc"),
        ("/sys/ptp_drake_out", "pseudo file system /sys"),
    ]


@pytest.mark.parametrize(
    "command, extra",
    [
        ("simulate", ["--duration", "5"]),
        ("maps", ["--features", "points", "--n", "5", "--angles", "5", "--depths", "0.6", "--no-global", "--quiet"]),
        ("reproduce", ["--quick", "--quiet"]),
    ],
)
def test_bad_output_locations_are_refused_before_any_work(tmp_path, capsys, command, extra):
    afile, cases = _bad_outputs(tmp_path)
    for out, message in cases:
        rc, stdout, err = cli([command, *extra, "--out", out], capsys)
        assert rc == 2 and one_error_line(err, command, message), (out, err)
        assert stdout == ""  # nothing ran
    assert afile.read_text() == "keep me" and sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


@pytest.mark.parametrize("command", ["simulate", "maps", "reproduce"])
def test_empty_out_is_refused(tmp_path, command):
    r = run_cli(command, "--out", "", cwd=tmp_path)
    assert r.returncode == 2 and f"ptp-drake {command}: error: argument --out: an empty path" in r.stderr
    assert list(tmp_path.iterdir()) == []


def test_read_only_location_is_refused(tmp_path, monkeypatch, capsys):
    """A read-only mount: the probe file cannot be created (EROFS), as root too."""

    def read_only(*args, **kw):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS))

    monkeypatch.setattr(outputs.tempfile, "mkstemp", read_only)
    rc, stdout, err = cli(["simulate", "--out", str(tmp_path / "ro")], capsys)
    assert rc == 2 and one_error_line(err, "simulate", "Read-only file system") and stdout == ""
    assert not (tmp_path / "ro" / "summary.json").exists()


def test_meshcat_html_is_inside_out_and_recording_is_quiet(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["simulate", "--plant", "arm", "--duration", "0.2", "--no-plots", "--meshcat-html", "rec.html"]
    r = run_cli(*argv, "--out", str(out))  # a subprocess: Drake's log handler writes to the real stderr
    rc, stdout, err = r.returncode, r.stdout, r.stderr
    assert rc == 1 and (out / "rec.html").stat().st_size > 1000  # 0.2 s does not converge, the file is there
    assert json.loads((out / "summary.json").read_text())["meshcat_html"] == str(out / "rec.html")
    assert "listening" not in stdout + err
    rc, _, err = cli(["simulate", "--meshcat-html", "x.html", "--out", str(out)], capsys)
    assert rc == 2 and one_error_line(err, "simulate", "needs --plant arm")
    (out / "adir.html").mkdir()
    rc, _, err = cli(["simulate", "--plant", "arm", "--meshcat-html", "adir.html", "--out", str(out)], capsys)
    assert rc == 2 and one_error_line(err, "simulate", "is a directory")


# --- 2. seeds -------------------------------------------------------------------------------------------------


def test_seeds_out_of_range_are_refused_everywhere(tmp_path, capsys):
    for seed in ("-1", str(2**32), str(2**64)):
        rc, _, err = cli(["simulate", "--seed", seed, "--out", str(tmp_path / "o")], capsys)
        assert rc == 2 and one_error_line(err, "simulate", "seed: must be an integer in [0, 4294967295]")
        rc, _, err = cli(["reproduce", "--seed", seed, "--quick", "--out", str(tmp_path / "r")], capsys)
        assert rc == 2 and one_error_line(err, "reproduce", "--seed: must be an integer in [0, 4294967295]")
    y = tmp_path / "s.yaml"
    y.write_text("name: s\nseed: -1\n")
    rc, _, err = cli(["simulate", "--scenario", str(y), "--out", str(tmp_path / "o")], capsys)
    assert rc == 2 and one_error_line(err, "simulate", "seed: must be an integer")
    sc = load_scenario("misaligned")
    sc.seed = 2**32  # would alias seed 0 in Drake's RandomGenerator
    with pytest.raises(ConfigError, match="seed"):
        simulate(sc, "corrected")
    assert not (tmp_path / "o").exists() and not (tmp_path / "r").exists()


def test_largest_seed_runs_and_differs_from_seed_0():
    sc = load_scenario("misaligned")
    sc.duration = 0.4
    a = simulate(sc, "corrected")
    sc.seed = MAX_SEED
    b = simulate(sc, "corrected")
    assert b.summary()["seed"] == MAX_SEED and not np.array_equal(a.e, b.e)


# --- 3. extremes that end while the diagram is built ----------------------------------------------------------


def test_extremes_at_build_time_end_cleanly(tmp_path, capsys):
    rc, _, err = cli(["simulate", "--depth", "1e9", "--out", str(tmp_path / "a")], capsys)
    s = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert rc == 1 and s["reason"] == "singular_features" and "Traceback" not in err
    assert "at the desired image (Z* = 1000000000.0 m)" in s["message"]
    for plant in ("camera", "arm"):
        out = tmp_path / plant
        rc, _, err = cli(["simulate", "--plant", plant, "--initial-distance", "1e-6", "--out", str(out)], capsys)
        s = json.loads((out / "summary.json").read_text())
        assert (
            rc == 1
            and s["reason"] == "laser_missed_plane"
            and "before the first control update: at the initial pose" in s["message"]
        )
        assert s["initial_error_norm"] is None and (out / "trajectory.csv").read_text().count("\n") == 1
        assert "Traceback" not in err and "ptp-drake simulate: run ended: laser_missed_plane" in err


# --- 4. integrator failures -----------------------------------------------------------------------------------


class BlowUp(LeafSystem):
    """xdot = x^2, x(0) = 1: x = 1 / (1 - t) leaves every bound at t = 1."""

    def __init__(self):
        super().__init__()
        self.DeclareContinuousState(BasicVector([1.0]), 0, 0, 1)

    def DoCalcTimeDerivatives(self, context, derivatives):
        x = context.get_continuous_state_vector().GetAtIndex(0)
        derivatives.get_mutable_vector().SetAtIndex(0, x * x)


@pytest.mark.slow
def test_integrator_failure_is_an_end_reason():
    sim = Simulator(BlowUp())
    sim.get_mutable_integrator().set_target_accuracy(1e-12)
    reason, message = advance(sim, 2.0)
    assert reason == "integrator_failed" and "step" in message and 0.99 < sim.get_context().get_time() <= 1.0


@pytest.mark.slow
def test_an_early_end_writes_what_was_simulated(tmp_path):
    """A continuous run whose step size collapses near a singular interaction matrix. With Drake 1.51 the
    integrator gave up first (``integrator_failed`` after 7 s); with Drake 1.58 the current law's
    L^T L + N N^T becomes exactly singular at t = 7.12 s first (``singular_features``; it was a numpy
    LinAlgError traceback before control.ServoLaw.twist turned it into an end reason). Either way: exit 1, no
    traceback, and the samples simulated before the end are written."""
    out = tmp_path / "o"
    r = run_cli(
        "simulate",
        "--features",
        "area-angles",
        "--law",
        "current",
        "--scenario",
        "misaligned",
        "--period",
        "0",
        "--initial-tilt",
        "-60",
        "50",
        "--duration",
        "10",
        "--out",
        str(out),
    )
    s = json.loads((out / "summary.json").read_text())
    assert r.returncode == 1 and s["reason"] == "singular_features" and "Traceback" not in r.stderr
    rows = (out / "trajectory.csv").read_text().splitlines()
    assert len(rows) > 100 and "nan" not in "".join(rows).lower() and s["sim_time_s"] > 7.0


# --- 5, 6, 8, 9. ranges ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "argv, message",
    [
        (["table2", "--baseline", "1e3"], "baseline: must be a finite number in [0.01, 1]"),
        (["table2", "--baseline", "1e-9"], "baseline: must be a finite number in [0.01, 1]"),
        (["table2", "--depth", "1e9"], "depth: must be a finite number in [0.2, 5]"),
        (["table2", "--points", "1000000000"], "points: samples per rotation sweep must be an integer in [3, 1001]"),
        (["maps", "--n", "1000000000", "--out", "{tmp}/m"], "n: the translation grid size must be in [5, 801]"),
        (["simulate", "--duration", "1e9", "--out", "{tmp}/s"], "duration: at most 250000 control periods"),
        (["simulate", "--period", "5", "--duration", "1", "--out", "{tmp}/s"], "must not exceed the duration"),
        (["stability", "--features", "corrected", "--translation", "1e9", "0", "0"], "translation t_x"),
        (["stability", "--features", "corrected", "--translation", "1e9", "0", "0", "--route", "direct"], "t_x"),
        (["stability", "--features", "corrected", "--latency", "2"], "latency: the latency analysis needs"),
        (["stability", "--features", "corrected", "--depth", "1e300"], "depth: must be a finite number in (0, 100]"),
        (["stability", "--features", "corrected", "--baseline", "1e-300"], "baseline: must be in [0.0001, 10] m"),
        (["stability", "--features", "corrected", "--intrinsics-error", "1e300", "1", "0", "0"], "KU, KV must be"),
        (["stability", "--features", "corrected", "--period", "0.04", "--latency", "11"], "in [0, 10] frames"),
        (["stability", "--features", "corrected", "--period", "0.04", "--latency", "-1"], "latency: must be"),
        (["simulate", "--latency", "2", "--period", "0", "--out", "{tmp}/s"], "faults: latency and lost frames"),
        (["simulate", "--drop-rate", "1", "--out", "{tmp}/s"], "faults.drop_rate: must be a finite number in [0, 1)"),
        (["simulate", "--latency", "51", "--out", "{tmp}/s"], "faults.latency_frames: must be an integer in [0, 50]"),
    ],
)
def test_ranges_are_bounded(tmp_path, capsys, argv, message):
    argv = [a.format(tmp=tmp_path) for a in argv]
    rc, stdout, err = cli(argv, capsys)
    assert rc == 2 and one_error_line(err, argv[0], message) and stdout == ""
    assert not (tmp_path / "s").exists() and not (tmp_path / "m" / "maps_summary.json").exists()


# --- 7. YAML round trip of every built-in scenario ------------------------------------------------------------


@pytest.mark.parametrize("name", SCENARIO_NAMES)
def test_every_builtin_scenario_round_trips_through_yaml(tmp_path, name):
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml_dump_typed(load_scenario(name)))
    assert load_scenario(str(path)) == load_scenario(name)
    path.write_text(path.read_text().replace("name: " + name, "name: edited"))  # dumped, edited, reloaded
    assert load_scenario(str(path)).validate().name == "edited"


def test_hand_written_direction_errors_load(tmp_path):
    path = tmp_path / "d.yaml"
    path.write_text("name: d\ncross: {direction_errors_deg: [[0.5, -0.3], [-0.4, 0.2], [0.3, 0.5], [-0.2, -0.4]]}\n")
    sc = load_scenario(str(path)).validate()
    assert np.allclose(sc.cross.direction_errors(), np.radians([[0.5, -0.3], [-0.4, 0.2], [0.3, 0.5], [-0.2, -0.4]]))


# --- 10. Ctrl-C -----------------------------------------------------------------------------------------------


def _cpu_seconds(pid: int) -> float:
    """User + system CPU time of the process ``pid`` (s), from /proc/PID/stat (0 once it has ended)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def test_sigint_prints_one_line_exits_130_and_marks_the_run_incomplete(tmp_path):
    out = tmp_path / "o"
    args = ["--features", "points", "--law", "current", "--scenario", "misaligned", "--period", "0"]
    args += ["--initial-tilt", "-60", "50", "--no-plots"]  # about 40 s of work
    p = subprocess.Popen(
        [sys.executable, "-m", "ptp_drake.cli", "simulate", *args, "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),  # a background shell may ignore SIGINT
    )
    # Wait until the run is under way (Drake loaded, the diagram built: about 4 s of CPU), then interrupt it. The
    # process's own CPU time is the clock, so a loaded machine (where wall time says nothing) waits longer.
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and _cpu_seconds(p.pid) < 10.0:
        time.sleep(0.2)
    p.send_signal(signal.SIGINT)
    stdout, err = p.communicate(timeout=120)
    assert p.returncode == 130 and "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ptp-drake simulate: ") and "incomplete" in lines[0]
    if (out / "summary.json").exists():  # interrupted during the simulation: what was simulated, marked
        s = json.loads((out / "summary.json").read_text())
        assert s["complete"] is False and s["reason"] == "interrupted" and (out / "trajectory.csv").exists()


@pytest.mark.parametrize("delay", [0.5, 1.0, 1.5])
def test_sigint_while_drake_loads_is_one_line_too(tmp_path, delay):
    """Ctrl-C at any moment of the start-up (importing Drake, building the loop): exit 130, one line."""
    args = ["--features", "points", "--law", "current", "--scenario", "misaligned", "--period", "0"]
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "ptp_drake.cli",
            "simulate",
            *args,
            "--initial-tilt",
            "-60",
            "50",
            "--out",
            str(tmp_path),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    time.sleep(delay)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    lines = err.strip().splitlines()
    assert p.returncode == 130 and len(lines) == 1 and lines[0].startswith("ptp-drake") and "Traceback" not in err


def test_interrupted_report_leaves_the_previous_one(tmp_path, monkeypatch):
    import ptp_drake.report as report

    out = tmp_path / "report"
    out.mkdir()
    (out / "index.html").write_text("old report")
    (out / "results.json").write_text('{"seed": 0}')

    def interrupted(cfg):
        (cfg.out / "index.html").write_text("half of a new report")
        raise KeyboardInterrupt

    monkeypatch.setattr(report, "_build_report", interrupted)
    with pytest.raises(KeyboardInterrupt):
        report.reproduce(report.ReproduceConfig(out=out, seed=1))
    assert (out / "index.html").read_text() == "old report" and sorted(p.name for p in tmp_path.iterdir()) == ["report"]

    def complete(cfg):
        (cfg.out / "index.html").write_text("new report")
        return {}

    monkeypatch.setattr(report, "_build_report", complete)
    report.reproduce(report.ReproduceConfig(out=out, seed=1))
    assert sorted(p.name for p in out.iterdir()) == ["index.html"] and (out / "index.html").read_text() == "new report"
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "thesis.tex").write_text("x")
    with pytest.raises(ConfigError, match="holds no previous output"):
        report.reproduce(report.ReproduceConfig(out=foreign, seed=1))
    assert (foreign / "thesis.tex").exists()


# --- 11. the Python API ---------------------------------------------------------------------------------------


def _with(**kw):
    sc = load_scenario("ideal")
    for k, v in kw.items():
        obj = sc
        *path, last = k.split("__")
        for p in path:
            obj = getattr(obj, p)
        setattr(obj, last, v)
    return sc


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: load_scenario(None), "scenario: expected a name"),
        (lambda: simulate(_with(), None), "features: None is not one of"),
        (lambda: simulate(_with(duration=True), "corrected"), "duration: expected a number, got True"),
        (lambda: simulate(_with(intrinsics__width=782.5), "corrected"), "intrinsics.width: expected an integer"),
        (lambda: simulate(_with(), "corrected", log_period=-1), "log_period: must be a finite number in [0"),
        (lambda: simulate(_with(), "corrected", log_period=1e-9), "log_period: at most 250000 samples"),
        (lambda: simulate(_with(cross__translation=None), "corrected"), "cross.translation: expected a list"),
        (lambda: simulate(_with(seed=1.5), "corrected"), "seed: expected an integer"),
        (lambda: simulate(_with(image_bounds="yes"), "corrected"), "image_bounds: expected true or false"),
        (lambda: simulate(_with(), "corrected", law=None), "law: expected a string, got None"),
        (lambda: simulate(_with(), "corrected", plant="robot"), "plant: 'robot' is not one of camera, arm"),
        (lambda: simulate("ideal", "corrected"), "scenario: expected a Scenario"),
        (lambda: simulate(_with(), "corrected", plant="arm", arm_config="x"), "arm_config: expected"),
        (lambda: simulate(_with(), "corrected", plant="camera", meshcat_html="a.html"), "needs --plant arm"),
    ],
)
def test_python_api_raises_config_error(call, message):
    with pytest.raises(ConfigError) as info:
        call()
    assert message in str(info.value)


def test_builder_refuses_a_negative_log_period_instead_of_aborting():
    from ptp_drake.servo import MakeFreeCameraServoDiagram

    with pytest.raises(ConfigError, match="log_period"):
        MakeFreeCameraServoDiagram(load_scenario("ideal"), "corrected", log_period=-1)


# --- 12. messages that do not contradict themselves -----------------------------------------------------------


def test_joint_limit_message_says_how_far_the_limit_is():
    from ptp_drake.arm.model import ArmModel

    arm = ArmModel()
    q = np.array([0.0, -1.3, 1.6, -3.1124, -1.5708, 0.0])
    why = arm.joint_limit_binding(q, np.array([0.0, 0.0, 0.0, -1.0, 0.0, 0.0]), 0.04)
    assert why.startswith("wrist_1_joint: q = -3.1124 rad, 0.0292 rad from its lower position limit -3.1416 rad")
    assert "would pass it within 0.04 s" in why and "reaches" not in why


def test_unreachable_start_names_the_joint_limit(capsys, tmp_path):
    rc, _, err = cli(["simulate", "--plant", "arm", "--initial-distance", "0.3", "--out", str(tmp_path / "o")], capsys)
    assert rc == 2 and one_error_line(err, "simulate", "reachable only outside the joint limits (wrist_1_joint q =")
    assert "IK failed" not in err


# --- no stale or mixed output ---------------------------------------------------------------------------------


def test_rerun_leaves_only_its_own_files_and_writes_the_summary_last(tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    (out / "notes.txt").write_text("the user's")
    assert cli(["simulate", "--duration", "1", "--out", str(out)], capsys)[0] == 1
    assert {"servo.png", "image.png", "trajectory.csv", "summary.json"} <= {p.name for p in out.iterdir()}
    assert cli(["simulate", "--duration", "1", "--no-plots", "--out", str(out)], capsys)[0] == 1
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", "run.yaml", "summary.json", "trajectory.csv"]
    assert (out / "summary.json").stat().st_mtime_ns >= max(
        (out / f).stat().st_mtime_ns for f in ("trajectory.csv", "run.yaml")
    )
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    rc, _, err = cli(["simulate", "--depth", "0.3", "--out", str(out)], capsys)  # bad input found while building
    assert rc == 2 and one_error_line(err, "simulate", "no valid desired image at Z* = 0.3 m")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # the previous run is left as it was


def test_maps_rerun_removes_the_files_of_an_earlier_run(tmp_path, capsys):
    out = tmp_path / "m"
    base = ["maps", "--n", "5", "--angles", "5", "--depths", "0.6", "--no-global", "--quiet", "--out", str(out)]
    assert cli([*base, "--features", "points", "decoupled"], capsys)[0] == 0
    assert (out / "translation_decoupled.png").exists()
    assert cli([*base, "--features", "points"], capsys)[0] == 0
    names = {p.name for p in out.iterdir()}
    assert not any("decoupled" in n for n in names) and "translation_points.csv" in names
    summary = (out / "maps_summary.json").stat().st_mtime_ns
    assert all(summary >= p.stat().st_mtime_ns for p in out.iterdir())  # the summary comes last


def test_staged_dir_swaps_only_when_complete(tmp_path):
    out = tmp_path / "rep"
    with outputs.staged_dir(out, markers=("index.html",)) as stage:
        (stage / "index.html").write_text("1")
    with pytest.raises(RuntimeError), outputs.staged_dir(out, markers=("index.html",)) as stage:
        (stage / "index.html").write_text("2")
        raise RuntimeError("failed half-way")
    assert (out / "index.html").read_text() == "1" and sorted(p.name for p in tmp_path.iterdir()) == ["rep"]


def test_atomic_write_leaves_no_temporary_file(tmp_path):
    outputs.atomic_write_json(tmp_path / "a.json", {"x": 1.0})
    with pytest.raises(ValueError):
        outputs.atomic_write_json(tmp_path / "a.json", {"x": float("nan")})  # never NaN in an output file
    assert json.loads((tmp_path / "a.json").read_text()) == {"x": 1.0} and len(list(tmp_path.iterdir())) == 1


def test_error_prefix_is_the_same_for_every_command(tmp_path, capsys):
    for argv in (
        ["simulate", "--gain", "-1", "--out", str(tmp_path / "s")],
        ["stability", "--features", "corrected", "--depth", "-1"],
        ["table2", "--points", "2"],
        ["maps", "--n", "2", "--out", str(tmp_path / "m")],
        ["reproduce", "--seed", "-5", "--out", str(tmp_path / "r")],
    ):
        rc, _, err = cli(argv, capsys)
        assert rc == 2 and err.startswith(PREFIX.format(argv[0])) and err.count("\n") == 1, err

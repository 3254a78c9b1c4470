"""Integrity under hostile input: resource bounds, seeds, closed pipes, one-line errors, outputs that survive.

Each test runs the command line in process (``ptp_drake.cli.main``) and checks the exit code, that stderr is
exactly one line ``ptp-drake <command>: error: ...`` and the files on disk; a subprocess only where the
process itself is the subject (a closed stdout).
"""

import gzip
import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from ptp_drake import outputs
from ptp_drake.cli import main
from ptp_drake.cli.main import APPLICABLE, EXIT_BROKEN_PIPE, build_parser
from ptp_drake.config import Scenario
from ptp_drake.config.cross import LaserCross
from ptp_drake.config.faults import MAX_LATENCY_FRAMES, FaultConfig
from ptp_drake.config.run import MAX_RENDER_SIDE, MAX_SAVED_FRAMES, RunConfig
from ptp_drake.config.sensor import LINE_TOLERANCE_M, cross_sensor_file, load_sensor_file, save_sensor_file
from ptp_drake.errors import ConfigError
from ptp_drake.faults.stability import MAX_ANALYSED_LATENCY, check_latency
from ptp_drake.inputs import check_yaml_text, read_image_input, read_text_input
from ptp_drake.validation import MAX_SEED, check_number, show


def cli(argv, capsys):
    """main() in process: (exit code, stdout, stderr)."""
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:  # --help only
        rc = exc.code
    out = capsys.readouterr()
    return rc, out.out, out.err


def assert_one_line(err: str, command: str, *texts: str) -> str:
    """stderr is exactly one line, ``ptp-drake <command>: error: ``, holding every one of ``texts``."""
    assert err.endswith("\n") and err.count("\n") == 1, err
    line = err.rstrip("\n")
    assert line.startswith(f"ptp-drake {command}: error: "), line
    for t in texts:
        assert t in line, (t, line)
    assert "Traceback" not in line and "np.float64" not in line and "usage:" not in line
    return line


def refused(argv, capsys, command, *texts) -> str:
    rc, out, err = cli(argv, capsys)
    assert rc == 2 and out == "", (rc, out, err)
    return assert_one_line(err, command, *texts)


def listing(root: Path) -> list[str]:
    """Every path under ``root`` (hidden ones too), relative, sorted: the files on disk."""
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


# --- 1. resource bounds: refused before any work, nothing created -----------------------------------------------


def test_saved_frames_are_bounded(tmp_path, capsys):
    out = tmp_path / "new" / "out"
    refused(["simulate", "--sensing", "rendered", "--save-frames", 10**12, "--out", out], capsys, "simulate",
            "save_frames: at most the run's 751 frames", "got 1000000000000")  # fmt: skip
    # within the run's frames, over the cap: 30 s at 4 ms is 7501 frames
    refused(["simulate", "--sensing", "rendered", "--period", "0.004", "--save-frames", MAX_SAVED_FRAMES + 1,
             "--out", out], capsys, "simulate", f"at most {MAX_SAVED_FRAMES} frames")  # fmt: skip
    assert listing(tmp_path) == []


def _scenario_file(tmp_path: Path, text: str, name="scenario.yaml") -> Path:
    f = tmp_path / name
    f.write_text(text)
    return f


@pytest.mark.parametrize(
    "w, h, saved, text",
    [
        (20000, 20000, 0, "at most 8192 px a side"),  # the std::bad_alloc of the renderer
        (MAX_RENDER_SIDE + 1, 100, 0, "at most 8192 px a side"),
        (5000, 5000, 0, "16,777,216 px"),  # each side below 8192, 25 Mpx above the pixel cap
        (4096, 4096, 200, "2 GiB"),  # 200 frames of 16.8 MB: 3.4 GB kept in memory
    ],
)
def test_rendered_camera_size_is_bounded(tmp_path, capsys, w, h, saved, text):
    sc = _scenario_file(tmp_path, f"intrinsics: {{width: {w}, height: {h}, u0: {w / 2}, v0: {h / 2}}}\n")
    out = tmp_path / "out"
    argv = ["simulate", "--scenario", sc, "--sensing", "rendered", "--save-frames", saved, "--out", out]
    refused(argv, capsys, "simulate", f"got {w} x {h}" if not saved else "save_frames", text)
    assert listing(tmp_path) == ["scenario.yaml"]


def test_the_analytic_route_keeps_any_camera_size():
    """The size bound is the renderer's: the analytic route draws no image."""
    sc = Scenario()
    sc.intrinsics.width = sc.intrinsics.height = 20000
    RunConfig(scenario=sc).validate()


def test_latency_help_and_check_agree(capsys):
    rc, out, _ = cli(["stability", "--help"], capsys)
    assert rc == 0 and f"(0 .. {MAX_ANALYSED_LATENCY}:" in " ".join(out.split())
    assert check_latency(MAX_ANALYSED_LATENCY) == MAX_ANALYSED_LATENCY
    with pytest.raises(ConfigError, match=f"in \\[0, {MAX_ANALYSED_LATENCY}\\]"):
        check_latency(MAX_ANALYSED_LATENCY + 1)
    refused(["stability", "--features", "corrected", "--period", "0.04", "--latency", MAX_ANALYSED_LATENCY + 1],
            capsys, "stability", f"[0, {MAX_ANALYSED_LATENCY}] frames, got {MAX_ANALYSED_LATENCY + 1}")  # fmt: skip
    rc, out, _ = cli(["simulate", "--help"], capsys)
    assert f"(0 .. {MAX_LATENCY_FRAMES})" in " ".join(out.split())
    FaultConfig(latency_frames=MAX_LATENCY_FRAMES).validate(0.04)
    with pytest.raises(ConfigError, match="latency_frames"):
        FaultConfig(latency_frames=MAX_LATENCY_FRAMES + 1).validate(0.04)


# --- 2. seeds: 0 .. 2^32 - 1 for every command ---------------------------------------------------------------------


def _seed_commands(tmp_path):
    return {
        "simulate": ["simulate", "--out", tmp_path / "s"],
        "calibrate": ["calibrate", "--simulate", "--scenario", "ideal", "--views", "5", "--out", tmp_path / "c"],
        "campaign": ["campaign", "--runs", "2", "--out", tmp_path / "k"],
        "reproduce": ["reproduce", "--quick", "--quiet", "--out", tmp_path / "r"],
    }


@pytest.mark.parametrize("seed", ["-1", str(MAX_SEED + 1), "1.5", "0x10", ""])
def test_seeds_out_of_range_are_one_line_everywhere(tmp_path, capsys, seed):
    for command, argv in _seed_commands(tmp_path).items():
        line = refused([*argv, "--seed", seed], capsys, command, "--seed")
        assert "[0, 4294967295]" in line and (f"got {seed!r}" in line or f"got {seed}" in line), line
    assert listing(tmp_path) == []


def test_every_seed_option_says_its_range(capsys):
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    seeded = {name: p for name, p in sub.choices.items() if any(a.dest == "seed" for a in p._actions)}
    assert {"simulate", "calibrate", "campaign", "reproduce"} <= set(seeded)
    for name, p in seeded.items():
        action = next(a for a in p._actions if a.dest == "seed")
        assert "2^32 - 1" in action.help, name
        assert action.type(str(MAX_SEED)) == MAX_SEED and action.type("0") == 0


def test_seed_in_a_scenario_file_is_checked_too(tmp_path, capsys):
    sc = _scenario_file(tmp_path, f"seed: {2**32}\n")
    refused(["simulate", "--scenario", sc, "--out", tmp_path / "o"], capsys, "simulate", "seed:", "got 4294967296")
    assert listing(tmp_path) == ["scenario.yaml"]


# --- 3. a closed stdout ends quietly ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "argv",
    [
        ["table2", "--points", "5"],
        ["calibrate", "--simulate", "--scenario", "ideal", "--views", "5", "--seed", "1", "--out", "{tmp}/c"],
    ],
)
def test_a_closed_stdout_ends_quietly_with_141(tmp_path, argv):
    """``ptp-drake ... | head -1`` after head exits: stdout is a pipe with no reader (the read end closed)."""
    r, w = os.pipe()
    os.close(r)
    try:
        p = subprocess.run(
            [sys.executable, "-m", "ptp_drake.cli", *[a.format(tmp=tmp_path) for a in argv]],
            stdout=w, stderr=subprocess.PIPE, text=True, timeout=300,
        )  # fmt: skip
    finally:
        os.close(w)
    assert p.returncode == EXIT_BROKEN_PIPE == 141 and p.stderr == "", p.stderr[-2000:]


def test_an_open_stdout_is_not_mistaken_for_a_closed_one(tmp_path):
    """The same command into a pipe that is read prints everything and exits 0."""
    p = subprocess.run([sys.executable, "-m", "ptp_drake.cli", "table2", "--points", "5"], capture_output=True,
                       text=True, timeout=300)  # fmt: skip
    assert p.returncode == 0 and p.stdout.count("\n") > 6 and p.stderr == ""


# --- 4. one line everywhere -------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "argv, command, text",
    [
        (["simulate", "--out", "o", "--bogus"], "simulate", "unrecognized arguments: --bogus"),
        (["simulate", "--out", "o", "--features", "nope"], "simulate", "invalid choice: 'nope'"),
        (["simulate"], "simulate", "the following arguments are required: --out"),
        (["simulate", "--out", "o", "--duration", "x"], "simulate", "argument --duration: invalid float value: 'x'"),
        (["simulate", "--out", "o", "--initial-tilt", "1"], "simulate", "argument --initial-tilt: expected 2"),
        (["stability", "--features", "corrected", "--gain", "x"], "stability", "invalid float value: 'x'"),
        (["stability"], "stability", "required: --features"),
        (["maps", "--out", "o", "--n", "1.5"], "maps", "invalid int value: '1.5'"),
        (["table2", "--points"], "table2", "expected one argument"),
        (["reproduce"], "reproduce", "required: --out"),
        (["detect", "x.png"], "detect", "required: --scenario"),
        (["calibrate", "--scenario", "ideal", "--out", "o"], "calibrate", "one of the arguments"),
        (["campaign", "--workers", "2", "--scheduler", "tcp://x:1"], "campaign", "not allowed with argument"),
    ],
)
def test_argparse_errors_are_one_line_with_the_command(tmp_path, monkeypatch, capsys, argv, command, text):
    monkeypatch.chdir(tmp_path)
    refused(argv, capsys, command, text)
    assert listing(tmp_path) == []


def test_no_command_is_one_line_too(capsys):
    for argv in ([], ["fly"]):
        rc, out, err = cli(argv, capsys)
        assert rc == 2 and out == "" and err.count("\n") == 1 and err.startswith("ptp-drake: error: "), err


@pytest.mark.parametrize(
    "text, message",
    [
        ("duration: [1, 2\ngain: 0.1\n", "line 2 column 5: YAML syntax error: expected ',' or ']', but got ':'"),
        ("\t: x\n", "line 1 column 1: YAML syntax error: found character '\\t' that cannot start any token"),
        ("duration: 5\nduration: 6\n", "line 2: key 'duration' is given twice (first on line 1)"),
        ("cross:\n  baseline: 0.1\n  baseline: 0.2\n", "line 3: key 'baseline' is given twice (first on line 2)"),
        ("faults: {latency_frames: 1, latency_frames: 2}\n", "key 'latency_frames' is given twice"),
    ],
)
def test_yaml_syntax_errors_and_repeated_keys_are_one_line(tmp_path, capsys, text, message):
    sc = _scenario_file(tmp_path, text)
    refused(["simulate", "--scenario", sc, "--out", tmp_path / "o"], capsys, "simulate", "scenario: ", message)
    run = _scenario_file(tmp_path, "scenario:\n  " + text.replace("\n", "\n  ").rstrip() + "\n", "run.yaml")
    refused(["simulate", "--config", run, "--out", tmp_path / "o"], capsys, "simulate", "config: ", "given twice"
            if "twice" in message else "YAML syntax error")  # fmt: skip
    assert listing(tmp_path) == ["run.yaml", "scenario.yaml"]


@pytest.mark.parametrize(
    "text, message",
    [
        ("bogus: 1\n", "The fields ['bogus'] were unknown to the schema"),
        ("duration: abc\n", "could not convert string to float: 'abc'"),
        ("- 1\n- 2\n", "YAML root was a <class 'list'> but should have been a dict"),
        ("", "holds no YAML document"),
        ("# only a comment\n", "holds no YAML document"),
    ],
)
def test_schema_errors_are_one_line(tmp_path, capsys, text, message):
    sc = _scenario_file(tmp_path, text)
    rc, out, err = cli(["simulate", "--scenario", sc, "--no-plots", "--out", tmp_path / "o"], capsys)
    assert rc == 2 and out == ""
    assert_one_line(err, "simulate", "scenario: ", str(sc), message)
    assert listing(tmp_path) == ["scenario.yaml"]


def test_a_repeated_key_is_found_where_drake_keeps_the_last(tmp_path):
    """Drake's yaml_load_typed takes `duration: 6` from this text; the checking loader names both lines."""
    from pydrake.common.yaml import yaml_load_typed

    text = "duration: 5\ngain: 0.2\nduration: 6\n"
    assert yaml_load_typed(schema=Scenario, data=text).duration == 6.0
    with pytest.raises(ConfigError, match=r"f.yaml line 3: key 'duration' is given twice \(first on line 1\)"):
        check_yaml_text(text, "f.yaml", "scenario")
    assert check_yaml_text("a: {b: 1}\nc: {b: 2}\n", "f.yaml", "x") == {"a": {"b": 1}, "c": {"b": 2}}


def _images(tmp_path: Path) -> dict:
    good = np.zeros((582, 782), np.uint8)
    ok, png = cv2.imencode(".png", good)
    ok2, jpg = cv2.imencode(".jpg", good)
    assert ok and ok2
    files = {
        "truncated.png": png.tobytes()[: len(png) // 2],
        "header-only.png": b"\x89PNG\r\n\x1a\n garbage",
        "text.jpg": b"not an image at all\n",
        "truncated.jpg": jpg.tobytes()[: len(jpg) // 3],
        "empty.png": b"",
    }
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
    return files


def test_image_decoder_messages_are_one_line(tmp_path, capsys):
    for name in _images(tmp_path):
        line = refused(["detect", "--scenario", "ideal", tmp_path / name], capsys, "detect",
                       f"image: cannot decode {tmp_path / name} as an image")  # fmt: skip
        assert "[ WARN" not in line and "[ERROR" not in line


def test_a_good_image_still_decodes(tmp_path):
    img = (np.arange(582 * 782) % 251).astype(np.uint8).reshape(582, 782)
    cv2.imwrite(str(tmp_path / "g.png"), img)
    assert np.array_equal(read_image_input(tmp_path / "g.png"), img)


def test_numbers_print_as_numbers():
    assert show(np.float64(0.5)) == "0.5" and show([np.float64(1.25), np.int64(3)]) == "[1.25, 3]"
    assert show(np.array([0.5, 2.0])) == "[0.5, 2.0]" and show("x") == "'x'" and show(Path("a/b")) == "a/b"
    with pytest.raises(ConfigError) as exc:
        check_number(np.float64(-0.5), "gain", 0.0)
    assert str(exc.value) == "gain: must be a finite number in [0, inf], got -0.5"
    sc = Scenario(initial_tilt_deg=[np.float64(95.0), np.float64(0.5)])
    with pytest.raises(ConfigError) as exc:
        sc.validate()
    assert str(exc.value).endswith("got [95.0, 0.5]")
    with pytest.raises(ConfigError) as exc:
        Scenario(cross=LaserCross(baseline=np.float64(-0.1))).validate()
    assert "np." not in str(exc.value) and "-0.1" in str(exc.value)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--on-limit", "stop"], "--on-limit: applies to --plant arm with --limits only"),
        (["--arm-mode", "dynamic"], "--arm-mode: applies to --plant arm only"),
        (["--limits"], "--limits: applies to --plant arm only"),
        (["--no-limits"], "--limits: applies to --plant arm only"),
        (["--plant", "arm", "--no-limits", "--on-limit", "saturate"], "--on-limit: applies to --plant arm with"),
        (["--spot-timeout", "0.5"], "--spot-timeout: applies to --sensing rendered only"),
        (["--meshcat-html", "r.html"], "--meshcat-html: the Meshcat view needs --plant arm"),
    ],
)
def test_options_that_do_not_apply_are_refused(tmp_path, capsys, argv, message):
    refused(["simulate", *argv, "--out", tmp_path / "o"], capsys, "simulate", message)
    assert listing(tmp_path) == []


def test_the_plant_of_a_run_file_decides_too(tmp_path, capsys):
    """--on-limit with a run file of the arm is accepted as far as validation; with the camera it is refused."""
    run = tmp_path / "run.yaml"
    run.write_text("plant: camera\n")
    refused(["simulate", "--config", run, "--arm-mode", "dynamic", "--out", tmp_path / "o"], capsys, "simulate",
            "--arm-mode: applies to --plant arm only")  # fmt: skip
    from ptp_drake.cli.main import run_from_args

    run.write_text("plant: arm\n")
    args = build_parser().parse_args(["simulate", "--config", str(run), "--arm-mode", "dynamic", "--out", "o"])
    assert run_from_args(args).arm_mode == "dynamic"


def test_stability_options_that_contradict_are_one_line(capsys):
    refused(["stability", "--features", "corrected", "--sensor", "nominal", "--intrinsics-error", "1.1", "1", "0", "0"],
            capsys, "stability", "intrinsics_error")  # fmt: skip
    refused(["stability", "--features", "corrected", "--latency", "2"], capsys, "stability", "latency")
    rc, out, err = cli(["stability", "--features", "corrected", "--sensor", "nominal", "--json"], capsys)
    assert rc == 0 and err == "" and json.loads(out)["stable"] is True
    assert {r.flag for r in APPLICABLE["simulate"]} >= {"--on-limit", "--arm-mode", "--limits", "--spot-timeout"}


def _sensor_file(tmp_path: Path, shift_m: float, laser: int = 2) -> Path:
    sensor = cross_sensor_file(Scenario().cross, Scenario().intrinsics)
    line = next(ln for ln in sensor.lines if ln.laser == laser)
    line.point = [line.point[0] + shift_m, line.point[1], 0.0]
    path = tmp_path / f"sensor_{shift_m:g}.yaml"
    from pydrake.common.yaml import yaml_dump_typed

    path.write_text(yaml_dump_typed(sensor))  # not save_sensor_file: it validates
    return path


def test_a_sensor_file_whose_lines_contradict_its_cross_is_refused(tmp_path, capsys):
    bad = _sensor_file(tmp_path, 10 * LINE_TOLERANCE_M)
    refused(["simulate", "--sensor", bad, "--out", tmp_path / "o"], capsys, "simulate",
            "lines[laser 2]: contradicts `cross`", "1e-05 m")  # fmt: skip
    with pytest.raises(ConfigError, match=r"lines\[laser 2\]: contradicts"):
        load_sensor_file(bad)
    # within the tolerance (a copy rounded to 1e-7 m) and exactly as written: accepted
    assert load_sensor_file(_sensor_file(tmp_path, 0.1 * LINE_TOLERANCE_M)).model == "cross"
    exact = cross_sensor_file(Scenario().cross, Scenario().intrinsics)
    save_sensor_file(exact, tmp_path / "exact.yaml")
    assert np.array_equal(load_sensor_file(tmp_path / "exact.yaml").rays()[0], exact.rays()[0])  # yaml round trip
    assert not (tmp_path / "o").exists()


# --- 5. outputs: nothing created by a refusal, a complete run survives, paths stay inside --out ------------------


@pytest.mark.parametrize(
    "argv, text",
    [
        (["--sensing", "rendered", "--period", "0"], "period: the rendered camera takes frames at the control"),
        (["--sensor", "missing.yaml"], "sensor: file missing.yaml does not exist"),
        (["--plant", "arm", "--meshcat-html", "../../x.html"], "--meshcat-html: ../../x.html leaves --out"),
        (["--duration", "1e9"], "duration: at most 250000 control periods"),
    ],
)
def test_a_refusal_creates_no_directory(tmp_path, monkeypatch, capsys, argv, text):
    monkeypatch.chdir(tmp_path)
    refused(["simulate", *argv, "--out", tmp_path / "a" / "b" / "out"], capsys, "simulate", text)
    assert listing(tmp_path) == []


def _complete_run(tmp_path, capsys) -> tuple[Path, dict]:
    out = tmp_path / "out"
    rc, _, _ = cli(["simulate", "--duration", "2", "--out", out], capsys)
    assert rc == 1  # time_limit at 2 s: a complete run that did not converge
    (out / "notes.txt").write_text("mine")
    return out, {p: (out / p).read_bytes() for p in listing(out) if (out / p).is_file()}


def test_an_interrupted_run_leaves_a_complete_one(tmp_path, capsys, monkeypatch):
    out, before = _complete_run(tmp_path, capsys)
    assert {"servo.png", "image.png", "summary.json", "trajectory.csv", "run.yaml", "notes.txt"} <= set(before)
    import ptp_drake.simulate as sim

    monkeypatch.setattr(sim, "advance", lambda s, d: ("interrupted", "interrupted (Ctrl-C) at t = 0.5 s"))
    rc, _, err = cli(["simulate", "--duration", "3", "--out", out], capsys)
    assert rc == 130 and err.count("\n") == 1 and "keeps its previous complete run" in err
    assert {p: (out / p).read_bytes() for p in listing(out)} == before


def test_ctrl_c_while_writing_leaves_the_previous_run(tmp_path, capsys, monkeypatch):
    out, before = _complete_run(tmp_path, capsys)
    import ptp_drake.plotting as plotting

    def interrupt(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(plotting, "plot_result", interrupt)
    rc, _, err = cli(["simulate", "--duration", "3", "--out", out], capsys)
    assert rc == 130 and err.count("\n") == 1 and "interrupted while writing" in err and "is as it was" in err
    assert {p: (out / p).read_bytes() for p in listing(out)} == before  # no stage left either


def test_a_finished_run_replaces_only_its_own_files(tmp_path, capsys):
    out, before = _complete_run(tmp_path, capsys)
    rc, _, _ = cli(["simulate", "--duration", "3", "--no-plots", "--out", out], capsys)
    assert rc == 1 and listing(out) == ["notes.txt", "run.yaml", "summary.json", "trajectory.csv"]
    assert json.loads((out / "summary.json").read_text())["sim_time_s"] == pytest.approx(3.0, abs=0.041)
    assert (out / "notes.txt").read_text() == "mine"


def test_an_interrupted_run_into_a_new_directory_is_written_incomplete(tmp_path, capsys, monkeypatch):
    import ptp_drake.simulate as sim

    monkeypatch.setattr(sim, "advance", lambda s, d: ("interrupted", "interrupted (Ctrl-C) at t = 0 s"))
    rc, _, err = cli(["simulate", "--out", tmp_path / "new"], capsys)
    assert rc == 130 and "holds the incomplete run" in err
    assert json.loads((tmp_path / "new" / "summary.json").read_text())["complete"] is False


def test_meshcat_html_stays_inside_out_unless_absolute(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "a" / "b"
    base = ["simulate", "--plant", "arm", "--duration", "0.2", "--no-plots", "--out", out]
    for bad in ("../../x.html", "../x.html", "sub/../../x.html"):
        refused([*base, "--meshcat-html", bad], capsys, "simulate", "leaves --out")
    assert listing(tmp_path) == []
    rc, _, _ = cli([*base, "--meshcat-html", "sub/./rec.html"], capsys)
    assert rc == 1 and (out / "sub" / "rec.html").stat().st_size > 1000
    absolute = tmp_path / "elsewhere" / "rec.html"
    rc, _, _ = cli([*base, "--meshcat-html", absolute], capsys)
    assert rc == 1 and absolute.stat().st_size > 1000
    assert json.loads((out / "summary.json").read_text())["meshcat_html"] == str(absolute)
    assert not any(p.name.startswith(".") for p in tmp_path.rglob("*"))  # no stage or temporary file left


def test_staged_files_keep_the_previous_ones_on_failure(tmp_path):
    out = tmp_path / "o"
    with outputs.staged_dir(out, markers=("s.json",), owned=("a.txt", "s.json")) as stage:
        (stage / "a.txt").write_text("1")
        (stage / "s.json").write_text("{}")
    (out / "other").write_text("x")
    with pytest.raises(RuntimeError), outputs.staged_dir(out, markers=("s.json",), owned=("a.txt", "s.json")) as st:
        (st / "a.txt").write_text("2")
        raise RuntimeError("while writing")
    assert listing(out) == ["a.txt", "other", "s.json"] and (out / "a.txt").read_text() == "1"
    with pytest.raises(RuntimeError), outputs.staged_dir(tmp_path / "n" / "m", owned=("a.txt",)):
        raise RuntimeError("before anything was written")
    assert not (tmp_path / "n").exists()


# --- 6. compressed or binary text inputs --------------------------------------------------------------------------


def test_a_gzip_file_named_csv_or_yaml_is_refused_in_one_line(tmp_path, capsys):
    csv = tmp_path / "obs.csv"
    csv.write_bytes(gzip.compress(b"view,nx,ny,nz,d,laser,u,v\n"))
    with pytest.raises(ConfigError, match=r"observations: .*obs.csv is a gzip-compressed file, not text"):
        read_text_input(csv, "observations")
    sc = tmp_path / "s.yaml"
    sc.write_bytes(gzip.compress(b"duration: 5\n"))
    refused(["simulate", "--scenario", sc, "--out", tmp_path / "o"], capsys, "simulate", "gzip-compressed")
    sc.write_bytes(b"duration: 5\nname: \xff\xfe\n")
    refused(["simulate", "--scenario", sc, "--out", tmp_path / "o"], capsys, "simulate", "not UTF-8 text", "line 2")
    sc.write_bytes(b"duration: 5\x00\n")
    refused(["simulate", "--config", sc, "--out", tmp_path / "o"], capsys, "simulate", "config: ", "NUL bytes")
    assert listing(tmp_path) == ["obs.csv", "s.yaml"]

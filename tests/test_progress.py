"""The progress bar: tqdm on a terminal, one line into a file or a pipe."""

import io
import re

from ptp_drake.progress import LABEL_WIDTH, Progress


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_log_gets_one_line_and_no_carriage_return():
    log = io.StringIO()
    with Progress(70, "reproduce", stream=log) as bar:
        for i in range(70):
            bar.update(label=f"reproduce: run {i}")
    out = log.getvalue()
    assert "\r" not in out
    assert out.count("\n") == 1 and out.endswith("\n")
    assert out.startswith("reproduce: 70/70 in ")


def test_a_terminal_gets_the_last_state_once_and_a_fixed_bar_position():
    tty = _Terminal()
    with Progress(5, "maps", stream=tty, min_interval=0.0) as bar:
        bar.update(2, label="maps corrected")
        bar.update(3, label="maps a label much longer than the label width of the bar " * 2)
    out = tty.getvalue()
    # what a terminal shows: each line as left by its last carriage return
    shown = [line.split("\r")[-1] for line in out.split("\n")]
    assert shown[-1] == "" and len(shown) == 2  # one line, ended once
    assert "5/5" in shown[0] and "100%" in shown[0]
    frames = [f for f in out.replace("\n", "").split("\r") if f.strip()]
    # the bar starts at the same column in every frame, whatever the label
    assert {f.index("%|") for f in frames} == {LABEL_WIDTH + 4}


def test_quiet_writes_nothing():
    log = _Terminal()
    with Progress(3, "maps", stream=log, enabled=False) as bar:
        bar.update(3)
    assert log.getvalue() == ""


def test_maps_into_a_log_file_writes_one_progress_line(tmp_path):
    """The command line end to end: stderr redirected to a file gets one line, no carriage return."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")]))
    args = ["maps", "--out", str(tmp_path / "m"), "--n", "5", "--angles", "5", "--depths", "0.6"]
    args += ["--features", "points", "--no-global"]
    with open(tmp_path / "err.log", "w") as err:
        rc = subprocess.run(
            [sys.executable, "-m", "ptp_drake.cli", *args], stderr=err, stdout=subprocess.DEVNULL, env=env
        )
    log = (tmp_path / "err.log").read_text()
    assert rc.returncode == 0
    assert "\r" not in log and log.count("\n") == 1
    assert re.fullmatch(r"maps: (\d+)/\1 in \d+\.\d s\n", log)  # every unit done, one line

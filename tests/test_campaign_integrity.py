"""Campaign files that cannot lie: damaged chunks are run again, stray ones ignored, a corrupt campaign.json or a
busy directory refused; limits on every count; scheduler addresses probed within a bound; Ctrl-C under Dask.

The reference is one undamaged campaign (batched route, 2 feature sets x 12 runs in chunks of 4), built once
per module; every damaged copy is resumed in this process and compared with it byte for byte. A chunk is
"intact" for these tests when its CSV has the reference's bytes and its JSON records the test's own SHA-256 of
them (hashlib here) and the chunk's run range.
"""

from __future__ import annotations

import hashlib
import http.server
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import textwrap
import threading
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ptp_drake.campaign.executor import SCHEDULER_TIMEOUT_S, available_cores, connect
from ptp_drake.campaign.run import CampaignInterrupted, run_campaign
from ptp_drake.campaign.spec import CampaignSpec
from ptp_drake.cli.main import main
from ptp_drake.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
FEATURES, RUNS, CHUNK = ("corrected", "points"), 12, 4
#: The reference campaign's command line (without --out).
ARGS = ["campaign", "--features", *FEATURES, "--scenario", "misaligned", "--runs", str(RUNS), "--seed", "5"]
ARGS += ["--translation-std", "0.02", "--rotation-std", "5", "--noise", "0.5", "--max-tilt", "30"]
ARGS += ["--duration", "2", "--chunk-size", str(CHUNK), "--workers", "0", "--quiet", "--no-figures"]
KEYS = [f"{f}__constant__{a:08d}" for f in FEATURES for a in range(0, RUNS, CHUNK)]


def _resume(out: Path, *extra: str) -> list[str]:
    return ["campaign", "--resume", "--out", str(out), "--workers", "0", "--quiet", "--no-figures", *extra]


@pytest.fixture(scope="module")
def ref(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("campaign") / "ref"
    assert main([*ARGS, "--out", str(out)]) == 0
    assert sorted(p.stem for p in (out / "chunks").glob("*.json")) == sorted(KEYS)
    return out


def _copy(ref: Path, dest: Path) -> Path:
    shutil.copytree(ref, dest)
    return dest


def _intact_rows(out: Path, ref: Path, keys: list[str] = KEYS, chunk: int = CHUNK) -> int:
    """Rows of the chunks that are intact (CSV bytes of the reference, JSON with its hash and range)."""
    n = 0
    for key in keys:
        csv_path, json_path = out / "chunks" / f"{key}.csv", out / "chunks" / f"{key}.json"
        try:
            data, meta = csv_path.read_bytes(), json.loads(json_path.read_bytes())
        except (OSError, ValueError):
            continue
        start = int(key.rsplit("__", 1)[1])
        ok = data == (ref / "chunks" / f"{key}.csv").read_bytes()
        ok = ok and isinstance(meta, dict) and meta.get("csv_sha256") == hashlib.sha256(data).hexdigest()
        if ok and meta.get("start") == start and meta.get("stop") == start + chunk:
            n += chunk
    return n


def _files(out: Path) -> dict:
    return {p.relative_to(out): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file() and p.suffix != ".lock"}


def _err_lines(capsys) -> list[str]:
    return capsys.readouterr().err.strip().splitlines()


# --- resume: one damaged chunk of each kind ----------------------------------------------------------------

DAMAGES = {
    "emptied": lambda c: (c / f"{KEYS[1]}.csv").write_bytes(b""),
    "garbage": lambda c: (c / f"{KEYS[1]}.csv").write_bytes(b"garbage,,x\n"),
    "deleted": lambda c: (c / f"{KEYS[1]}.csv").unlink(),
    "truncated": lambda c: (c / f"{KEYS[1]}.csv").write_bytes((c / f"{KEYS[1]}.csv").read_bytes()[:300]),
    "nan": lambda c: (c / f"{KEYS[1]}.csv").write_text(_nan_cell((c / f"{KEYS[1]}.csv").read_text())),
    "corrupt json": lambda c: (c / f"{KEYS[1]}.json").write_text("{"),
    "other range": lambda c: shutil.copy(c / f"{KEYS[0]}.json", c / f"{KEYS[1]}.json"),
}


def _nan_cell(text: str) -> str:
    """The chunk with t_end of its first row replaced by nan."""
    lines = text.splitlines()
    head = lines[0].split(",")
    cells = lines[1].split(",")
    cells[head.index("t_end")] = "nan"
    lines[1] = ",".join(cells)
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("damage", list(DAMAGES))
def test_a_damaged_chunk_is_run_again_and_named(ref, tmp_path, capsys, damage):
    """Exit 0, one stderr line naming the chunk and why, runs.csv and summary.json of all 24 rows again."""
    out = _copy(ref, tmp_path / "c")
    DAMAGES[damage](out / "chunks")
    assert _intact_rows(out, ref) == 2 * RUNS - CHUNK
    capsys.readouterr()
    assert main(_resume(out)) == 0
    lines = _err_lines(capsys)
    err = [line for line in lines if line.startswith("campaign: chunk")]
    assert len(lines) == 2 and lines[1].startswith("campaign: ") and " s wall -> " in lines[1]
    assert len(err) == 1 and KEYS[1] in err[0] and err[0].endswith("it is run again"), err
    assert (out / "runs.csv").read_bytes() == (ref / "runs.csv").read_bytes()
    assert [g["runs"] for g in json.loads((out / "summary.json").read_text())["groups"]] == [RUNS, RUNS]
    assert _intact_rows(out, ref) == 2 * RUNS


def test_nan_cell_with_a_matching_checksum_is_still_refused(ref, tmp_path, capsys):
    """A chunk whose CSV holds nan where the schema needs a finite number, its checksum rewritten to match."""
    out = _copy(ref, tmp_path / "c")
    c = out / "chunks"
    data = _nan_cell((c / f"{KEYS[2]}.csv").read_text()).encode()
    (c / f"{KEYS[2]}.csv").write_bytes(data)
    meta = json.loads((c / f"{KEYS[2]}.json").read_text())
    meta.update(csv_sha256=hashlib.sha256(data).hexdigest(), csv_bytes=len(data))
    rest = {k: v for k, v in meta.items() if k != "json_sha256"}
    meta["json_sha256"] = hashlib.sha256(json.dumps(rest, sort_keys=True).encode()).hexdigest()
    (c / f"{KEYS[2]}.json").write_text(json.dumps(meta))
    capsys.readouterr()
    assert main(_resume(out)) == 0
    err = [line for line in _err_lines(capsys) if line.startswith("campaign: chunk")]
    assert len(err) == 1 and KEYS[2] in err[0] and "t_end = 'nan' is not a finite number" in err[0]
    assert (out / "runs.csv").read_bytes() == (ref / "runs.csv").read_bytes()
    assert "nan" not in (out / "runs.csv").read_text()


def test_a_stray_chunk_is_reported_and_left_out(ref, tmp_path, capsys):
    """A chunk of runs 12-15 (outside the 12 runs) and one on no chunk boundary: ignored, 24 rows, not 28."""
    out = _copy(ref, tmp_path / "c")
    c = out / "chunks"
    for stem in ("corrected__constant__00000012", "points__constant__00000002"):
        shutil.copy(c / f"{KEYS[0]}.csv", c / f"{stem}.csv")
        shutil.copy(c / f"{KEYS[0]}.json", c / f"{stem}.json")
    capsys.readouterr()
    assert main(_resume(out)) == 0
    err = [line for line in _err_lines(capsys) if line.startswith("campaign: chunk")]
    assert len(err) == 2 and all(line.endswith("is not a chunk of this campaign; ignored") for line in err)
    assert (out / "runs.csv").read_bytes() == (ref / "runs.csv").read_bytes()
    assert (c / "corrected__constant__00000012.csv").is_file()  # reported, not deleted


def test_emptied_chunk_of_a_complete_campaign_never_shrinks_the_result(ref, tmp_path, capsys):
    """A complete directory with one emptied chunk: runs.csv and summary.json keep all 24 rows."""
    out = _copy(ref, tmp_path / "c")
    (out / "chunks" / f"{KEYS[4]}.csv").write_bytes(b"")
    assert main(_resume(out)) == 0
    assert (out / "runs.csv").read_bytes() == (ref / "runs.csv").read_bytes()
    groups = json.loads((out / "summary.json").read_text())["groups"]
    assert [g["runs"] for g in groups] == [RUNS, RUNS]


@pytest.mark.parametrize("content", [b"{", b"", b"[1, 2]", b'{"spec": {"runs": "many"}}'])
def test_corrupt_campaign_json_is_a_one_line_refusal(ref, tmp_path, capsys, content):
    out = _copy(ref, tmp_path / "c")
    (out / "campaign.json").write_bytes(content)
    before = _files(out)
    capsys.readouterr()
    assert main(_resume(out)) == 2
    err = _err_lines(capsys)
    assert len(err) == 1 and "campaign.json is not a readable campaign file" in err[0] and "Traceback" not in err[0]
    assert _files(out) == before


def test_edited_campaign_json_is_refused_by_its_hash(ref, tmp_path, capsys):
    """campaign.json with another seed but the old campaign_sha256: refused, nothing rewritten."""
    out = _copy(ref, tmp_path / "c")
    state = json.loads((out / "campaign.json").read_text())
    state["spec"]["seed"] = 6
    (out / "campaign.json").write_text(json.dumps(state))
    before = _files(out)
    capsys.readouterr()
    assert main(_resume(out)) == 2
    err = _err_lines(capsys)
    assert len(err) == 1 and "campaign_sha256 does not match its content" in err[0]
    assert _files(out) == before


def test_a_second_process_is_refused_by_the_lock(ref, tmp_path, capsys):
    """Another process holds flock on campaign.lock (plain fcntl here): one line, exit 2, nothing written."""
    out = _copy(ref, tmp_path / "c")
    (out / "chunks" / f"{KEYS[0]}.csv").write_bytes(b"")  # work that a resume would do
    holder = textwrap.dedent(
        f"""
        import fcntl, os, sys, time
        fd = os.open({str(out / "campaign.lock")!r}, os.O_RDWR | os.O_CREAT)
        fcntl.flock(fd, fcntl.LOCK_EX)
        os.ftruncate(fd, 0); os.write(fd, b"%d\\n" % os.getpid())
        print("locked", flush=True)
        sys.stdin.read()
        """
    )
    p = subprocess.Popen([sys.executable, "-c", holder], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "locked"
        before = _files(out)
        capsys.readouterr()
        assert main(_resume(out)) == 2
        err = _err_lines(capsys)
        assert len(err) == 1 and f"in use by another campaign process (pid {p.pid}" in err[0]
        assert _files(out) == before
    finally:
        p.communicate("")
    assert main(_resume(out)) == 0  # the lock released with its process
    assert (out / "runs.csv").read_bytes() == (ref / "runs.csv").read_bytes()


def test_interrupted_in_process_campaign_keeps_verified_chunks(ref, tmp_path):
    """Ctrl-C (KeyboardInterrupt) after the third chunk: CampaignInterrupted counts 3 of 6, resume completes."""
    spec = CampaignSpec(
        features=list(FEATURES), scenario="misaligned", runs=RUNS, seed=5, translation_std=0.02, rotation_std=5.0,
        noise=0.5, max_tilt=30.0, duration=2.0, chunk_size=CHUNK, workers=0,
    )  # fmt: skip
    seen = []

    def stop(res):
        seen.append(res.key)
        if len(seen) == 3:
            raise KeyboardInterrupt

    with pytest.raises(CampaignInterrupted) as info:
        run_campaign(spec, tmp_path / "c", progress=False, figures=False, on_chunk=stop)
    assert (info.value.verified, info.value.total) == (3, 6)
    assert _intact_rows(tmp_path / "c", ref) == 3 * CHUNK
    assert not (tmp_path / "c" / "runs.csv").exists()
    run_campaign(spec, tmp_path / "c", resume=True, progress=False, figures=False)
    assert (tmp_path / "c" / "runs.csv").read_bytes() == (ref / "runs.csv").read_bytes()


# --- the property: any damage is repaired byte for byte, or refused --------------------------------------------

_target = st.sampled_from([*(f"{k}.csv" for k in KEYS), *(f"{k}.json" for k in KEYS), "campaign.json", "runs.csv"])
_damage = st.one_of(
    st.tuples(st.just("empty"), _target, st.just(0)),
    st.tuples(st.just("delete"), _target, st.just(0)),
    st.tuples(st.just("truncate"), _target, st.floats(0.0, 0.99)),
    st.tuples(st.just("edit"), _target, st.integers(0, 10**6)),
    st.tuples(st.just("duplicate rows"), st.sampled_from([f"{k}.csv" for k in KEYS]), st.just(0)),
    st.tuples(st.just("copy over"), _target, st.integers(0, len(KEYS) - 1)),
    st.tuples(st.just("stray"), st.sampled_from(KEYS), st.sampled_from([12, 16, 2])),
)


def _apply(out: Path, kind: str, target: str, arg) -> None:
    path = out / target if target in ("campaign.json", "runs.csv") else out / "chunks" / target
    if kind == "stray":
        f, law, _ = target.split("__")
        for ext in (".csv", ".json"):
            shutil.copy(out / "chunks" / f"{target}{ext}", out / "chunks" / f"{f}__{law}__{arg:08d}{ext}")
        return
    if not path.exists():
        return
    data = path.read_bytes()
    if kind == "empty":
        path.write_bytes(b"")
    elif kind == "delete":
        path.unlink()
    elif kind == "truncate":
        path.write_bytes(data[: int(arg * len(data))])
    elif kind == "edit" and data:
        i = arg % len(data)
        path.write_bytes(data[:i] + bytes([data[i] ^ (1 + arg % 255)]) + data[i + 1 :])
    elif kind == "duplicate rows" and b"\n" in data:
        path.write_bytes(data + data.split(b"\n", 1)[1])
    elif kind == "copy over" and path.parent.name == "chunks":
        src = out / "chunks" / f"{KEYS[arg]}{path.suffix}"
        if src != path:
            shutil.copy(src, path)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(damages=st.lists(_damage, min_size=1, max_size=4))
def test_resume_repairs_any_damage_byte_for_byte_or_refuses(ref, capsys, damages):
    with tempfile.TemporaryDirectory() as tmp:
        out = _copy(ref, Path(tmp) / "c")
        for d in damages:
            _apply(out, *d)
        state_ok = (out / "campaign.json").read_bytes() == (ref / "campaign.json").read_bytes()
        found = _intact_rows(out, ref)
        before = _files(out)
        capsys.readouterr()
        rc = main(_resume(out))
        err = _err_lines(capsys)
        assert all("Traceback" not in line for line in err)
        if rc == 0:
            assert (out / "runs.csv").read_bytes() == (ref / "runs.csv").read_bytes()
            assert _intact_rows(out, ref) == 2 * RUNS
            chunk_lines = [line for line in err if line.startswith("campaign: chunk")]
            for key in KEYS:  # a chunk whose CSV bytes changed is named, once
                csv_path = out / "chunks" / f"{key}.csv"
                if before.get(csv_path.relative_to(out)) not in (None, (ref / "chunks" / f"{key}.csv").read_bytes()):
                    assert sum(key in line for line in chunk_lines) == 1
        else:
            assert rc == 2 and not state_ok, err  # only a damaged campaign.json is refused
            assert len(err) == 1 and "campaign.json" in err[0]
            assert _files(out) == before
            assert _intact_rows(out, ref) == found


# --- limits: checked before any work, the reason in the message -------------------------------------------------


@pytest.mark.parametrize(
    "extra, match",
    [
        (["--runs", "1000000000000"], "at most 1,000,000 (runs.csv is assembled in memory"),
        (["--runs", "600000", "--features", "corrected", "points"], "make 1200000 rows; at most 1,000,000"),
        (["--workers", "100000"], "at most the"),
        (["--workers", str(available_cores() + 1)], f"must be in [0, {available_cores()}]"),
        (["--workers", "-1"], "must be in [0,"),
        (["--chunk-size", "10001"], "chunk-size: must be in [0, 10000] runs"),
        (["--runs", "200000", "--chunk-size", "1"], "make 200000 chunks; at most 100000"),
        (["--scheduler", "http://127.0.0.1:8787"], "is a web address (the dashboard's)"),
        (["--scheduler", "inproc://10.0.0.1/1/2"], "inproc:// lives inside one process"),
        (["--scheduler", "ucx://127.0.0.1:8786"], "scheme ucx:// of"),
        (["--scheduler", "tcp://127.0.0.1:99999"], "PORT in [1, 65535]"),
        (["--scheduler", "127.0.0.1:8786"], "expected an address like tcp://HOST:PORT"),
        (["--run", "3"], "--run K applies to --replay DIR only"),
    ],
)
def test_limits_and_options_that_do_not_apply_are_refused(tmp_path, capsys, extra, match):
    args = ["campaign", "--runs", "5", "--quiet", "--no-figures", "--out", str(tmp_path / "o"), *extra]
    if "--workers" not in extra and "--scheduler" not in extra:
        args += ["--workers", "0"]
    assert main(args) == 2
    err = _err_lines(capsys)
    assert len(err) == 1 and match in err[0], err
    assert not (tmp_path / "o").exists()  # refused before any file


def test_help_states_the_limits(capsys):
    with pytest.raises(SystemExit):
        main(["campaign", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "<= 1,000,000" in text and f"here {available_cores()}" in text and "0 .. 10,000" in text
    assert f"within {SCHEDULER_TIMEOUT_S:g} s" in text


def test_replay_refuses_the_options_of_a_run(ref, capsys):
    assert main(["campaign", "--replay", str(ref), "--run", "1", "--runs", "7", "--workers", "0"]) == 2
    err = _err_lines(capsys)
    assert len(err) == 1 and "--runs, --workers do not apply to --replay DIR --run K" in err[0]


# --- scheduler endpoints on 127.0.0.1 ---------------------------------------------------------------------------


@pytest.fixture
def http_port():
    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), http.server.BaseHTTPRequestHandler)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    yield srv.server_address[1]
    srv.shutdown()
    srv.server_close()


@pytest.fixture
def banner_port():
    """A service that speaks first (like SSH): its first bytes are text, not a Dask frame."""
    sock = socket.create_server(("127.0.0.1", 0))
    stop = threading.Event()

    def serve():
        sock.settimeout(0.2)
        while not stop.is_set():
            try:
                c, _ = sock.accept()
            except OSError:
                continue
            with c:
                c.sendall(b"SSH-2.0-OpenSSH_9.6\r\n")
                time.sleep(0.2)

    threading.Thread(target=serve, daemon=True).start()
    yield sock.getsockname()[1]
    stop.set()
    sock.close()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _scheduler_refusal(tmp_path, capsys, address: str) -> tuple[str, float]:
    """The CLI's one line (exit 2, nothing written) and the time ``connect`` alone takes to refuse (s)."""
    args = ["campaign", "--runs", "4", "--scheduler", address, "--quiet", "--no-figures", "--out", str(tmp_path / "o")]
    assert main(args) == 2
    err = _err_lines(capsys)
    assert len(err) == 1 and "Traceback" not in err[0], err
    assert not (tmp_path / "o").exists()
    t0 = time.monotonic()
    with pytest.raises(ConfigError, match="scheduler: "):
        connect(address)
    return err[0], time.monotonic() - t0


def test_http_server_at_a_tcp_address_is_refused_within_the_bound(tmp_path, capsys, http_port):
    """An HTTP server waits for a request: no Dask handshake within SCHEDULER_TIMEOUT_S, then one line."""
    line, dt = _scheduler_refusal(tmp_path, capsys, f"tcp://127.0.0.1:{http_port}")
    assert "sent no Dask handshake within 5 s" in line
    assert SCHEDULER_TIMEOUT_S - 0.1 < dt < SCHEDULER_TIMEOUT_S + 1  # the probe's deadline, not Dask's 30 s


def test_a_service_that_speaks_first_is_no_dask_scheduler(tmp_path, capsys, banner_port):
    line, dt = _scheduler_refusal(tmp_path, capsys, f"tcp://127.0.0.1:{banner_port}")
    assert "is not a Dask scheduler: its first bytes b'SSH-2.0-' are no Dask frame" in line
    assert dt < SCHEDULER_TIMEOUT_S / 2  # on its first bytes, not at the deadline


def test_tls_without_certificates_is_refused(tmp_path, capsys, http_port):
    line, _ = _scheduler_refusal(tmp_path, capsys, f"tls://127.0.0.1:{http_port}")
    assert "tls:// needs the cluster's certificates in Dask's configuration" in line


def test_a_closed_port_is_refused_at_once(tmp_path, capsys):
    address = f"tcp://127.0.0.1:{_free_port()}"
    line, dt = _scheduler_refusal(tmp_path, capsys, address)
    assert f"cannot reach the Dask scheduler at {address} within 5 s" in line
    assert dt < SCHEDULER_TIMEOUT_S / 2  # connection refused at once


def test_a_scheduler_without_workers_is_refused(tmp_path, capsys):
    from distributed import LocalCluster

    with LocalCluster(n_workers=0, processes=True, host="127.0.0.1", dashboard_address=None) as cluster:
        line, dt = _scheduler_refusal(tmp_path, capsys, cluster.scheduler_address)
    assert "has no worker (waited 5 s)" in line and SCHEDULER_TIMEOUT_S - 0.1 < dt < 2 * SCHEDULER_TIMEOUT_S + 1


# --- Ctrl-C under Dask ------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_ctrl_c_under_dask_prints_one_line_and_keeps_consistent_chunks(tmp_path):
    """SIGINT to the process group (as a terminal's Ctrl-C) of `campaign --workers 2` once chunks are written:
    exit 130, one stderr line, and every chunk on disk is that of an in-process run (resume: tested above)."""
    args = [*ARGS, "--runs", "40", "--duration", "8", "--chunk-size", "2"]  # 40 chunks of 2 runs of 200 steps
    ref = tmp_path / "ref"
    assert main([*args, "--out", str(ref)]) == 0
    keys = [f"{f}__constant__{a:08d}" for f in FEATURES for a in range(0, 40, 2)]
    out = tmp_path / "c"
    cmd = [sys.executable, "-m", "ptp_drake.cli", *args, "--out", str(out)]
    cmd[len(cmd) - 1 - cmd[::-1].index("--workers") + 1] = "2"
    p = subprocess.Popen(cmd, env=dict(os.environ, PYTHONPATH=str(ROOT)), stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, start_new_session=True)  # fmt: skip
    t0 = time.monotonic()
    while time.monotonic() - t0 < 240 and p.poll() is None and len(list((out / "chunks").glob("*.json"))) < 2:
        time.sleep(0.02)
    os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=120)
    lines = err.strip().splitlines()
    assert p.returncode == 130 and len(lines) == 1, err
    assert lines[0].startswith("ptp-drake campaign: interrupted; ") and "continue with --resume" in lines[0]
    done = int(lines[0].split("; ")[1].split(" of ")[0])
    assert 2 <= done < len(keys) and _intact_rows(out, ref, keys, chunk=2) == done * 2
    assert not list((out / "chunks").glob(".*.tmp")) and not (out / "runs.csv").exists()

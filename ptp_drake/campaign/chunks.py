"""The files of a campaign directory: written atomically, verified on resume, kept off by a lock.

* ``campaign.json`` holds the campaign (its result-determining fields and base scenario), the routes, the
  chunk sizes and ``campaign_sha256``, the hash of the first two and of the runs.csv columns.
* A chunk is ``chunks/<features>__<law>__<start>.csv`` (the runs.csv rows of runs [start, stop)) and its
  ``.json``, written after the CSV: the chunk's feature set, law, route, ``start``, ``stop``, ``campaign_sha256``,
  ``csv_sha256`` and ``csv_bytes`` (of the CSV's bytes), its compute time, and ``json_sha256`` over the rest.
* ``campaign.lock``: ``fcntl.flock`` on it keeps a second process off the directory.

:func:`verify_chunk` accepts a chunk only if both checksums match, its JSON names the campaign's hash and the
planned run range, and its CSV has the runs.csv header, one row per run of the range in order, the chunk's
feature set, law, route and sensing, integers and finite numbers where the columns require them, and a
``converged`` flag that agrees with ``reason``. The checksums catch damage (truncation, a lost write, an
edit), not forgery: an edit that also rewrites both checksums is not detectable without re-running.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import io
import json
import math
import os
import signal
from collections.abc import Iterator
from pathlib import Path

from ..errors import REASONS, ConfigError
from ..outputs import atomic_write_bytes

#: Version of the chunk and campaign.json formats (chunks without it are redone).
FORMAT = 2
#: Columns of runs.csv (``d<i>x``, ``d<i>y``: direction error of laser i about X and Y of L, deg).
COLUMNS = (
    ["run", "features", "law", "route", "tx", "ty", "tz", "roll", "pitch", "yaw"]
    + [f"d{i}{a}" for i in range(1, 5) for a in "xy"]
    + ["ku", "kv", "u0", "v0", "tilt_x", "tilt_y", "tilt", "distance", "latency_frames", "drop_rate", "sensing"]
    + ["seed"]
    + ["reason", "converged", "final_error_ratio", "t_end", "steps"]
)
#: Lens coefficients in OpenCV's order: ``lens_<name>`` columns (after ``seed``) hold a run's drawn error of the
#: estimated lens, only in a campaign that draws it (``distortion_std``): the others keep COLUMNS and their hash.
LENS_COEFFICIENTS = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")


def columns(lens: int = 0, lasers: int = 4) -> list[str]:
    """runs.csv's columns with ``lens`` drawn lens coefficients and ``lasers`` lasers' direction errors
    (0 and 4: COLUMNS itself)."""
    cols = COLUMNS
    if lasers != 4:
        a, b = COLUMNS.index("d1x"), COLUMNS.index("d4y") + 1
        cols = cols[:a] + [f"d{i}{x}" for i in range(1, lasers + 1) for x in "xy"] + cols[b:]
    if not lens:
        return cols
    i = cols.index("seed") + 1
    return cols[:i] + [f"lens_{c}" for c in LENS_COEFFICIENTS[:lens]] + cols[i:]


def _is_direction_column(name: str) -> bool:
    """``d<i>x`` or ``d<i>y``: a laser's direction error."""
    return len(name) >= 3 and name[0] == "d" and name[-1] in "xy" and name[1:-1].isdigit()


#: Columns that must hold an integer >= 0.
INT_COLUMNS = ("run", "latency_frames", "seed", "converged", "steps")
#: Columns that must hold a finite number (``final_error_ratio`` may also be empty: no sample).
FINITE_COLUMNS = tuple(COLUMNS[4 : COLUMNS.index("latency_frames")]) + ("drop_rate", "t_end")
#: End reasons a row may hold (those of simulate, and the campaign's invalid_goal).
ROW_REASONS = frozenset(REASONS) | {"invalid_goal"}
#: The lock file of a campaign directory.
LOCK_NAME = "campaign.lock"


def sha256(data: bytes) -> str:
    """Hex SHA-256 of ``data``."""
    return hashlib.sha256(data).hexdigest()


def campaign_hash(identity: dict, base_yaml: str) -> str:
    """``campaign_sha256``: the hash of the result-determining fields, the base scenario and the columns."""
    cols = columns(len(identity.get("distortion_std", [])))  # the field is in the identity only when drawn
    blob = json.dumps({"spec": identity, "base_scenario_yaml": base_yaml, "columns": cols}, sort_keys=True)
    return sha256(blob.encode())


@contextlib.contextmanager
def deferred_sigint() -> Iterator[None]:
    """Hold a Ctrl-C (SIGINT) until the block ends, then raise KeyboardInterrupt (main thread only)."""
    pending: list[int] = []
    try:
        old = signal.signal(signal.SIGINT, lambda signum, frame: pending.append(signum))
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
    if pending and old in (signal.default_int_handler, signal.SIG_DFL):
        raise KeyboardInterrupt
    if pending and callable(old):
        old(signal.SIGINT, None)


def csv_bytes(rows: list[list[str]], cols: list[str] = COLUMNS) -> bytes:
    """A chunk's CSV: the header ``cols`` and one line per row (the values never hold a comma or a quote)."""
    return ("\n".join([",".join(cols)] + [",".join(r) for r in rows]) + "\n").encode()


def _meta_hash(meta: dict) -> str:
    return sha256(json.dumps({k: v for k, v in meta.items() if k != "json_sha256"}, sort_keys=True).encode())


def write_chunk(
    chunks: Path, key: str, fields: dict, rows: list[list[str]], compute_s: float, cols: list[str] = COLUMNS
) -> None:
    """The CSV, then the JSON of one chunk (``fields``: features, law, route, start, stop, campaign_sha256).

    Ctrl-C is held until both are written, so an interrupt never leaves a CSV without its JSON."""
    data = csv_bytes(rows, cols)
    meta = dict(fields, format=FORMAT, runs=len(rows), csv_sha256=sha256(data), csv_bytes=len(data))
    meta["compute_s"] = compute_s
    meta["json_sha256"] = _meta_hash(meta)
    with deferred_sigint():
        atomic_write_bytes(chunks / f"{key}.csv", data)
        atomic_write_bytes(chunks / f"{key}.json", (json.dumps(meta) + "\n").encode())


def _read_meta(path: Path) -> tuple[dict | None, str]:
    """The chunk JSON, or None and why it cannot be used."""
    try:
        meta = json.loads(path.read_bytes())
    except json.JSONDecodeError as exc:
        return None, f"its JSON cannot be read ({exc.msg} at line {exc.lineno} column {exc.colno})"
    except (OSError, ValueError) as exc:
        return None, f"its JSON cannot be read ({type(exc).__name__})"
    if not isinstance(meta, dict):
        return None, "its JSON is not an object"
    if meta.get("format") != FORMAT:
        return None, f"its JSON is of format {meta.get('format')!r}, not {FORMAT} (no checksums)"
    if meta.get("json_sha256") != _meta_hash(meta):
        return None, "its JSON does not match its own checksum (edited)"
    return meta, ""


def _check_rows(text: str, fields: dict, sensing: str, cols: list[str]) -> tuple[list[dict] | None, str]:
    """The rows of a chunk CSV as dicts, or None and the first thing wrong with them."""
    import csv

    reader = csv.reader(io.StringIO(text))
    header = next(reader, None)
    if header != cols:
        return None, "its CSV header is not that of runs.csv"
    lines = list(reader)
    start, stop = fields["start"], fields["stop"]
    if len(lines) != stop - start:
        return None, f"its CSV has {len(lines)} rows for runs [{start}, {stop})"
    rows = []
    for i, line in enumerate(lines):
        if len(line) != len(cols):
            return None, f"row {i + 1} of its CSV has {len(line)} cells, not {len(cols)}"
        r = dict(zip(cols, line))
        why = _check_row(r, start + i, fields, sensing)
        if why:
            return None, f"row {i + 1} of its CSV: {why}"
        rows.append(r)
    return rows, ""


def _check_row(r: dict, run: int, fields: dict, sensing: str) -> str:
    for c in INT_COLUMNS:
        if not (r[c].isascii() and r[c].isdigit()):
            return f"{c} = {r[c]!r} is not an integer >= 0"
    if int(r["run"]) != run:
        return f"run {r['run']} where run {run} was expected"
    for c in ("features", "law", "route"):
        if r[c] != fields[c]:
            return f"{c} {r[c]!r}, the chunk's is {fields[c]!r}"
    if r["sensing"] != sensing:
        return f"sensing {r['sensing']!r}, the campaign's is {sensing!r}"
    drawn = tuple(k for k in r if k.startswith("lens_") or (_is_direction_column(k) and k not in FINITE_COLUMNS))
    for c in tuple(c for c in FINITE_COLUMNS if c in r) + drawn + ("final_error_ratio",):
        if c == "final_error_ratio" and r[c] == "":
            continue
        try:
            ok = math.isfinite(float(r[c]))
        except ValueError:
            ok = False
        if not ok:
            return f"{c} = {r[c]!r} is not a finite number"
    if r["reason"] not in ROW_REASONS:
        return f"reason {r['reason']!r} is not an end reason"
    if r["converged"] != str(int(r["reason"] == "converged")):
        return f"converged = {r['converged']} disagrees with reason {r['reason']}"
    return ""


def verify_chunk(
    chunks: Path, key: str, fields: dict, sensing: str, cols: list[str] = COLUMNS
) -> tuple[list[dict] | None, dict | None, str]:
    """(rows, meta, "") of a chunk that verifies; (None, None, why) of one that does not; (None, None, "") if
    neither of its files exists (a chunk not run yet)."""
    csv_path, json_path = chunks / f"{key}.csv", chunks / f"{key}.json"
    if not json_path.exists():
        return None, None, "its CSV has no JSON (the chunk's write was cut)" if csv_path.exists() else ""
    meta, why = _read_meta(json_path)
    if meta is None:
        return None, None, why
    if meta.get("campaign_sha256") != fields["campaign_sha256"]:
        return None, None, "its JSON names another campaign (campaign_sha256 differs)"
    for k in ("features", "law", "route", "start", "stop"):
        if meta.get(k) != fields[k]:
            return None, None, f"its JSON has {k} = {meta.get(k)!r} where the campaign plans {fields[k]!r}"
    try:
        data = csv_path.read_bytes()
    except OSError:
        return None, None, "its CSV is missing"
    if sha256(data) != meta.get("csv_sha256"):
        size = f"{len(data)} bytes, its JSON says {meta.get('csv_bytes')}"
        return None, None, f"its CSV does not match the checksum in its JSON ({size}): truncated or edited"
    try:
        text = data.decode()
    except UnicodeDecodeError:
        return None, None, "its CSV is not text"
    rows, why = _check_rows(text, fields, sensing, cols)
    return (rows, meta, "") if rows is not None else (None, None, why)


def stray_files(chunks: Path, keys: set[str]) -> list[str]:
    """Names of the files in ``chunks`` that belong to no chunk of the plan (temporary files are removed)."""
    stray = []
    for p in sorted(chunks.iterdir()) if chunks.is_dir() else []:
        if p.name.startswith(".") and p.name.endswith(".tmp"):
            with contextlib.suppress(OSError):
                p.unlink()  # a write cut before its os.replace
        elif not (p.suffix in (".csv", ".json") and p.stem in keys):
            stray.append(p.name)
    return stray


@contextlib.contextmanager
def campaign_lock(out: Path) -> Iterator[None]:
    """Hold ``fcntl.flock`` on ``out/campaign.lock`` (ConfigError at once if another process holds it)."""
    path = out / LOCK_NAME
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise ConfigError(f"out: cannot create {path}: {exc.strerror}") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
            raise ConfigError(
                f"out: {out} is in use by another campaign process (pid {holder}, {LOCK_NAME}); "
                "wait for it to end or choose another --out"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)  # releases the lock; the file stays (unlinking it would race with a waiting process)

"""Output locations: checked before any work, written atomically, a whole directory replaced only when complete.

Every command that writes files uses these helpers:

* :func:`output_path_arg`: the ``argparse`` type of ``--out``/``--meshcat-html`` (refuses ``""``, which
  ``Path("")`` would turn into the current directory).
* :func:`check_output_dir` / :func:`check_output_file`: ConfigError (exit 2) for an existing file, a path
  under a file, a pseudo file system (``/proc``, ``/sys``, ``/dev``), a read-only or otherwise unwritable
  location, *before* any work; the directory is created and a probe file written and removed.
* :func:`atomic_write_text` / :func:`atomic_write_json`: write to a temporary file beside the target and
  ``os.replace`` it, so a reader (or an interrupted run) never sees a half-written file.
* :func:`remove_stale`: delete the files a previous run of the same command left and this run will not
  rewrite (plots of an earlier run after ``--no-plots``).
* :func:`staged_dir`: build a whole output directory aside and swap it into place when complete, so an
  interrupted or failed run leaves the previous complete directory (or nothing): ``reproduce`` replaces the
  directory, ``simulate`` its own files.
* :func:`inside`: a relative output path (``--meshcat-html``) stays inside ``--out``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

from .errors import ConfigError

#: Pseudo file systems: writing there is never an output.
PSEUDO_FILESYSTEMS = (Path("/proc"), Path("/sys"), Path("/dev"))
#: ... except the shared-memory tmpfs, a real (if volatile) place for files.
SHM = Path("/dev/shm")


def output_path_arg(text: str) -> Path:
    """``argparse`` type of an output path: a non-empty string (``Path("")`` would be the current directory)."""
    if not isinstance(text, str) or not text.strip():
        raise argparse.ArgumentTypeError("an empty path is not an output location; give a directory or file name")
    return Path(text)


def _resolve(path, what: str) -> Path:
    if path is None or (isinstance(path, str) and not path.strip()):
        raise ConfigError(f"{what}: an empty path is not an output location; give a directory or file name")
    try:
        p = Path(path).expanduser()
    except TypeError:
        raise ConfigError(f"{what}: expected a path, got {path!r}") from None
    if str(p) == "":
        raise ConfigError(f"{what}: an empty path is not an output location")
    p = p.absolute()
    for pseudo in PSEUDO_FILESYSTEMS:
        if (p == pseudo or pseudo in p.parents) and not (p == SHM or SHM in p.parents):
            raise ConfigError(f"{what}: {path} is on the pseudo file system {pseudo}, not a place for output files")
    # The first existing ancestor must be a directory (a path under a file cannot be created).
    for parent in [p, *p.parents]:
        if parent.exists():
            if not parent.is_dir():
                if parent == p:
                    return p
                raise ConfigError(f"{what}: {path} is under {parent}, which is a file, not a directory")
            break
    return p


def check_output_dir(path, what: str = "--out", create: bool = True) -> Path:
    """The absolute output directory ``path``, probed for writing; ConfigError if it cannot hold files.

    Refused: ``""`` or None, an existing file, a path under a file, ``/proc``, ``/sys``, ``/dev``, a
    read-only or unwritable location. Call it before any work. ``create``: make the directory (and its
    parents); else nothing is created: a probe file goes into the nearest existing ancestor, so a run refused
    later leaves no empty directory.
    """
    p = _resolve(path, what)
    if p.exists() and not p.is_dir():
        raise ConfigError(f"{what}: {path} exists and is a file; give a directory")
    try:
        if create:
            p.mkdir(parents=True, exist_ok=True)
        probe_dir = next(d for d in [p, *p.parents] if d.exists())
        fd, probe = tempfile.mkstemp(prefix=".ptp-drake-probe-", dir=probe_dir)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ConfigError(f"{what}: cannot write into {path}: {exc.strerror or exc}") from None
    return p


def inside(base: Path, path, what: str) -> Path:
    """``path`` relative to the directory ``base`` (an absolute ``path`` as given); ConfigError if a relative
    ``path`` leaves ``base`` (``../x.html``): every output stays inside ``--out`` unless given absolute."""
    p = Path(path)
    if p.is_absolute():
        return p
    full = Path(os.path.normpath(Path(base).absolute() / p))
    if full != Path(base).absolute() and Path(base).absolute() not in full.parents:
        raise ConfigError(
            f"{what}: {path} leaves --out ({base}); a relative path stays inside --out, give an absolute one"
        )
    return full


def check_output_file(path, what: str) -> Path:
    """The absolute output file ``path`` (its directory created and probed); ConfigError if it cannot be written."""
    p = _resolve(path, what)
    if p.is_dir():
        raise ConfigError(f"{what}: {path} is a directory; give a file name")
    check_output_dir(p.parent, what)
    if p.exists() and not os.access(p, os.W_OK):
        raise ConfigError(f"{what}: {path} exists and is not writable")
    return p


def atomic_write_bytes(path: Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same directory, fsync and ``os.replace``: the
    file holds the old or the new contents, whatever interrupts it."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return path


def atomic_write_text(path: Path, text: str) -> Path:
    """Write ``text`` (UTF-8, newlines as given) to ``path`` atomically (:func:`atomic_write_bytes`)."""
    return atomic_write_bytes(path, text.encode())


def atomic_write_json(path: Path, obj) -> Path:
    """``obj`` as indented JSON (NaN refused: ``allow_nan=False``), written atomically."""
    return atomic_write_text(path, json.dumps(obj, indent=2, allow_nan=False) + "\n")


def remove_stale(out: Path, names: Iterable[str]) -> list[str]:
    """Delete the files ``names`` (glob patterns) in ``out``; returns the names removed."""
    removed = []
    for pattern in names:
        for f in Path(out).glob(pattern):
            if f.is_file() or f.is_symlink():
                f.unlink()
                removed.append(f.name)
    return removed


def _made_dirs(p: Path) -> list[Path]:
    """Create ``p`` and its missing parents; the directories created, deepest first."""
    missing = [d for d in [p, *p.parents] if not d.exists()]
    p.mkdir(parents=True, exist_ok=True)
    return missing


def _remove_if_empty(dirs: list[Path]) -> None:
    for d in dirs:  # deepest first
        with contextlib.suppress(OSError):
            d.rmdir()


@contextlib.contextmanager
def staged_dir(
    out, markers: Iterable[str] = (), what: str = "--out", owned: Iterable[str] | None = None
) -> Iterator[Path]:
    """Yield a fresh directory; on success swap its contents into ``out``, else delete it (and ``out`` if this
    call created it).

    Without ``owned`` (``reproduce``): the stage is a sibling of ``out`` and replaces it as a whole, so ``out``
    must be new, empty, or a previous output of the same command (one of the ``markers`` files present):
    ConfigError otherwise, and if ``out`` contains the current directory. With ``owned`` (the command's files,
    glob patterns: ``simulate``): the stage is a hidden directory inside ``out`` (same file system, works for
    ``--out .``), and on success the files of ``owned`` are removed from ``out`` and the stage's files moved in
    (``os.replace``, each atomic), the ``markers`` last; other files of ``out`` are left alone. Either way an interrupted or failed
    build leaves the previous ``out`` untouched.
    """
    final = check_output_dir(out, what, create=False)
    made = _made_dirs(final)
    try:
        if owned is not None:
            stage = Path(tempfile.mkdtemp(prefix=".ptp-drake-partial-", dir=final))
        else:
            _check_replaceable(final, out, tuple(markers), what)
            stage = Path(tempfile.mkdtemp(prefix=f".{final.name}.partial-", dir=final.parent))
    except BaseException:
        _remove_if_empty(made)
        raise
    try:
        yield stage
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        _remove_if_empty(made)
        raise
    if owned is not None:
        _move_into(stage, final, tuple(owned), tuple(markers))
        return
    os.chmod(stage, 0o755)
    old = Path(tempfile.mkdtemp(prefix=f".{final.name}.old-", dir=final.parent))
    os.rmdir(old)
    os.replace(final, old)
    os.replace(stage, final)
    shutil.rmtree(old, ignore_errors=True)


def _check_replaceable(final: Path, out, markers: tuple[str, ...], what: str) -> None:
    """ConfigError unless ``final`` may be replaced as a whole: empty or holding one of ``markers``, and not
    containing the current directory."""
    entries = [e for e in final.iterdir() if not e.name.startswith(".ptp-drake-")]
    if entries and markers and not any((final / m).exists() for m in markers):
        raise ConfigError(
            f"{what}: {out} is not empty and holds no previous output ({', '.join(markers)}); it would be "
            f"replaced as a whole: give a new or empty directory"
        )
    cwd = Path.cwd().resolve()
    if cwd == final.resolve() or final.resolve() in cwd.parents:
        raise ConfigError(f"{what}: {out} contains the current directory; give another directory")


def _move_into(stage: Path, final: Path, owned: tuple[str, ...], last: tuple[str, ...]) -> None:
    """Remove the ``owned`` files of ``final``, move every file of ``stage`` to the same place in ``final``,
    the ``last`` ones (the summary that marks a complete output) after the others."""
    remove_stale(final, owned)
    files = sorted(p for p in stage.rglob("*") if p.is_file())
    for f in sorted(files, key=lambda p: str(p.relative_to(stage)) in last):
        target = final / f.relative_to(stage)
        target.parent.mkdir(parents=True, exist_ok=True)
        os.replace(f, target)
    shutil.rmtree(stage, ignore_errors=True)

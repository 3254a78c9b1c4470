"""Input files read before any work: one ConfigError line for a file that is not what its name says.

Every command that reads a user's file goes through these helpers:

* :func:`read_text_input`: a text file (UTF-8): a missing file, a directory, a compressed or binary file
  (gzip, zip, bzip2, xz, zstd, NUL bytes) or bytes that are not UTF-8 are refused with the file's name.
* :func:`check_yaml_text` / :func:`read_yaml_input`: a YAML document parsed with a loader that refuses a
  key given twice in one mapping (``yaml_load_typed`` would keep the last one silently), naming the key and
  its line; a syntax error becomes one line with its line and column.
* :func:`read_image_input`: an image decoded by OpenCV with the decoder's own messages (libpng, libjpeg
  and OpenCV's log, all written to the process's stderr) captured into the error line.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import yaml

from .errors import ConfigError

#: Leading bytes of compressed or archive formats, and their names.
MAGIC = {
    b"\x1f\x8b": "gzip",
    b"PK\x03\x04": "zip",
    b"BZh": "bzip2",
    b"\xfd7zXZ\x00": "xz",
    b"\x28\xb5\x2f\xfd": "zstd",
}
#: Largest text input read (bytes): a sensor, scenario or run file is a few kB, an observation CSV of
#: 10^5 views x 4 lasers about 30 MB.
MAX_TEXT_BYTES = 256 * 2**20
#: Words of a decoder's message that mean the image is broken even if OpenCV returned pixels (libjpeg fills
#: a truncated file with grey and says "Premature end of JPEG file"); other messages are warnings.
DECODER_FAILURES = ("premature end", "corrupt", "error", "truncated", "invalid")


def read_text_input(path, what: str) -> str:
    """The text of the UTF-8 file ``path``; ConfigError naming ``what`` and the file otherwise."""
    p = Path(path)
    if not p.exists():
        raise ConfigError(f"{what}: file {path} does not exist")
    if not p.is_file():
        raise ConfigError(f"{what}: {path} is not a regular file")
    try:
        size = p.stat().st_size
        if size > MAX_TEXT_BYTES:
            raise ConfigError(f"{what}: {path} is {size / 2**20:.0f} MiB, at most {MAX_TEXT_BYTES >> 20} MiB of text")
        data = p.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{what}: cannot read {path}: {exc.strerror or exc}") from None
    for magic, name in MAGIC.items():
        if data.startswith(magic):
            raise ConfigError(f"{what}: {path} is a {name}-compressed file, not text; decompress it first")
    if b"\x00" in data:
        raise ConfigError(f"{what}: {path} is a binary file (it contains NUL bytes), not text")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise ConfigError(f"{what}: {path} is not UTF-8 text (byte {exc.start}, line {line})") from None


class _UniqueKeyLoader(yaml.SafeLoader):
    """A SafeLoader that refuses a key given twice in one mapping."""


def _construct_mapping(loader: _UniqueKeyLoader, node: yaml.MappingNode, deep: bool = False):
    seen: dict = {}
    for key_node, _ in node.value:
        key, line = loader.construct_object(key_node, deep=True), key_node.start_mark.line + 1
        try:
            if key in seen:
                raise _DuplicateKey(key, seen[key], line)
            seen[key] = line
        except TypeError:  # an unhashable key: the SafeLoader's own error follows
            continue
    return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)


class _DuplicateKey(Exception):
    def __init__(self, key, first: int, again: int):
        super().__init__(key, first, again)
        self.key, self.first, self.again = key, first, again


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def check_yaml_text(text: str, path, what: str) -> object:
    """The data of the YAML ``text`` (read from ``path``); ConfigError for a syntax error or a repeated key."""
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 (a SafeLoader subclass)
    except _DuplicateKey as exc:
        raise ConfigError(
            f"{what}: {path} line {exc.again}: key {exc.key!r} is given twice (first on line {exc.first})"
        ) from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f" line {mark.line + 1} column {mark.column + 1}" if mark is not None else ""
        problem = " ".join(str(exc.problem or exc.context or "syntax error").split())
        raise ConfigError(f"{what}: {path}{where}: YAML syntax error: {problem}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{what}: {path}: YAML error: {' '.join(str(exc).split())}") from None


def read_yaml_input(path, what: str) -> str:
    """The text of the YAML file ``path``, checked (:func:`read_text_input`, :func:`check_yaml_text`)."""
    text = read_text_input(path, what)
    if check_yaml_text(text, path, what) is None:
        raise ConfigError(f"{what}: {path} holds no YAML document (empty or comments only)")
    return text


@contextlib.contextmanager
def captured_stderr() -> Iterator[list[str]]:
    """Capture what C libraries write to file descriptor 2 inside the block; the list receives its lines."""
    lines: list[str] = []
    try:
        fd = os.dup(2)
    except OSError:  # no stderr at all
        yield lines
        return
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield lines
        finally:
            os.dup2(fd, 2)
            os.close(fd)
            tmp.seek(0)
            lines.extend(ln.strip() for ln in tmp.read().decode("utf-8", "replace").splitlines() if ln.strip())


def read_image_input(path, what: str = "image") -> np.ndarray:
    """The image at ``path`` as OpenCV decodes it (``IMREAD_UNCHANGED``); ConfigError naming the file and the
    decoder's message if it is missing, not an image, truncated or corrupt."""
    import cv2

    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{what}: file {path} does not exist")
    try:
        data = np.frombuffer(p.read_bytes(), np.uint8)
    except OSError as exc:
        raise ConfigError(f"{what}: cannot read {path}: {exc.strerror or exc}") from None
    with captured_stderr() as messages:
        img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    # OpenCV's log lines read "[ERROR:0@0.012] global grfmt_png.cpp:296 readHeader IHDR chunk ...": keep the text
    said = [m.split(" global ", 1)[-1] for m in messages]
    broken = [m for m in said if any(k in m.lower() for k in DECODER_FAILURES)]
    if img is None or broken:
        detail = (broken or said or ["no decoder recognised its contents"])[-1]
        raise ConfigError(f"{what}: cannot decode {path} as an image (PNG or JPEG): {detail}")
    return img

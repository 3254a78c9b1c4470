"""Every script of benchmarks/ runs on the current API: ``python benchmarks/X.py --quick`` in a subprocess.

The scripts are found by glob, so a new benchmark is covered without editing this file. A run must exit 0
and print figures: at least one finite number, at least one rate (``<n> <unit>/s``) or ratio (``<n>x``: a
real-time factor, a ratio to a baseline of the same run), and every such rate or ratio finite and > 0. No
timing is asserted: the figures are for reading, the machine is shared. Each run gets a temporary directory
as its working directory and TMPDIR.
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS = sorted((ROOT / "benchmarks").glob("*.py"))

#: A decimal number (sign, exponent) or nan / inf, as Python's float formatting prints them; not glued to the
#: end of a word ("RK3", "x0.05" are names).
NUMBER = r"(?<![\w.])[-+]?(?:(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?|(?:nan|inf)(?=x\b|\b))"
#: A figure and its unit: ``12.5x`` (a ratio) or ``83.7 runs/s`` (a rate).
RATE_OR_RATIO = re.compile(rf"({NUMBER})(?:x\b|\s*[A-Za-z]+/s\b)", re.IGNORECASE)
ANY_NUMBER = re.compile(NUMBER, re.IGNORECASE)


def figures(text: str) -> tuple[list[float], list[float]]:
    """(every number, the rates and ratios) printed in ``text``."""
    return [float(m) for m in ANY_NUMBER.findall(text)], [float(m) for m in RATE_OR_RATIO.findall(text)]


def test_figures_reads_numbers_rates_and_ratios():
    text = (
        "corrected  2919 configs/s  3.426 s per 10k\n"
        "real-time factor    49.1x  (converged)  max |de| 1.6e-11, Drake / batched = 0.75x\n"
        "misaligned x0.05 | 2/2 | nan runs/s | -3.0x | infx | gain (1/s) | RK3 information\n"
    )
    numbers, rates = figures(text)
    assert numbers[:4] == [2919.0, 3.426, 10.0, 49.1]
    assert 1.6e-11 in numbers and numbers.count(2.0) == 2 and 0.05 not in numbers and 3.0 not in numbers
    assert sum(math.isinf(x) for x in numbers) == 1
    assert rates[:3] == [2919.0, 49.1, 0.75]
    assert math.isnan(rates[3]) and rates[4] == -3.0 and rates[5] == math.inf and len(rates) == 6


def test_every_benchmark_is_found():
    assert ROOT / "benchmarks" / "bench_maps.py" in BENCHMARKS


@pytest.mark.slow
@pytest.mark.parametrize("path", BENCHMARKS, ids=[p.stem for p in BENCHMARKS])
def test_benchmark_quick_runs_and_prints_figures(path: Path, tmp_path: Path):
    env = dict(os.environ, TMPDIR=str(tmp_path), MPLBACKEND="Agg")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])
    proc = subprocess.run(
        [sys.executable, str(path), "--quick"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, f"{path.name} --quick exited {proc.returncode}:\n{proc.stderr[-3000:]}"
    numbers, rates = figures(proc.stdout)
    assert any(math.isfinite(x) for x in numbers), f"{path.name} printed no finite number:\n{proc.stdout}"
    assert rates, f"{path.name} printed no rate (<n> <unit>/s) or ratio (<n>x):\n{proc.stdout}"
    bad = [x for x in rates if not (math.isfinite(x) and x > 0)]
    assert not bad, f"{path.name}: rates or ratios not finite and > 0: {bad}\n{proc.stdout}"

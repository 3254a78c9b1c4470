"""Type and range checks shared by the config dataclasses: one ConfigError naming the field, before any work.

:func:`check_fields` checks every field of a dataclass against its type annotation (``float``, ``int``,
``bool``, ``str``, ``list[...]``, ``X | None``, ``Literal[...]``, nested dataclasses), so a value of the
wrong type (``None``, ``True`` for a duration, ``782.5`` pixels for a width, a string for a number)
raises ConfigError instead of a TypeError deep inside Drake or numpy.
"""

from __future__ import annotations

import argparse
import dataclasses as dc
import math
import os
import types
import typing
from collections.abc import Sequence
from functools import cache

import numpy as np

from .errors import ConfigError

#: Seeds of Drake's RandomGenerator (std::mt19937, 32-bit): 0 .. 2**32 - 1. A larger seed would be reduced
#: modulo 2**32 (2**32 gives the run of seed 0), so it is refused.
MAX_SEED = 2**32 - 1


def show(v: object) -> str:
    """``v`` as the user typed it, for an error text: numbers as numbers (``0.5``, not ``np.float64(0.5)``),
    strings quoted, lists and arrays element by element."""
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    if isinstance(v, np.ndarray):
        return show(v.tolist())
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(show(x) for x in v) + "]"
    if isinstance(v, os.PathLike):
        return str(v)
    return repr(v)


def seed_arg(text: str) -> int:
    """``argparse`` type of every ``--seed``: an integer in [0, MAX_SEED] (:func:`check_seed`)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must be an integer in [0, {MAX_SEED}] (2^32 - 1), got {show(text)}"
        ) from None
    try:
        return check_seed(value, "seed")
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("seed: ")) from None


def is_number(v: object) -> typing.TypeGuard[int | float | np.integer | np.floating]:
    """True for an int or float (numpy scalars included), False for bool and everything else."""
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def is_integer(v: object) -> typing.TypeGuard[int | np.integer]:
    """True for an int (numpy integers included), False for bool, float and everything else."""
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


def check_seed(seed: typing.Any, what: str = "seed") -> int:
    """``seed`` as an int if it is an integer in [0, MAX_SEED], else ConfigError."""
    if not is_integer(seed) or not 0 <= int(seed) <= MAX_SEED:
        raise ConfigError(f"{what}: must be an integer in [0, {MAX_SEED}] (2^32 - 1), got {show(seed)}")
    return int(seed)


def check_number(v: typing.Any, what: str, lo: float = -math.inf, hi: float = math.inf, lo_open=False, hi_open=False):
    """``v`` as a float if it is a finite number in the interval, else ConfigError naming ``what`` and the range."""
    x = float(v) if is_number(v) else math.nan
    ok = math.isfinite(x) and (x > lo if lo_open else x >= lo) and (x < hi if hi_open else x <= hi)
    if not ok:
        left, right = "(" if lo_open else "[", ")" if hi_open else "]"
        raise ConfigError(f"{what}: must be a finite number in {left}{lo:g}, {hi:g}{right}, got {show(v)}")
    return x


@cache
def _hints(cls) -> dict:
    return typing.get_type_hints(cls)


def _describe(tp) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _check_value(value, tp, what: str) -> None:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                _check_value(value, a, what)
                return
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if len(errors) == 1 else f"{what}: expected {_describe(tp)}, got {show(value)}")
    if origin is typing.Literal:
        if value not in args or not isinstance(value, type(args[0])):
            raise ConfigError(f"{what}: {show(value)} is not one of {', '.join(map(str, args))}")
        return
    if origin in (list, Sequence, tuple) or tp in (list, tuple):
        if isinstance(value, np.ndarray):
            value = value.tolist()
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{what}: expected a list, got {show(value)}")
        item = args[0] if args else typing.Any
        for i, v in enumerate(value):
            _check_value(v, item, f"{what}[{i}]")
        return
    if tp is float:
        if not is_number(value):
            raise ConfigError(f"{what}: expected a number, got {show(value)}")
        return
    if tp is int:
        if not is_integer(value):
            raise ConfigError(f"{what}: expected an integer, got {show(value)}")
        return
    if tp is bool:
        if not isinstance(value, (bool, np.bool_)):
            raise ConfigError(f"{what}: expected true or false, got {show(value)}")
        return
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{what}: expected a string, got {show(value)}")
        return
    if dc.is_dataclass(tp) and isinstance(tp, type):
        if not isinstance(value, tp):
            raise ConfigError(f"{what}: expected a {tp.__name__}, got {show(value)}")
        check_fields(value, f"{what}.")
        return
    # Other annotations (Any, Path, callables) are not checked here.


def check_fields(obj, prefix: str = "") -> None:
    """ConfigError unless every field of the dataclass ``obj`` has a value of its annotated type (recursively)."""
    if not dc.is_dataclass(obj) or isinstance(obj, type):
        raise ConfigError(f"{prefix.rstrip('.') or 'config'}: expected a dataclass instance, got {show(obj)}")
    hints = _hints(type(obj))
    for f in dc.fields(obj):
        _check_value(getattr(obj, f.name), hints.get(f.name, typing.Any), prefix + f.name)

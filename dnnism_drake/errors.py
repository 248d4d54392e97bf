"""Errors for people: every message names the field, the value and what is allowed."""

from __future__ import annotations

import math
import re

import numpy as np


class ConfigError(ValueError):
    """A configuration value, port size, gain or step is not allowed.

    Raised at construction time, before any simulation starts. The message names the
    field, the offending value and the allowed values.
    """


class SimulationError(RuntimeError):
    """A simulation reached a broken invariant (NaN or inf in a state).

    The message names the block and the simulated time.
    """


def check_positive(where: str, name: str, value, *, allow_zero: bool = False) -> float:
    """Returns ``float(value)`` or raises ConfigError unless it is finite and > 0 (>= 0)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: {name}={value!r} must be a number") from None
    ok = (v >= 0.0) if allow_zero else (v > 0.0)
    if not (ok and math.isfinite(v)):
        bound = ">= 0" if allow_zero else "> 0"
        raise ConfigError(f"{where}: {name}={value!r} must be finite and {bound}")
    return v


def check_positive_array(where: str, name: str, value, *, allow_zero: bool = False) -> np.ndarray:
    """Returns a float array whose entries are all finite and > 0 (>= 0), else raises."""
    a = np.atleast_1d(np.asarray(value, dtype=float))
    ok = (a >= 0.0) if allow_zero else (a > 0.0)
    if a.size == 0 or not np.all(ok & np.isfinite(a)):
        bound = ">= 0" if allow_zero else "> 0"
        raise ConfigError(f"{where}: {name}={np.asarray(value).tolist()!r} must have every entry finite and {bound}")
    return a


def as_matrix(where: str, name: str, data, *, rows: int | None = None, cols: int | None = None) -> np.ndarray:
    """Returns ``data`` as a 2-D float array of the given shape, or raises ConfigError.

    Never pads, truncates or reshapes silently. A scalar is accepted only for 1x1.
    """
    a = np.asarray(data, dtype=float)
    if a.ndim == 0:
        a = a.reshape(1, 1)
    if a.ndim == 1 and rows == 1:
        a = a.reshape(1, -1)
    if a.ndim != 2:
        raise ConfigError(f"{where}: {name} has {a.ndim} dimensions; expected a 2-D matrix")
    want = (rows if rows is not None else a.shape[0], cols if cols is not None else a.shape[1])
    if a.shape != want:
        raise ConfigError(f"{where}: {name} has shape {a.shape}; expected {want}")
    if not np.all(np.isfinite(a)):
        raise ConfigError(f"{where}: {name} has non-finite entries")
    return a


def as_vector(where: str, name: str, data, *, size: int | None = None) -> np.ndarray:
    """Returns ``data`` as a 1-D float array of the given size, or raises ConfigError."""
    a = np.atleast_1d(np.asarray(data, dtype=float))
    if a.ndim != 1:
        raise ConfigError(f"{where}: {name} has shape {a.shape}; expected a vector")
    if size is not None and a.size != size:
        raise ConfigError(f"{where}: {name} has size {a.size}; expected {size}")
    if not np.all(np.isfinite(a)):
        raise ConfigError(f"{where}: {name} has non-finite entries: {a.tolist()!r}")
    return a


#: Drake's default name of an unnamed system added to a builder: ``module.path.Class@0000564a5827d550``.
_DRAKE_DEFAULT_NAME = re.compile(r"^(?:[A-Za-z_][\w]*\.)*(?P<cls>[A-Za-z_]\w*)@[0-9a-fA-F]{8,}$")


def block_label(name: str) -> str:
    """The name of a block for a message: Drake's default name of an unnamed system (its
    module path, class and memory address, different at every run) becomes the class name;
    any other name is kept (an empty one becomes ``"unnamed block"``)."""
    m = _DRAKE_DEFAULT_NAME.match(name or "")
    if m:
        return m.group("cls")
    return name or "unnamed block"


def check_finite(block: str, time: float, **arrays) -> None:
    """Raises SimulationError naming ``block`` (see :func:`block_label`) and ``time`` if any
    array has NaN or inf; the first such keyword names the signal."""
    for key, arr in arrays.items():
        if not np.all(np.isfinite(arr)):
            raise SimulationError(f"{block_label(block)}: non-finite {key} at t = {time:.6g} s")

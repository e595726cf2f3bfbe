"""The one home of input checks.

Every function takes the *field name* first, as the user would write it (``"QuadParams.m"``,
``"s0"``, ``"Wind.mean"``), and the value second. It returns the value in a clean form (a float,
an int, a float array) or raises ``ValueError`` naming the field and the value. Choices come
from ``Literal`` types, read with :func:`typing.get_args`, so each list of names is typed once.
"""

from __future__ import annotations

import math
import numbers
from typing import Any, get_args

import numpy as np

from .sizes import N_STATES

__all__ = [
    "boolean",
    "choice",
    "choices",
    "instance",
    "integer",
    "nonnegative",
    "positive",
    "real",
    "seed",
    "state",
    "vector",
]


def _is_real(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def real(name: str, value) -> float:
    """A finite real number (bools and strings are refused)."""
    if not _is_real(value):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return float(value)


def positive(name: str, value) -> float:
    """A finite real number > 0."""
    value = real(name, value)
    if not value > 0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    return value


def nonnegative(name: str, value) -> float:
    """A finite real number >= 0."""
    value = real(name, value)
    if not value >= 0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    return value


def integer(name: str, value, minimum: int | None = None) -> int:
    """A whole number (an ``int`` or numpy integer, not a bool or a float), >= minimum."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if minimum is not None and value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value!r}")
    return int(value)


def seed(name: str, value) -> int:
    """A random seed: an integer >= 0."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral) or value < 0:
        raise ValueError(f"{name} must be an integer >= 0, got {value!r}")
    return int(value)


def boolean(name: str, value) -> bool:
    """A real ``bool`` (numpy's included); 0 and 1 are refused, they hide typos."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be a bool, got {value!r}")
    return bool(value)


def vector(
    name: str,
    value,
    length: int | None = None,
    *,
    minimum: float | None = None,
) -> np.ndarray:
    """A finite float vector of the given length (any length if None), each entry >= minimum."""
    if isinstance(value, (str, bytes)):
        raise ValueError(f"{name} must be a sequence of numbers, got {value!r}")
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a sequence of numbers, got {value!r}") from None
    if arr.ndim != 1 or (length is not None and arr.shape != (length,)):
        want = f"({length},)" if length is not None else "(n,)"
        shown = f": {arr.tolist()}" if arr.size <= 16 else ""
        raise ValueError(f"{name} must have shape {want}, got {arr.shape}{shown}")
    if not np.all(np.isfinite(arr)):
        if arr.size <= 16:
            raise ValueError(f"{name} must be finite, got {arr.tolist()}")
        i = int(np.argmax(~np.isfinite(arr)))
        raise ValueError(f"{name} must be finite, got {float(arr[i])!r} at index {i} of {arr.size}")
    if minimum is not None and np.any(arr < minimum):
        bad = float(arr[np.argmax(arr < minimum)])
        raise ValueError(f"{name} must be >= {minimum}, got {bad!r} in {arr.tolist()}")
    return arr


def state(name: str, value) -> np.ndarray:
    """A finite state vector of shape (12,)."""
    return vector(name, value, N_STATES)


def choices(literal) -> tuple[str, ...]:
    """The names a ``Literal`` type allows, in their written order."""
    return tuple(get_args(literal))


def choice(name: str, value, literal) -> Any:
    """One of the names of the ``Literal`` type ``literal``."""
    allowed = choices(literal)
    if not isinstance(value, str) or value not in allowed:
        listed = ", ".join(repr(a) for a in allowed)
        raise ValueError(f"{name} must be one of {listed}, got {value!r}")
    return value


def instance(name: str, value, cls: type | tuple[type, ...]) -> Any:
    """``value`` itself if it is an instance of ``cls``."""
    if not isinstance(value, cls):
        names = " or ".join(c.__name__ for c in (cls if isinstance(cls, tuple) else (cls,)))
        article = "an" if names[0] in "AEIOU" else "a"
        raise ValueError(f"{name} must be {article} {names}, got {type(value).__name__}: {value!r}")
    return value

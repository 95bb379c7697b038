"""Checks on parameter values, with errors that name the field and the allowed range.

Parameters are pytrees whose leaves may be traced; a check runs only on concrete values
(Python numbers, NumPy or JAX arrays) and passes over tracers, so the same dataclass can
be built by a user, where it is checked, and rebuilt inside ``jit``/``vmap``, where it is not.
"""

from __future__ import annotations

import jax
import numpy as np

__all__ = ["check_range", "concrete"]


def concrete(value):
    """``value`` as a NumPy array, or ``None`` when it is traced or not numeric."""
    if isinstance(value, jax.core.Tracer):
        return None
    try:
        array = np.asarray(value)
    except (TypeError, ValueError):
        return None
    return array if array.dtype.kind in "biuf" else None


def check_range(name: str, value, low=None, high=None, *, low_open=False, high_open=False,
                integer=False) -> None:
    """Raise ``ValueError`` unless every element of ``value`` lies within the interval
    (closed unless ``low_open``/``high_open``) and, with ``integer``, is a whole number."""
    array = concrete(value)
    if array is None:
        return
    flat = array.ravel().astype(float)
    inside = np.isfinite(flat)
    if low is not None:
        inside &= flat > low if low_open else flat >= low
    if high is not None:
        inside &= flat < high if high_open else flat <= high
    if integer:
        inside &= flat == np.round(flat)
    if not inside.all():
        bad = array.ravel()[np.argmin(inside)].item()
        interval = (("(" if low_open else "[") + ("-inf" if low is None else f"{low:g}") + ", "
                    + ("inf" if high is None else f"{high:g}") + (")" if high_open else "]"))
        verb = "is not an integer in" if integer else "is outside"
        raise ValueError(f"{name}: {bad!r} {verb} {interval}")

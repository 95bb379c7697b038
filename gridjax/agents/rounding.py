"""Products rounded before they are added, as the listing's Matlab rounds them (A.2.10:
``Q + (α·δ)·e`` and ``r + γ·Q``, each product and each sum rounded on its own).

XLA's CPU and GPU compilers contract a multiply and the add that uses it into one fused
multiply-add, rounded once. In float64 that changes a value in its last bit now and then,
and after a long episode a greedy tie can then break the other way: the trial leaves the
listing's (RESULTS.md item 69). :func:`product` with ``rounded`` puts a select between the
multiply and the add, which the compiler cannot contract across (LLVM fuses an add only of
a multiply it sees directly) and cannot fold away (``p == p`` is false for a NaN)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["ROUNDINGS", "product", "rounded", "rounds_products"]

ROUNDINGS = ("auto", "listing", "fused")
"""An agent's ``rounding`` option: ``"listing"``, every product rounded before it is added;
``"fused"``, as XLA compiles it (a multiply-add may round once, and runs a little faster);
``"auto"``, the listing's for the thesis variant in float64 (where matching the listing to
the last bit is what is asked for), fused otherwise."""


def rounds_products(rounding: str, variant: str) -> str:
    """What a learner does with an agent's ``rounding``: ``"listing"``, ``"fused"``, or
    ``"listing_in_float64"`` (``"auto"`` for the thesis variant: decided by the dtype the
    learner computes in, when traced)."""
    if rounding != "auto":
        return rounding
    return "listing_in_float64" if variant == "thesis" else "fused"


def rounded(rounding: str) -> bool:
    """Whether a learner with ``rounding`` (as :func:`rounds_products` gives it) rounds its
    products: read when traced, as the dtype it computes in is."""
    return rounding == "listing" or (rounding == "listing_in_float64"
                                     and jnp.result_type(float) == jnp.float64)


def product(a, b, rounded: bool) -> jax.Array:
    """``a·b``; if ``rounded`` (static), rounded to its dtype before any add that uses it."""
    p = jnp.multiply(a, b)
    if not rounded:
        return p
    return jnp.where(p == p, p, jnp.nan)  # the value is p's, NaN included

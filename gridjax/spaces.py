"""Action and observation spaces in gymnax's shape: ``sample(key)`` draws a value,
``contains(x)`` tells whether one belongs; both are pure and jittable (gymnax's
``environments/spaces.py`` conventions, without depending on gymnax)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["Box", "Discrete"]


class Discrete:
    """The integers ``0 .. n − 1``: a scalar of ``dtype`` (int32)."""

    def __init__(self, n: int, dtype=jnp.int32):
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n: {n!r} is not an integer >= 1")
        self.n, self.shape, self.dtype = int(n), (), jnp.dtype(dtype)

    def sample(self, key) -> jax.Array:
        return jax.random.randint(key, self.shape, 0, self.n).astype(self.dtype)

    def contains(self, x) -> jax.Array:
        x = jnp.asarray(x)
        if x.shape != self.shape:
            return jnp.asarray(False)
        return (x >= 0) & (x < self.n) & (x == jnp.round(x))

    def __repr__(self) -> str:
        return f"Discrete({self.n})"


class Box:
    """Arrays of ``shape`` and ``dtype`` with every element in [``low``, ``high``] (bounds
    are scalars or arrays broadcast to ``shape``). Integer boxes sample whole numbers."""

    def __init__(self, low, high, shape: tuple[int, ...], dtype=jnp.float32):
        self.shape, self.dtype = tuple(shape), jnp.dtype(dtype)
        self.low = np.broadcast_to(np.asarray(low, self.dtype), self.shape)
        self.high = np.broadcast_to(np.asarray(high, self.dtype), self.shape)
        if not (self.low <= self.high).all():
            raise ValueError(f"low, high: low {low!r} exceeds high {high!r}")

    def sample(self, key) -> jax.Array:
        if jnp.issubdtype(self.dtype, jnp.integer):
            return jax.random.randint(key, self.shape, self.low, self.high + 1, self.dtype)
        return jax.random.uniform(key, self.shape, self.dtype, self.low, self.high)

    def contains(self, x) -> jax.Array:
        x = jnp.asarray(x)
        if x.shape != self.shape:
            return jnp.asarray(False)
        return ((x >= self.low) & (x <= self.high)).all()

    def __repr__(self) -> str:
        return f"Box({self.low.min()}, {self.high.max()}, {self.shape}, {self.dtype})"

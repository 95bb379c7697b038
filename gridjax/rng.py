"""A counter-based hash PRNG for the hot path: each lane's per-step keys.

Threefry, JAX's default, costs about as much per step as the rest of a Q(λ) update on CPU.
This implementation (a JAX PRNG impl, so ``jax.random`` functions take its keys unchanged)
derives every number by hashing (key, counter) with Wellons's ``lowbias32`` integer hash
applied in two rounds over a 64-bit key; it is deterministic on every backend and about
ten times cheaper. It is a statistical generator for simulation, not a cryptographic one.

Threefry stays everywhere else (maps, an environment's own keys); on the CPU it can be
lowered unrolled (:func:`lower_threefry`), which steps environments much faster.
"""

from __future__ import annotations

import inspect
import math
import os
from functools import partial

import jax
import jax.numpy as jnp
from jax.extend.random import define_prng_impl

__all__ = ["HASH", "hash_key", "lower_threefry", "THREEFRY_VARIABLE"]

THREEFRY_VARIABLE = "GRIDJAX_THREEFRY"
"""The environment variable that chooses threefry's CPU lowering when gridjax is imported:
``rolled`` (JAX's own, the default) or ``unrolled``."""

_GOLDEN = 0x9E3779B9
_SPLIT, _FOLD, _BITS = 0x85EBCA6B, 0xC2B2AE35, 0x27D4EB2F  # domain constants


def _hash(x):
    """lowbias32 (C. Wellons): a bijective 32-bit integer hash with strong avalanche."""
    x = x ^ (x >> 16)
    x = x * jnp.uint32(0x21F0AAAD)
    x = x ^ (x >> 15)
    x = x * jnp.uint32(0x735A2D97)
    return x ^ (x >> 15)


def _mix(key, counter, domain: int):
    """Two new words from the 64-bit ``key`` and a uint32 ``counter``; each word depends on
    every bit of both."""
    counter = jnp.asarray(counter, jnp.uint32)
    inner = _hash(_hash(counter * jnp.uint32(_GOLDEN) + jnp.uint32(domain)) ^ key[..., 0:1])
    outer = _hash(key[..., 1:2] ^ inner ^ jnp.uint32(domain))
    first = _hash(inner + outer * jnp.uint32(_GOLDEN))
    return jnp.concatenate([first, _hash(outer ^ first)], axis=-1)


def _seed(seed):
    seed = jnp.asarray(seed)
    high = (seed >> 32).astype(jnp.uint32) if seed.dtype.itemsize > 4 else jnp.uint32(0)
    return _mix(jnp.stack([high, seed.astype(jnp.uint32)]), 0, _SPLIT)


def _fold_in(key, data):
    return _mix(key, jnp.asarray(data).astype(jnp.uint32)[None], _FOLD)


def _split(key, shape):
    count = math.prod(shape)
    counters = jnp.arange(count, dtype=jnp.uint32)[:, None]
    return jax.vmap(lambda c: _mix(key, c, _SPLIT))(counters).reshape(*shape, 2)


def _random_bits(key, bit_width: int, shape):
    count = math.prod(shape)
    words = (count * bit_width + 31) // 32
    counters = jnp.arange(words, dtype=jnp.uint32)[:, None]
    bits = jax.vmap(lambda c: _mix(key, c, _BITS)[0])(counters)
    if bit_width == 64:
        pairs = jax.vmap(lambda c: _mix(key, c, _BITS))(counters[:count])
        return ((pairs[:, 0].astype(jnp.uint64) << 32) | pairs[:, 1]).reshape(shape)
    dtype = {8: jnp.uint8, 16: jnp.uint16, 32: jnp.uint32}[bit_width]
    return jax.lax.bitcast_convert_type(bits, dtype).reshape(-1)[:count].reshape(shape)


HASH = define_prng_impl(key_shape=(2,), seed=_seed, split=_split, random_bits=_random_bits,
                        fold_in=_fold_in, name="gridjax_hash", tag="gjh")


def hash_key(key) -> jax.Array:
    """The hash-PRNG key holding the same 64 bits as the threefry ``key``."""
    return jax.random.wrap_key_data(jax.random.key_data(key), impl=HASH)


def lower_threefry(unrolled: bool | None = None) -> bool:
    """Choose how JAX lowers its threefry hash on the CPU in every function not yet compiled,
    gridjax's or not: ``unrolled``, as JAX lowers it on every other backend, or rolled,
    JAX's CPU default, a loop of five rounds that compiles faster. ``None`` reads
    :data:`THREEFRY_VARIABLE` (rolled unless it says ``unrolled``; any other value is
    refused). Returns whether the lowering is unrolled now: never where this JAX's
    threefry lowering is not the one gridjax knows, which is then left as it is.

    The random numbers are the same either way. Where XLA runs each operation as a task
    of its own (a process without XLA's small-loop flag, such as a user's), the rolled loop
    costs several times the hash wherever a batch is small: an environment's episode
    starts, a map's blobs (benchmarks/RESULTS.md item 91). It is not the default because
    XLA then fuses the code around the hash otherwise, and results computed with rounding
    ``"fused"`` can move in their last bit. Sweep workers, whose loops run as one kernel,
    always roll it."""
    if unrolled is None:
        choice = os.environ.get(THREEFRY_VARIABLE, "rolled")
        if choice not in ("unrolled", "rolled"):
            raise ValueError(f"{THREEFRY_VARIABLE}: {choice!r} is not one of 'unrolled', "
                             f"'rolled'")
        unrolled = choice == "unrolled"
    try:
        from jax._src.random import threefry2x32
        from jax.interpreters import mlir
        lowering, primitive = threefry2x32._threefry2x32_lowering, threefry2x32.threefry2x32_p
        if "use_rolled_loops" not in inspect.signature(lowering).parameters:
            return False
    except (ImportError, AttributeError):
        return False
    rule = mlir.lower_fun(partial(lowering, use_rolled_loops=not unrolled),
                          multiple_results=True)
    mlir.register_lowering(primitive, rule, platform="cpu")
    return unrolled

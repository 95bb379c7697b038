"""Gridworld maps: codes, parsing, the thesis's random map generator and BFS distances.

A map is an ``int8[height, width]`` array of codes (thesis A.2.1): ``EMPTY`` 0,
``OBSTACLE`` 1, ``GOAL`` 2 (exactly one) and ``START`` 3 (zero or more). Rows are the
thesis's ``x`` (North is row − 1), columns its ``y``; indices are 0-based.

Everything here except :func:`parse` and :func:`to_text` is a pure JAX function: it can be
jitted and vmapped, and sizes (``height``, ``width``) are its only static arguments.
"""

from __future__ import annotations

from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np
from jax.custom_batching import custom_vmap

from gridjax import bitgrid
from gridjax.validation import check_range

__all__ = ["check_found", "check_playable", "DEFAULT_MAX_ATTEMPTS", "distance_field", "DRAW_WIDTH",
           "EMPTY", "fill_target", "GENERATORS", "GOAL", "goal_position", "MapSample", "MOVES",
           "NUM_ACTIONS", "OBSTACLE", "optimal_distance", "parse", "playable", "random_map",
           "sample_map", "START", "to_text"]

EMPTY = 0
OBSTACLE = 1
GOAL = 2
START = 3

NUM_ACTIONS = 4
MOVES = np.array([[-1, 0], [0, 1], [1, 0], [0, -1]], dtype=np.int32)
"""Row and column change of each action: North, East, South, West (DecodeAction, A.2.9)."""

GENERATORS = ("blob", "iid")
"""Random map generators: the thesis's blob generator (A.2.2) and iid obstacles."""

DEFAULT_MAX_ATTEMPTS = 1000
"""Maps drawn before a generator gives up looking for one with a path."""

_TEXT_CODES = {".": EMPTY, "0": EMPTY, "#": OBSTACLE, "1": OBSTACLE,
               "G": GOAL, "2": GOAL, "S": START, "3": START}
_CODE_TEXT = ".#GS"


# ----------------------------------------------------------------------------- parsing

def parse(map_like) -> np.ndarray:
    """Validate a map and return it as an ``int8`` NumPy array.

    ``map_like`` is a 2-D array of codes 0–3, or text with one row per line, each cell a
    character: ``.`` or ``0`` empty, ``#`` or ``1`` obstacle, ``G`` or ``2`` goal, ``S`` or
    ``3`` start (spaces are ignored). Raises ``ValueError`` naming what is wrong and where:
    a shape other than 2-D of at least 2×2, a code outside 0–3, or not exactly one goal.
    """
    if isinstance(map_like, str):
        grid = _parse_text(map_like)
    else:
        grid = np.asarray(map_like)
        if grid.ndim != 2:
            raise ValueError(f"map: expected a 2-D array, got {grid.ndim} dimensions "
                             f"(shape {grid.shape})")
        if grid.dtype == bool or not (np.issubdtype(grid.dtype, np.integer)
                                      or np.issubdtype(grid.dtype, np.floating)):
            raise ValueError(f"map: expected integer codes 0-3, got dtype {grid.dtype}")
        bad = np.argwhere(~np.isin(grid, (EMPTY, OBSTACLE, GOAL, START)))
        if len(bad):
            row, col = bad[0]
            raise ValueError(f"map: code {grid[row, col].item()!r} at row {row}, column {col} "
                             f"is not one of 0 (empty), 1 (obstacle), 2 (goal), 3 (start)")
        grid = grid.astype(np.int8)
    if grid.shape[0] < 2 or grid.shape[1] < 2:
        raise ValueError(f"map: must be at least 2x2, got {grid.shape[0]}x{grid.shape[1]}")
    goals = np.argwhere(grid == GOAL)
    if len(goals) != 1:
        where = ", ".join(f"(row {r}, column {c})" for r, c in goals[:5])
        raise ValueError(f"map: must have exactly one goal (code 2), found {len(goals)}"
                         + (f" at {where}" if len(goals) else ""))
    return grid


def _parse_text(text: str) -> np.ndarray:
    rows = [line.replace(" ", "").replace("\t", "") for line in text.strip().splitlines()]
    rows = [row for row in rows if row]
    if not rows:
        raise ValueError("map: the text holds no rows")
    for r, row in enumerate(rows):
        if len(row) != len(rows[0]):
            raise ValueError(f"map: row {r} has {len(row)} cells, row 0 has {len(rows[0])}")
        for c, char in enumerate(row):
            if char not in _TEXT_CODES:
                raise ValueError(f"map: character {char!r} at row {r}, column {c} is not one "
                                 f"of '.' or '0' (empty), '#' or '1' (obstacle), 'G' or '2' "
                                 f"(goal), 'S' or '3' (start)")
    return np.array([[_TEXT_CODES[ch] for ch in row] for row in rows], dtype=np.int8)


def to_text(grid) -> str:
    """The map as text, one character a cell (``.`` ``#`` ``G`` ``S``); :func:`parse` reads it."""
    grid = np.asarray(grid)
    return "\n".join("".join(_CODE_TEXT[code] for code in row) for row in grid)


# ----------------------------------------------------------------------------- distances

def _spread(reached: jax.Array) -> jax.Array:
    """Cells next to (4-neighbourhood) a reached cell, the grid's border closing it off."""
    pad = jnp.pad(reached, 1)
    return pad[:-2, 1:-1] | pad[2:, 1:-1] | pad[1:-1, :-2] | pad[1:-1, 2:]


def _bfs(passable: jax.Array, sources: jax.Array) -> jax.Array:
    """BFS distances in moves from the nearest source over passable cells, −1 unreachable.

    Expands one ring per iteration, so it takes (largest distance + 1) iterations.
    """
    reached = sources & passable
    dist = jnp.where(reached, 0, -1).astype(jnp.int32)

    def cond(carry):
        return carry[2].any()

    def body(carry):
        dist, reached, frontier, d = carry
        new = _spread(frontier) & passable & ~reached
        return jnp.where(new, d + 1, dist), reached | new, new, d + 1

    dist, *_ = jax.lax.while_loop(cond, body, (dist, reached, reached, jnp.int32(0)))
    return dist


def distance_field(grid: jax.Array, target) -> jax.Array:
    """BFS distance in moves from every cell to ``target`` (row, column): ``int32[H, W]``,
    −1 where unreachable (obstacles included; −1 everywhere if the target is an obstacle)."""
    grid = jnp.asarray(grid)
    chex.assert_rank(grid, 2)
    target = jnp.asarray(target, dtype=jnp.int32)
    rows, cols = jnp.indices(grid.shape)
    source = (rows == target[0]) & (cols == target[1])
    return _bfs(grid != OBSTACLE, source)


def goal_position(grid: jax.Array) -> jax.Array:
    """(row, column) of the goal cell, ``int32[2]`` (GetGoal, A.2.15)."""
    grid = jnp.asarray(grid)
    flat = jnp.argmax((grid == GOAL).ravel())
    return jnp.stack(jnp.divmod(flat, grid.shape[1])).astype(jnp.int32)


def optimal_distance(grid: jax.Array) -> jax.Array:
    """Shortest path length in moves from the start cells to the goal (OptimalDist, A.2.3):
    ``int32``, the nearest start cell's distance, −1 if there is no start cell or no path.

    With one start cell this is the listing's answer. With several the listing can overstate
    it (its passes lock a cell's distance when first reached, from whichever start reaches
    it first in scan order); this gives the true shortest distance. The rings grow over
    packed rows (:mod:`gridjax.bitgrid`) and stop at the goal."""
    grid = jnp.asarray(grid)
    chex.assert_rank(grid, 2)
    goal = bitgrid.pack(grid == GOAL)
    reached, moves = bitgrid.fill_reachable(bitgrid.pack(grid != OBSTACLE),
                                            bitgrid.pack(grid == START), goal)
    return jnp.where((reached & goal).any(), moves, -1)


# ----------------------------------------------------------------------------- generators

class MapSample(NamedTuple):
    """A generated map: ``grid`` (int8[H, W]); ``attempts``, maps drawn including rejected
    ones (int32); ``found``, whether ``grid`` has a path from start to goal (bool)."""
    grid: jax.Array
    attempts: jax.Array
    found: jax.Array


def fill_target(height: int, width: int, density):
    """A.2.2's ``NumFilled = H·W·density`` and ``MaxBlobSize = ceil(NumFilled / 16)``.

    ``NumFilled`` is shrunk by a few ulps so that a value exact in the listing's float64
    (say 480 × 0.1 = 48) is not pushed past an integer by float32 (to 48.0000007, which
    would make the largest blob 4 rather than 3)."""
    dtype = jnp.result_type(float)
    n_fill = jnp.asarray(height * width, dtype) * jnp.asarray(density, dtype)
    n_fill = n_fill * (1 - 8 * jnp.finfo(dtype).eps)
    return n_fill, jnp.ceil(n_fill / 16)


def _blob_obstacles(key, height: int, width: int, density) -> jax.Array:
    """One fill of A.2.2's loop: square blobs until ``H·W·density`` cells are filled; the
    obstacles packed (:mod:`gridjax.bitgrid`).

    Each blob: a corner chosen uniformly, a size ``b`` uniform in 1..ceil(H·W·density/16),
    and the (⌊√b⌋+1)² square from that corner (clipped at the far edges) filled; only cells
    not yet filled count.
    """
    dtype = jnp.result_type(float)
    n_fill, max_blob = fill_target(height, width, density)
    rows = jnp.arange(height)
    max_blobs = 16 * height * width  # a fill needs far fewer; bounds a pathological draw

    def cond(carry):
        _, _, filled, blobs = carry
        return (filled < n_fill) & (blobs < max_blobs)

    def body(carry):
        key, mask, filled, blobs = carry
        key, *draws = jax.random.split(key, 4)
        u_row, u_col, u_size = _uniforms(jnp.stack(draws), dtype)
        row, col = jnp.floor(u_row * height), jnp.floor(u_col * width)
        size = jnp.floor(u_size * max_blob + 1)
        side = jnp.floor(jnp.sqrt(size))
        span = bitgrid.column_span(col.astype(jnp.int32), (col + side).astype(jnp.int32), width)
        square = jnp.where(((rows >= row) & (rows <= row + side))[:, None], span, 0)
        return key, mask | square, filled + bitgrid.count(square & ~mask), blobs + 1

    init = (key, jnp.zeros((height, bitgrid.words(width)), jnp.uint32), jnp.int32(0),
            jnp.int32(0))
    _, mask, _, _ = jax.lax.while_loop(cond, body, init)
    return mask


def _iid_obstacles(key, height: int, width: int, density) -> jax.Array:
    """Each cell an obstacle independently with probability ``density``; packed."""
    return bitgrid.pack(jax.random.uniform(key, (height, width)) < density)


_OBSTACLE_FILLS = {"blob": _blob_obstacles, "iid": _iid_obstacles}


def _uniforms(keys, dtype) -> jax.Array:
    """``jax.random.uniform(k)`` for each of ``keys``, the same numbers from one hash call
    where there would be one a key (with JAX's rolled CPU threefry, one loop a call:
    benchmarks/RESULTS.md items 90–91)."""
    return jax.vmap(lambda k: jax.random.uniform(k, dtype=dtype))(keys)


def _random_cell(key, height: int, width: int) -> jax.Array:
    """A cell drawn uniformly: ``randint`` of each split key below the height, the width."""
    draw = lambda k, n: jax.random.randint(k, (), 0, n, dtype=jnp.int32)
    return jax.vmap(draw)(jax.random.split(key), jnp.stack([jnp.int32(height), jnp.int32(width)]))


DRAW_WIDTH = 32
"""Attempts a batched :func:`sample_map` makes at once on the CPU: the lanes still drawing are
gathered this many at a time for their next attempt, so a batch's draws last about as long
as all its attempts at this width, not as its slowest lane's count of whole-batch attempts
(benchmarks/RESULTS.md item 96). Where JAX's default backend is another, the gathering is
the whole batch, as a GPU should want (not measured)."""


def sample_map(key, height: int, width: int, density, start=None, goal=None, *,
               generator: str = "blob", max_attempts: int = DEFAULT_MAX_ATTEMPTS,
               active=True) -> MapSample:
    """Draw maps until one has a path from start to goal (RandomMap, A.2.2), at most
    ``max_attempts`` times. Pure and jittable; ``found`` tells whether it succeeded.

    Obstacles first, then the start cell, then the goal, each overwriting what was there.
    ``start``/``goal`` (row, column) fix those cells; left ``None``, each attempt draws them
    uniformly, as the listing does (so a goal drawn on the start is rejected). With
    ``active`` false (traced) no attempt is made and the zero map comes back. Under ``vmap``
    each lane draws the maps it would alone, but the lanes still drawing make their next
    attempts :data:`DRAW_WIDTH` at a time, so only the lanes that need a new map, or another
    attempt, pay for it.
    """
    if generator not in _OBSTACLE_FILLS:
        raise ValueError(f"generator: {generator!r} is not one of {GENERATORS}")
    fill = _OBSTACLE_FILLS[generator]
    # no constant array (NumPy, or jnp of a list or array, or a tracer closed over) in what
    # ``draw`` traces, only scalars and jnp-made values: such an array is a constant of its
    # call, JAX batches those (a draw in a ``lax.cond`` under ``vmap``), custom_vmap refuses
    cell = lambda at: jnp.where((jnp.arange(height) == at[0])[:, None],
                                bitgrid.column_span(at[1], at[1], width), 0)
    no_cell = lambda *lanes: jnp.zeros(lanes + (2,), jnp.int32)
    no_obstacles = lambda *lanes: jnp.zeros(lanes + (height, bitgrid.words(width)), jnp.uint32)
    fixed_start, fixed_goal = start is not None, goal is not None

    def attempt(key, density, start, goal):
        """An attempt's obstacles (packed), start and goal (those fixed, or drawn), and
        whether it has a path: the start cell (unless the goal overwrote it) reaches the
        goal (A.2.3's test)."""
        k_fill, k_start, k_goal = jax.random.split(key, 3)
        s = start if fixed_start else _random_cell(k_start, height, width)
        g = goal if fixed_goal else _random_cell(k_goal, height, width)
        obstacles = fill(k_fill, height, width, density)
        passable = (~obstacles & bitgrid.column_span(0, width - 1, width)) | cell(s) | cell(g)
        reached, _ = bitgrid.fill_reachable(passable, cell(s) & ~cell(g), cell(g))
        return obstacles, s, g, (reached & cell(g)).any()

    def next_attempt(key, density, start, goal, attempts):
        """The attempt after ``attempts`` (with the key the one after it takes) and whether
        another is due after it."""
        key, k_attempt = jax.random.split(key)
        obstacles, s, g, found = attempt(k_attempt, density, start, goal)
        return key, obstacles, s, g, attempts + 1, found, ~found & (attempts + 1 < max_attempts)

    def sample(obstacles, s, g, attempts, found) -> MapSample:
        rows, cols = jnp.arange(height)[:, None], jnp.arange(width)
        grid = jnp.where(bitgrid.unpack(obstacles, width), OBSTACLE, EMPTY)
        grid = jnp.where((rows == s[0]) & (cols == s[1]), START, grid)
        grid = jnp.where((rows == g[0]) & (cols == g[1]), GOAL, grid).astype(jnp.int8)
        return MapSample(jnp.where(attempts > 0, grid, jnp.int8(0)), attempts, found)

    @custom_vmap
    def draw(key, density, start, goal, active):
        """The listing's loop of attempts, for one map."""
        def body(carry):
            key, *_, attempts, _, _ = carry
            return next_attempt(key, density, start, goal, attempts)

        init = (key, no_obstacles(), no_cell(), no_cell(), jnp.int32(0), jnp.asarray(False),
                active & (max_attempts > 0))
        _, *drawn, _ = jax.lax.while_loop(lambda carry: carry[-1], body, init)
        return sample(*drawn)

    @draw.def_vmap
    def batched(axis_size, in_batched, *args):
        """The lanes' loops of attempts together, each attempt made for the lanes gathered
        :data:`DRAW_WIDTH` at a time among those still drawing."""
        along = lambda x, batched: x if batched else jnp.broadcast_to(
            x, (axis_size,) + jnp.shape(x))
        key, density, start, goal, active = jax.tree_util.tree_map(along, args,
                                                                   tuple(in_batched))
        lanes = axis_size
        width_now = min(DRAW_WIDTH, lanes) if jax.default_backend() == "cpu" else lanes

        def attempt_some(carry):
            drawing, due = carry
            picked = jnp.nonzero(due, size=width_now, fill_value=lanes)[0]
            take = lambda tree: jax.tree_util.tree_map(
                lambda x: x[jnp.minimum(picked, lanes - 1)], tree)
            made = jax.vmap(next_attempt)(take(drawing[0]), take(density), take(start),
                                          take(goal), take(drawing[4]))
            put = lambda whole, part: whole.at[picked].set(part, mode="drop")
            return (tuple(map(put, drawing, made[:-1])), put(due, made[-1]))

        drawing = (key, no_obstacles(lanes), no_cell(lanes), no_cell(lanes),
                   jnp.zeros(lanes, jnp.int32), jnp.zeros(lanes, bool))
        drawing, _ = jax.lax.while_loop(lambda carry: carry[1].any(), attempt_some,
                                        (drawing, active & (max_attempts > 0)))
        return jax.vmap(sample)(*drawing[1:]), MapSample(True, True, True)

    cell_or_none = lambda at: no_cell() if at is None else jnp.asarray(at).astype(jnp.int32)
    # a map has no derivative in its density, and custom_vmap no reverse-mode rule
    density = jax.lax.stop_gradient(jnp.asarray(density, jnp.result_type(float)))
    return draw(key, density, cell_or_none(start), cell_or_none(goal), jnp.asarray(active))


def random_map(key, height: int, width: int, density, start=None, goal=None, *,
               generator: str = "blob", max_attempts: int = DEFAULT_MAX_ATTEMPTS) -> jax.Array:
    """A random map with a path from start to goal (RandomMap, A.2.2): ``int8[H, W]``.

    See :func:`sample_map` for the arguments. Jittable and vmappable. Called with concrete
    values it checks them and raises ``ValueError`` for a density outside [0, 1], a start or
    goal outside the map, or a density at which no map with a path turned up within
    ``max_attempts``; under ``jit`` those checks cannot run, so use :func:`sample_map`, whose
    ``found`` says whether the map is valid.
    """
    if height < 2 or width < 2:
        raise ValueError(f"size: a map must be at least 2x2, got {height}x{width}")
    for name, cell in (("start", start), ("goal", goal)):
        if cell is not None and not isinstance(cell, jax.core.Tracer):
            r, c = np.asarray(cell)
            if not (0 <= r < height and 0 <= c < width):
                raise ValueError(f"{name}: ({r}, {c}) is outside the {height}x{width} map")
    check_range("density", density, 0, 1)
    sample = _sample_map_jit(key, height, width, density, start, goal,
                             generator=generator, max_attempts=max_attempts)
    check_found(sample.found, density, height, width, max_attempts)
    return sample.grid


def check_found(found, density, height: int, width: int, max_attempts: int) -> None:
    """Raise ``ValueError`` when a concrete ``found`` (of :class:`MapSample`) is false
    anywhere: the density leaves no path. Passes over traced values."""
    if not isinstance(found, jax.core.Tracer) and not np.all(found):
        raise ValueError(
            f"density: {float(np.max(density)):g} leaves no path from start to goal: no "
            f"{height}x{width} map with one was found in {max_attempts} attempts; lower it")


_sample_map_jit = jax.jit(sample_map, static_argnames=("height", "width", "generator",
                                                       "max_attempts"))



def playable(grid: jax.Array) -> jax.Array:
    """Whether an episode on ``grid`` can reach the goal (bool, jittable): every start cell
    has a path to it, or, with no start cell, some empty cell has."""
    grid = jnp.asarray(grid)
    reached = distance_field(grid, goal_position(grid)) >= 0
    starts = grid == START
    return jnp.where(starts.any(), (reached | ~starts).all(), (reached & (grid == EMPTY)).any())


_playable_batch = jax.jit(jax.vmap(playable))


def check_playable(grids) -> None:
    """Raise ``ValueError`` unless every concrete map (one [H, W], or a batch [N, H, W]) is a
    valid map (see :func:`parse`) on which an episode can reach the goal; the error names the
    map of a batch and the start cell that is cut off."""
    grids = np.asarray(grids) if not isinstance(grids, str) else parse(grids)
    batch = grids.reshape((-1,) + grids.shape[-2:])
    for index in _check_codes(batch):
        parse(batch[index])  # raises, naming what is wrong and where
    with jax.ensure_compile_time_eval():  # the maps may be constants of a traced function
        ok = np.asarray(_playable_batch(batch.astype(np.int8)))
    if ok.all():
        return
    index = int(np.argmin(ok))
    grid = batch[index]
    prefix = f"map {index}: " if grids.ndim == 3 else "map: "
    starts = np.argwhere(grid == START)
    if not len(starts):
        raise ValueError(prefix + "has no start cell and no empty cell with a path to the goal")
    with jax.ensure_compile_time_eval():
        dist = np.asarray(distance_field(grid, goal_position(grid)))
    cut_off = [tuple(cell) for cell in starts if dist[tuple(cell)] < 0]
    row, col = cut_off[0]
    raise ValueError(prefix + f"no path from the start cell at row {row}, column {col} to "
                     f"the goal ({len(cut_off)} of {len(starts)} start cells cut off)")


def _check_codes(batch: np.ndarray):
    """Indices of the maps of a batch that :func:`parse` would refuse."""
    bad_codes = ~np.isin(batch, (EMPTY, OBSTACLE, GOAL, START)).all(axis=(1, 2))
    goals = (batch == GOAL).sum(axis=(1, 2))
    small = batch.shape[1] < 2 or batch.shape[2] < 2
    return np.flatnonzero(bad_codes | (goals != 1) | small)

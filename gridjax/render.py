"""Pictures of maps, agents and results (matplotlib).

- :func:`map_rgb`: ShowMap's picture (A.2.14) as an RGB array, jittable and vmappable;
- :func:`show_map`: that picture drawn on matplotlib axes;
- :func:`trajectory`: the cells an agent visited, as a line over the map;
- :func:`value_map`: a value table as a heat map with the greedy policy as arrows;
- :func:`animate`: an episode as an animation (save it as a GIF with
  ``anim.save(path, writer="pillow")``, show it in Jupyter with
  ``IPython.display.HTML(anim.to_jshtml())``);
- :func:`learning_curve`: steps per episode averaged over trials, with a 95 % band.

ShowMap draws empty cells white, obstacles black, the goal green and the agent blue; start
cells, which ShowMap hides, are drawn light blue. Every drawing function takes an optional
``ax`` (a new figure is made without one) and returns the matplotlib object it drew on;
``obj.figure.savefig("picture.png")`` saves it.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.animation import FuncAnimation
from matplotlib.patches import Rectangle

from gridjax import maps, metrics
from gridjax.maps import MOVES, NUM_ACTIONS

__all__ = ["AGENT", "animate", "CELL_INCHES", "learning_curve", "map_rgb", "PALETTE", "show_map",
           "trajectory", "value_map"]

PALETTE = np.array([[255, 255, 255],   # EMPTY: white
                    [0, 0, 0],         # OBSTACLE: black
                    [0, 255, 0],       # GOAL: green
                    [173, 216, 230]],  # START: light blue
                   dtype=np.uint8)
"""The colour of each map code, ShowMap's colormap (A.2.14) with start cells added."""
AGENT = np.array([0, 0, 255], dtype=np.uint8)
"""The agent's colour: blue, as in ShowMap."""
CELL_INCHES = 0.3
"""The size of a cell in a new figure."""


def _check_grid(grid) -> jax.Array:
    """A map as an array, refusing anything but [height, width]; a concrete map is also
    checked by :func:`maps.parse` (which accepts text)."""
    if isinstance(grid, str):
        return jnp.asarray(maps.parse(grid))
    if np.ndim(grid) != 2:
        raise ValueError(f"grid: expected a map of shape [height, width], got shape "
                         f"{np.shape(grid)}")
    return grid if isinstance(grid, jax.core.Tracer) else jnp.asarray(maps.parse(grid))


def _check_positions(positions, shape: tuple[int, int]) -> np.ndarray:
    positions = np.asarray(positions)
    if positions.ndim != 2 or positions.shape[1] != 2 or len(positions) < 1:
        raise ValueError(f"positions: expected (row, column) pairs of shape [steps, 2], got "
                         f"shape {positions.shape}")
    if ((positions < 0) | (positions >= np.array(shape))).any():
        raise ValueError(f"positions: a cell lies outside the {shape[0]}x{shape[1]} map")
    return positions


def map_rgb(grid, position=None, scale: int = 1) -> jax.Array:
    """ShowMap's picture (A.2.14): ``uint8[H·scale, W·scale, 3]``, each cell a
    ``scale`` × ``scale`` square coloured by :data:`PALETTE`, the agent's cell (``position``,
    (row, column), when given) by :data:`AGENT`. Pure: jit it with ``scale`` static, vmap it
    over maps or positions."""
    grid = _check_grid(grid)
    image = jnp.asarray(PALETTE)[jnp.clip(grid, 0, len(PALETTE) - 1)]
    if position is not None:
        position = jnp.asarray(position)
        if position.shape != (2,):
            raise ValueError(f"position: expected (row, column), shape (2,), got shape "
                             f"{position.shape}")
        rows, cols = jnp.indices(grid.shape)
        here = (rows == position[0]) & (cols == position[1])
        image = jnp.where(here[..., None], jnp.asarray(AGENT), image)
    return jnp.repeat(jnp.repeat(image, scale, axis=0), scale, axis=1)


def _axes(ax, shape: tuple[int, int], extra_width: float = 0.0):
    if ax is not None:
        return ax
    height, width = shape
    _, ax = plt.subplots(figsize=(max(2.0, CELL_INCHES * width) + extra_width,
                                  max(2.0, CELL_INCHES * height)))
    return ax


def show_map(grid, position=None, *, ax=None, title: str | None = None):
    """Draw a map (ShowMap, A.2.14), with the agent at ``position`` when given. Cell
    (row, column) is centred on data coordinates (column, row), row 0 at the top.
    Returns the axes."""
    grid = _check_grid(grid)
    ax = _axes(ax, grid.shape)
    ax.imshow(np.asarray(map_rgb(grid, position)), interpolation="nearest")
    ax.set_xticks([])
    ax.set_yticks([])
    if title is not None:
        ax.set_title(title)
    return ax


def trajectory(grid, positions, *, ax=None, colour: str = "tab:orange",
               title: str | None = None):
    """Draw the cells an agent visited, ``positions`` int[steps, 2] in order, as a line over
    the map, a circle at the first cell and a square at the last. Returns the axes."""
    grid = _check_grid(grid)
    positions = _check_positions(positions, grid.shape)
    ax = show_map(grid, ax=ax, title=title)
    rows, cols = positions[:, 0], positions[:, 1]
    ax.plot(cols, rows, "-", color=colour, linewidth=2, label="path")
    ax.plot(cols[:1], rows[:1], "o", color=colour, markersize=8, label="first")
    ax.plot(cols[-1:], rows[-1:], "s", color=colour, markersize=8, label="last")
    return ax


def value_map(values, actions=None, grid=None, *, ax=None, cmap: str = "viridis",
              title: str | None = None, colorbar: bool = True):
    """Draw a value table as a heat map: ``values`` float[h, w], one value per cell (of the
    map, or of the reduced grid of the hierarchical agent's high level), and, when given,
    ``actions`` int[h, w], the greedy action of each cell, as arrows (0 North, 1 East,
    2 South, 3 West; any other value draws none). With ``grid`` (a map of the same shape),
    obstacles are drawn black, the goal is framed green, and neither gets an arrow.
    :func:`gridjax.agents.policy.greedy_map` gives an agent's values and actions.
    Returns the axes."""
    values = np.asarray(values, dtype=float)
    if values.ndim != 2:
        raise ValueError(f"values: expected one value per cell, shape [height, width], got "
                         f"shape {values.shape}")
    blocked = np.zeros(values.shape, bool)
    no_arrow = np.zeros(values.shape, bool)
    if grid is not None:
        grid = np.asarray(_check_grid(grid))
        if grid.shape != values.shape:
            raise ValueError(f"grid: shape {grid.shape} does not match the values' shape "
                             f"{values.shape}")
        blocked = grid == maps.OBSTACLE
        no_arrow = blocked | (grid == maps.GOAL)
    ax = _axes(ax, values.shape, extra_width=1.0 if colorbar else 0.0)
    colours = plt.get_cmap(cmap).with_extremes(bad="black")
    image = ax.imshow(np.ma.masked_where(blocked, values), cmap=colours,
                      interpolation="nearest")
    if colorbar:
        ax.figure.colorbar(image, ax=ax, fraction=0.046, pad=0.04)
    if actions is not None:
        actions = np.asarray(actions)
        if actions.shape != values.shape:
            raise ValueError(f"actions: shape {actions.shape} does not match the values' "
                             f"shape {values.shape}")
        moving = (actions >= 0) & (actions < NUM_ACTIONS) & ~no_arrow
        rows, cols = np.nonzero(moving)
        move = MOVES[actions[rows, cols]] * 0.6
        ax.quiver(cols, rows, move[:, 1], move[:, 0], angles="xy", scale_units="xy",
                  scale=1, pivot="middle", units="xy", width=0.08, headwidth=3.5,
                  headlength=3.5, headaxislength=3, color="white", edgecolor="black",
                  linewidth=0.5)
    if grid is not None:
        row, col = np.argwhere(grid == maps.GOAL)[0]
        ax.add_patch(Rectangle((col - 0.5, row - 0.5), 1, 1, fill=False,
                               edgecolor=PALETTE[maps.GOAL] / 255, linewidth=2))
    ax.set_xticks([])
    ax.set_yticks([])
    if title is not None:
        ax.set_title(title)
    return ax


def animate(grid, positions, *, interval: int = 200, ax=None,
            title: str | None = None) -> FuncAnimation:
    """An episode as an animation: one frame per cell of ``positions`` (int[steps, 2]), the
    agent drawn on the map as :func:`show_map` draws it, the frame's step in the title.
    ``interval``: milliseconds per frame. Returns the ``FuncAnimation``."""
    grid = _check_grid(grid)
    positions = _check_positions(positions, grid.shape)
    frames = np.asarray(jax.vmap(lambda p: map_rgb(grid, p))(jnp.asarray(positions)))
    own_figure = ax is None
    ax = _axes(ax, grid.shape)
    image = ax.imshow(frames[0], interpolation="nearest")
    ax.set_xticks([])
    ax.set_yticks([])
    prefix = f"{title}: " if title else ""

    def draw(t):
        image.set_data(frames[t])
        ax.set_title(f"{prefix}step {t}")
        return (image,)

    draw(0)
    animation = FuncAnimation(ax.figure, draw, frames=len(frames), interval=interval,
                              blit=False)
    if own_figure:
        plt.close(ax.figure)  # shown through the animation, not as a still as well
    return animation


def learning_curve(steps, *, labels=None, ax=None, log: bool = False,
                   title: str | None = None):
    """Steps per episode averaged over trials (the thesis's learning curves, §6.1), with
    the 95 % confidence band of that mean (:func:`gridjax.metrics.confidence_interval`).

    ``steps``: int[trials, episodes] for one curve, int[points, trials, episodes] for one per
    point (a sweep's results), or a result with a ``steps`` field of either shape (a
    :class:`gridjax.TrialResult`); its ``optimal`` distances, when it has them, are drawn as
    dashed lines. ``labels``: one per curve. ``log``: a logarithmic step axis, the band
    then cut off at the least count seen.
    Returns the axes."""
    optimal = getattr(steps, "optimal", None)
    steps = np.asarray(getattr(steps, "steps", steps), dtype=float)
    if steps.ndim not in (2, 3) or 0 in steps.shape:
        raise ValueError(f"steps: expected [trials, episodes] or [points, trials, episodes], "
                         f"got shape {steps.shape}")
    curves = steps[None] if steps.ndim == 2 else steps
    if labels is not None and len(labels) != len(curves):
        raise ValueError(f"labels: {len(labels)} given for {len(curves)} curves")
    if optimal is not None:
        optimal = np.asarray(optimal, dtype=float).reshape(len(curves), -1).mean(axis=1)
    if ax is None:
        _, ax = plt.subplots(figsize=(6, 3.5))
    episodes = np.arange(1, curves.shape[2] + 1)
    for i, curve in enumerate(curves):
        label = labels[i] if labels is not None else None
        (line,) = ax.plot(episodes, curve.mean(axis=0), label=label)
        low, high = metrics.confidence_interval(curve, axis=0)
        if log:  # the normal approximation can reach below any count seen
            low = np.maximum(low, curve.min())
        ax.fill_between(episodes, low, high, color=line.get_color(), alpha=0.25, linewidth=0)
        if optimal is not None:
            ax.axhline(optimal[i], color=line.get_color(), linestyle="--", linewidth=1)
    ax.set_xlabel("episode")
    ax.set_ylabel("steps per episode")
    if log:
        ax.set_yscale("log")
    if labels is not None:
        ax.legend()
    if title is not None:
        ax.set_title(title)
    return ax

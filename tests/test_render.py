"""gridjax.render: pixels of the map picture, drawn maps, paths, value maps, animations and
learning curves, checked against hand-computed cells and statistics."""

import matplotlib

matplotlib.use("Agg")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from PIL import Image  # noqa: E402

from gridjax import maps, render  # noqa: E402
from gridjax.trial import TrialResult  # noqa: E402

MAP = maps.parse("""
    S . . # . . . .
    . # . . . . # .
    . # . . . . # .
    . . . . G . . .
    . . . . . . . .
    # # . . . . . S
    . . . . . # . .
    . . . . . # . .
""")
WHITE, BLACK, GREEN, BLUE, LIGHT_BLUE = [0xFF] * 3, [0] * 3, [0, 0xFF, 0], [0, 0, 0xFF], \
    [173, 216, 230]


@pytest.fixture(autouse=True)
def close_figures():
    yield
    plt.close("all")


def pixel(ax, row, col, dx=0.0, dy=0.0):
    """The drawn colour at data point (col + dx, row + dy): the centre of cell (row, col)."""
    canvas = ax.figure.canvas
    canvas.draw()
    image = np.asarray(canvas.buffer_rgba())[..., :3]
    x, y = ax.transData.transform((col + dx, row + dy))
    return image[int(image.shape[0] - y), int(x)].tolist()


def test_map_rgb_colours_each_cell_and_the_agent():
    image = np.asarray(render.map_rgb(MAP, position=(4, 3), scale=2))
    assert image.shape == (16, 16, 3) and image.dtype == np.uint8
    cell = lambda r, c: image[2 * r:2 * r + 2, 2 * c:2 * c + 2].reshape(4, 3).tolist()
    assert cell(0, 3) == [BLACK] * 4 and cell(3, 4) == [GREEN] * 4
    assert cell(0, 0) == [LIGHT_BLUE] * 4 and cell(5, 7) == [LIGHT_BLUE] * 4
    assert cell(4, 3) == [BLUE] * 4 and cell(4, 4) == [WHITE] * 4
    assert (image == 0).all(axis=-1).sum() == 4 * (MAP == maps.OBSTACLE).sum()


def test_map_rgb_is_pure_under_jit_and_vmap():
    positions = jnp.array([[0, 0], [3, 3], [7, 7]])
    frames = jax.jit(jax.vmap(render.map_rgb, in_axes=(None, 0)))(jnp.asarray(MAP), positions)
    assert frames.shape == (3, 8, 8, 3)
    for frame, (r, c) in zip(np.asarray(frames), np.asarray(positions)):
        assert frame[r, c].tolist() == BLUE and (frame == BLUE).all(-1).sum() == 1
        np.testing.assert_array_equal(np.delete(frame.reshape(64, 3), r * 8 + c, 0),
                                      np.delete(render.PALETTE[MAP].reshape(64, 3), r * 8 + c, 0))


def test_show_map_draws_obstacles_dark_and_the_goal_where_it_is(tmp_path):
    ax = render.show_map(MAP, position=(6, 2), title="map")
    assert pixel(ax, 0, 3) == BLACK and pixel(ax, 5, 0) == BLACK
    assert pixel(ax, 3, 4) == GREEN and pixel(ax, 6, 2) == BLUE
    assert pixel(ax, 0, 0) == LIGHT_BLUE and pixel(ax, 7, 7) == WHITE
    ax.figure.savefig(tmp_path / "map.png", dpi=100)
    with Image.open(tmp_path / "map.png") as png:  # 8 cells of 0.3 inch at 100 dpi
        assert png.size == (240, 240)


def test_trajectory_draws_the_visited_cells_in_order():
    path = np.array([[0, 0], [0, 1], [0, 2], [1, 2], [2, 2], [3, 2], [3, 3], [3, 4]])
    ax = render.trajectory(MAP, path)
    line = ax.lines[0]
    np.testing.assert_array_equal(line.get_xdata(), path[:, 1])
    np.testing.assert_array_equal(line.get_ydata(), path[:, 0])
    orange = (np.array(matplotlib.colors.to_rgb("tab:orange")) * 255).round()
    # Half-way between (1, 2) and (2, 2) the line covers the white cell boundary.
    assert np.abs(np.array(pixel(ax, 1, 2, dy=0.5)) - orange).max() <= 2
    assert pixel(ax, 6, 6) == WHITE


def test_value_map_draws_values_obstacles_and_arrows():
    grid = maps.parse("S.#\n..G")
    values = np.array([[1.0, 2.0, 0.0], [3.0, 4.0, 9.0]])
    actions = np.array([[1, 2, 0], [0, 7, 3]])
    ax = render.value_map(values, actions, grid)
    viridis = plt.get_cmap("viridis")
    colour = lambda v: (np.array(viridis((v - 1) / 8)[:3]) * 255).round()
    # Heat: the value range is 1..9 (the obstacle's 0 is masked); sample off the arrows.
    assert pixel(ax, 0, 2) == BLACK
    assert np.abs(np.array(pixel(ax, 1, 2)) - colour(9)).max() <= 1
    assert np.abs(np.array(pixel(ax, 0, 0, dx=0.4, dy=0.4)) - colour(1)).max() <= 1
    quiver = ax.collections[-1]
    # No arrow on the obstacle, on the goal or for action 7: three arrows.
    np.testing.assert_array_equal(quiver.get_offsets(), [[0, 0], [1, 0], [0, 1]])
    np.testing.assert_allclose(np.c_[quiver.U, quiver.V], [[0.6, 0], [0, 0.6], [0, -0.6]])
    (frame,) = ax.patches  # the goal, framed
    assert frame.get_xy() == (1.5, 0.5) and frame.get_width() == frame.get_height() == 1
    # North, in data coordinates row - 1, points up on the screen.
    top, bottom = (ax.transData.transform(p)[1] for p in [(0, 0.7), (0, 1.3)])
    assert top > bottom


def test_value_map_on_a_reduced_grid_has_no_obstacles():
    ax = render.value_map(np.arange(4.0).reshape(2, 2), np.zeros((2, 2), int))
    assert len(ax.collections[-1].get_offsets()) == 4


def test_renders_refuse_wrong_shapes():
    with pytest.raises(ValueError, match=r"grid: expected a map of shape \[height, width\], "
                                         r"got shape \(2, 8, 8\)"):
        render.map_rgb(np.stack([MAP, MAP]))
    with pytest.raises(ValueError, match=r"grid: shape \(8, 8\) does not match the values' "
                                         r"shape \(2, 2\)"):
        render.value_map(np.zeros((2, 2)), grid=MAP)
    with pytest.raises(ValueError, match=r"values: expected one value per cell"):
        render.value_map(np.zeros((2, 2, 4)))
    with pytest.raises(ValueError, match=r"positions: a cell lies outside the 8x8 map"):
        render.trajectory(MAP, [[0, 0], [0, 8]])
    with pytest.raises(ValueError, match=r"position: expected \(row, column\)"):
        render.map_rgb(MAP, position=(1, 2, 3))
    with pytest.raises(ValueError, match="exactly one goal"):
        render.show_map(np.zeros((3, 3), int))
    with pytest.raises(ValueError, match=r"steps: expected \[trials, episodes\]"):
        render.learning_curve(np.zeros(5))


def test_an_episode_animates_to_a_gif(tmp_path):
    path = np.array([[2, 2], [2, 3], [3, 3], [3, 4]])
    figure = plt.figure(figsize=(2.4, 2.4))
    animation = render.animate(MAP, path, interval=100, ax=figure.add_axes((0, 0, 1, 1)))
    animation.save(tmp_path / "episode.gif", writer="pillow", dpi=50)
    with Image.open(tmp_path / "episode.gif") as gif:
        assert gif.n_frames == 4 and gif.size == (120, 120)  # 2.4 inches at 50 dpi
        centres = []
        for frame in range(4):
            gif.seek(frame)
            rgb = np.asarray(gif.convert("RGB")).astype(int)
            blue = np.argwhere((rgb[..., 2] > 200) & (rgb[..., :2].max(-1) < 60))
            centres.append(blue.mean(axis=0))
    # The blue agent moves East, South, East: 15 pixels per cell at 50 dpi.
    steps = np.diff(np.array(centres), axis=0)
    np.testing.assert_allclose(steps, [[0, 15], [15, 0], [0, 15]], atol=1.5)


def test_learning_curve_draws_the_mean_and_its_confidence_band():
    steps = np.array([[10, 8, 6], [20, 8, 6], [30, 8, 9]])
    result = TrialResult(steps=steps, optimal=np.array([5, 5, 8]), agent=None, env=None)
    ax = render.learning_curve(result)
    line = ax.lines[0]
    np.testing.assert_array_equal(line.get_xdata(), [1, 2, 3])
    np.testing.assert_allclose(line.get_ydata(), [20, 8, 7])
    band = ax.collections[0].get_paths()[0].vertices
    first = band[np.isclose(band[:, 0], 1), 1]
    half = 1.959963984540054 * 10 / np.sqrt(3)  # standard deviation 10 over 3 trials
    np.testing.assert_allclose([first.min(), first.max()], [20 - half, 20 + half])
    second = band[np.isclose(band[:, 0], 2), 1]
    np.testing.assert_allclose([second.min(), second.max()], [8, 8])  # no spread
    assert ax.lines[1].get_ydata()[0] == 6  # the mean optimal distance, dashed
    ax = render.learning_curve(np.stack([steps, steps + 100]), labels=["a", "b"], log=True)
    assert len(ax.lines) == 2 and ax.get_yscale() == "log"
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["a", "b"]
    # On a log axis a band reaching below zero stops at the least count seen.
    ax = render.learning_curve(np.array([[1, 5], [100, 5]]), log=True)
    assert ax.collections[0].get_paths()[0].vertices[:, 1].min() == 1

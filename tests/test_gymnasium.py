"""gridjax.gymnasium: Gymnasium's own environment checker, rendering, options, the trial
semantics of reset, and the vector environment stepping a batch."""

import warnings

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

gymnasium = pytest.importorskip("gymnasium")

import gridjax.gymnasium  # noqa: E402, F401  (registers the environment)
from gymnasium.utils.env_checker import check_env  # noqa: E402

from gridjax import maps  # noqa: E402

MAP = """
    S . . # . . . .
    . # . . . . # .
    . # . . . . # .
    . . . . G . . .
    . . . . . . . .
    # # . . . . . .
    . . . . . # . .
    . . . . . # . .
"""


def test_check_env_passes_for_the_registered_environment():
    env = gymnasium.make("gridjax/GridWorld-v0", height=8, width=8, density=0.2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # check_env reports some problems as warnings
        check_env(env.unwrapped)  # also makes it in "human" and "rgb_array" render modes
    obs, info = env.reset(seed=3)
    assert obs.dtype == np.int32 and obs.shape == (2,) and info == {"episode": 1, "time": 0}


def test_rgb_array_frames_show_the_map_and_the_agent():
    env = gymnasium.make("gridjax/GridWorld-v0", grid=MAP, render_mode="rgb_array",
                         render_scale=4)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (32, 32, 3) and frame.dtype == np.uint8
    cell = lambda r, c: frame[4 * r:4 * r + 4, 4 * c:4 * c + 4].reshape(-1, 3)
    assert (cell(0, 3) == 0).all() and (cell(3, 4) == [0, 255, 0]).all()
    assert (cell(0, 0) == [0, 0, 255]).all()  # the agent on the start cell
    env.step(1)
    assert (env.render()[0:4, 4:8] == [0, 0, 255]).all()
    assert (env.render()[0:4, 0:4] == [173, 216, 230]).all()  # the start cell left behind


def test_human_rendering_draws_into_a_figure():
    env = gridjax.gymnasium.GridWorldEnv(grid=MAP, render_mode="human")
    env.reset(seed=0)
    assert env.render() is None
    image = env._figure.axes[0].images[0].get_array()  # 16 pixels per cell
    assert tuple(image[8, 8]) == (0, 0, 255) and tuple(image[3 * 16 + 8, 4 * 16 + 8]) == (
        0, 255, 0)
    env.close()
    assert env._figure is None


def test_reset_continues_the_trial_unless_asked_for_a_new_map():
    env = gridjax.gymnasium.GridWorldEnv(8, 8, density=0.3)
    env.reset(seed=1)
    grid = env.unwrapped._state.grid
    _, info = env.reset()
    assert info["episode"] == 2 and (env._state.grid == grid).all()
    env.reset(options={"new_map": True})
    assert int(env._state.episode) == 1 and not (env._state.grid == grid).all()
    obs, info = env.reset(options={"grid": MAP})
    assert obs.tolist() == [0, 0] and info["episode"] == 1
    np.testing.assert_array_equal(env._state.grid, maps.parse(MAP))


def test_steps_and_rewards_on_a_given_map():
    env = gridjax.gymnasium.GridWorldEnv(grid=MAP, max_steps=3)
    obs, _ = env.reset(seed=0)
    assert obs.tolist() == [0, 0]
    assert env.step(0)[:4] == (pytest.approx(np.array([0, 0])), -5.0, False, False)
    obs, reward, terminated, truncated, info = env.step(1)
    assert obs.tolist() == [0, 1] and reward == -1.0 and not terminated and not truncated
    assert env.step(2)[3] is True and info["time"] == 2  # the third step hits the cap


@pytest.mark.parametrize("options, message", [
    ({"density": 1.5}, r"density: 1.5 is outside \[0, 1\]"),
    ({"new_map": "yes"}, r"new_map: 'yes' is not a bool"),
    ({"start": (0, 0)}, r"options: unknown key 'start'; the options are \('new_map', "
                        r"'density', 'grid'\)"),
    ({"density": 0.3, "grid": "S.\n.G"}, r"grid: shape 2x2 does not fit this 8x8 gridworld"),
])
def test_bad_reset_options_are_named_and_change_nothing(options, message):
    env = gridjax.gymnasium.GridWorldEnv(grid=MAP)
    with pytest.raises(ValueError, match=message):
        env.reset(seed=0, options=options)
    assert env.params.density == 0.2


def test_bad_construction_and_actions_are_named():
    with pytest.raises(ValueError, match=r"render_mode: 'video' is not one of"):
        gridjax.gymnasium.GridWorldEnv(render_mode="video")
    with pytest.raises(ValueError, match=r"colour: not a parameter of the gridworld"):
        gridjax.gymnasium.GridWorldEnv(colour=1)
    with pytest.raises(ValueError, match=r"observation: 'pixels' is not one of"):
        gridjax.gymnasium.GridWorldEnv(observation="pixels")
    env = gridjax.gymnasium.GridWorldEnv(grid=MAP)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action: 4 is not one of 0 \(North\)"):
        env.step(4)


def test_the_vector_environment_steps_a_batch_and_resets_in_the_same_step():
    envs = gymnasium.make_vec("gridjax/GridWorld-v0", num_envs=5, grid=MAP, max_steps=2)
    assert isinstance(envs, gridjax.gymnasium.GridWorldVectorEnv)
    assert envs.single_action_space == gymnasium.spaces.Discrete(4)
    assert envs.observation_space.shape == (5, 2)
    obs, info = envs.reset(seed=0)
    assert obs.tolist() == [[0, 0]] * 5 and info["episode"].tolist() == [1] * 5
    obs, reward, terminated, truncated, info = envs.step(np.array([1, 2, 0, 3, 1]))
    assert obs.tolist() == [[0, 1], [1, 0], [0, 0], [0, 0], [0, 1]]
    assert reward.tolist() == [-1, -1, -5, -5, -1] and not (terminated | truncated).any()
    obs, reward, terminated, truncated, info = envs.step(np.array([1, 2, 0, 3, 2]))
    assert truncated.all() and not terminated.any()  # max_steps 2
    assert info["final_obs"].tolist() == [[0, 2], [2, 0], [0, 0], [0, 0], [1, 1]][:4] + \
        [[0, 1]]  # (1, 1) is an obstacle: the last one stays at (0, 1)
    assert info["_final_obs"].all() and obs.tolist() == [[0, 0]] * 5  # the next episode
    assert info["episode"].tolist() == [2] * 5 and info["time"].tolist() == [0] * 5
    assert len(envs.render() or ()) == 0  # no render mode
    with pytest.raises(ValueError, match=r"actions: expected 5 actions in 0..3"):
        envs.step(np.array([1, 2, 0]))


def test_the_vector_environment_draws_a_map_per_environment():
    envs = gridjax.gymnasium.GridWorldVectorEnv(16, 8, 8, density=0.2,
                                                render_mode="rgb_array")
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (16, 2) and envs.observation_space.contains(obs)
    grids = np.asarray(envs._state.grid)
    assert len({g.tobytes() for g in grids}) == 16
    frames = envs.render()
    assert len(frames) == 16 and frames[0].shape == (128, 128, 3)  # 16 pixels per cell
    for frame, grid in zip(frames, grids):
        np.testing.assert_array_equal(frame[::16, ::16][grid == maps.OBSTACLE], 0)

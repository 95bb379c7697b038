"""The MLP feature detector (§4.2, Figure 4.1; §4.4): training, accuracy against the rule
computed here in NumPy on patches that the NumPy reference (tests/reference.py) cuts
from held-out maps, hand-made patches, .npz round trips, jit and vmap, and the feature and
hierarchical agents whose state it gives."""

import itertools

import chex
import jax
import numpy as np
import pytest

import reference
from gridjax import agents, config, detectors, maps
from gridjax.env import EnvParams
from gridjax.trial import Trial

SMALL = detectors.TrainConfig(maps=8, map_size=12, steps=300, batch=128)
"""A detector trained in a fraction of a second (compiling aside)."""
ALL_3X3 = np.array(list(itertools.product([0, 1], repeat=9)), np.int8).reshape(-1, 3, 3)


def rule(area) -> np.ndarray:
    """The documented rule, independently: bit 0 North of the centre blocked, 1 East,
    2 South, 3 West."""
    area = np.asarray(area)
    c = area.shape[-1] // 2
    return ((area[..., c - 1, c] != 0) * 1 + (area[..., c, c + 1] != 0) * 2
            + (area[..., c + 1, c] != 0) * 4 + (area[..., c, c - 1] != 0) * 8)


def held_out_patches(size: int, n_maps: int = 6, side: int = 24, seed: int = 7):
    """Every patch the agents see on ``n_maps`` maps of the NumPy RandomMap (density 0.2):
    centred on each free cell (the feature agent's) and ahead of it in each direction
    (the hierarchical agent's low level), as GetArea cuts them."""
    rng = np.random.default_rng(seed)
    patches = []
    for _ in range(n_maps):
        m = reference.random_map(side, side, 0.2, rng.random)
        for x, y in zip(*np.nonzero(m != 1)):
            patches += [reference.get_area(m, (x, y), d, size) for d in (-1, 0, 1, 2, 3)]
    return np.stack(patches)


classify = jax.jit(detectors.classify)


@pytest.fixture(scope="module")
def trained():
    weights, history = detectors.train(jax.random.key(0), SMALL)
    return jax.device_get(weights), np.asarray(history["loss"])


@pytest.fixture(scope="module")
def patches_3x3():
    return held_out_patches(3)


def accuracy(weights, patches) -> float:
    return float((np.asarray(classify(weights, patches)) == rule(patches)).mean())


def test_loss_falls_and_held_out_accuracy(trained, patches_3x3):
    weights, loss = trained
    assert loss.shape == (SMALL.steps,)
    assert loss[-20:].mean() < 0.05 * loss[:20].mean()
    assert accuracy(weights, patches_3x3) >= 0.97


def test_shipped_detectors_follow_the_rule(patches_3x3):
    f3 = detectors.default_weights(3)
    assert accuracy(f3, patches_3x3) >= 0.99
    assert accuracy(f3, ALL_3X3) == 1.0  # every 3x3 patch there is
    assert accuracy(detectors.default_weights(5), held_out_patches(5, n_maps=2)) >= 0.99


@pytest.mark.parametrize("picture, name", [
    ("...\n...\n...", "open area"),
    ("..#\n..#\n..#", "vertical wall E"),
    ("#..\n#..\n#..", "vertical wall W"),
    ("###\n...\n...", "horizontal wall N"),
    ("...\n...\n###", "horizontal wall S"),
    ("###\n#..\n#..", "corner NW"),
    ("#.#\n#.#\n#.#", "corridor N-S"),
    ("###\n...\n###", "corridor E-W"),
    ("###\n#.#\n#.#", "dead end open S"),
    ("#.#\n.#.\n#.#", "open area"),  # diagonals and the centre are not the rule's
    ("###\n###\n###", "enclosed"),
])
def test_hand_made_patches(picture, name):
    area = np.array([[c == "#" for c in row] for row in picture.split("\n")], np.int8)
    assert detectors.CLASSES[int(classify(detectors.default_weights(3), area))] == name


def test_saved_and_loaded_weights_give_the_same_classes(trained, tmp_path):
    weights, _ = trained
    path = detectors.save(tmp_path / "d.npz", weights)
    loaded = detectors.load(path, feature_size=3)
    assert sorted(loaded) == sorted(weights)
    np.testing.assert_array_equal(classify(loaded, ALL_3X3), classify(weights, ALL_3X3))


def test_classify_holds_under_jit_and_vmap_one_compile_per_shape(trained):
    weights, _ = trained
    one_by_one = np.array([int(detectors.classify(weights, p)) for p in ALL_3X3[:40]])

    @jax.jit
    @chex.assert_max_traces(n=1)
    def batch(weights, patches):
        return jax.vmap(detectors.classify, (None, 0))(weights, patches)

    np.testing.assert_array_equal(batch(weights, ALL_3X3[:40]), one_by_one)
    batch(detectors.default_weights(3), ALL_3X3[:40])  # other weights, same shapes


def _lanes(agent, grids, steps: int):
    trial = Trial(agent, 3, 12, 12, dynamic=False)
    params = EnvParams(max_steps=200)

    @jax.jit
    @chex.assert_max_traces(n=1)
    def run(agent_params, keys):
        lanes = jax.vmap(trial.begin, (0, 0, None, None))(keys, grids, agent_params, params)
        return jax.lax.fori_loop(0, steps, lambda _, lane: jax.vmap(trial.step)(lane), lanes)

    return run


def test_feature_agent_state_is_the_detector_class():
    grids = jax.vmap(lambda k: maps.random_map(k, 12, 12, 0.2))(
        jax.random.split(jax.random.key(3), 4))
    agent = agents.make("feature", "described", detector="mlp")
    assert agent.learner(12, 12).table.n_states == len(detectors.CLASSES) == 16
    run = _lanes(agent, grids, 25)
    lanes = run(agent.params, jax.random.split(jax.random.key(4), 4))
    run(agent.params.replace(detector=dict(agent.params.detector, b0=agent.params.detector[
        "b0"] + 0.0)), jax.random.split(jax.random.key(5), 4))  # new weights: no new compile
    assert lanes.agent.q.shape == (4, 16 * 4)
    for grid, position, state in zip(np.asarray(grids), np.asarray(lanes.env.position),
                                     np.asarray(lanes.agent.state)):
        assert state == rule(reference.get_area(grid, position, -1, 3))


def test_hierarchical_low_state_is_the_class_of_the_patch_ahead():
    grids = jax.vmap(lambda k: maps.random_map(k, 12, 12, 0.2))(
        jax.random.split(jax.random.key(6), 3))
    agent = agents.make("hierarchical", "reported", detector="mlp")
    assert agent.learner(12, 12).low.n_states == 16
    assert agents.make("hierarchical", "reported", detector="mlp", low_sees_goal=True,
                       low_actions="absolute").learner(12, 12).low.n_states == 16 * 2 * 4
    lanes = _lanes(agent, grids, 15)(agent.params, jax.random.split(jax.random.key(7), 3))
    for grid, position, direction, state in zip(
            np.asarray(grids), np.asarray(lanes.env.position),
            np.asarray(lanes.agent.direction), np.asarray(lanes.agent.low.state)):
        assert state == rule(reference.get_area(grid, position, int(direction), 3))


def test_a_sweep_config_can_ask_for_the_mlp_detector():
    raw = dict(name="d", trials=1, episodes=1, env=dict(size=8),
               agents=[dict(name="feature", label="patch"),
                       dict(name="feature", label="mlp", detector="mlp")])
    patch, mlp = config.from_dict(raw).points()
    assert patch.signature != mlp.signature
    assert mlp.make_agent().params.detector["w0"].shape == (9, 32)


def test_bad_detector_input_names_the_field(trained, tmp_path):
    weights, _ = trained
    with pytest.raises(ValueError, match=r"detector: 'cnn' is not one of \('patch', 'mlp'\)"):
        agents.make("feature", detector="cnn")
    with pytest.raises(ValueError, match="detector_weights: weights for 3×3 patches, the "
                                         "agent's feature_size is 5"):
        agents.make("feature", detector="mlp", feature_size=5, detector_weights=weights)
    wrong = dict(weights, w1=weights["w1"][:, :8], b1=weights["b1"][:8])
    with pytest.raises(ValueError, match="detector_weights: 8 outputs, the rule "
                                         "'blocked_neighbours' has 16 classes"):
        agents.make("feature", detector="mlp", detector_weights=wrong)
    with pytest.raises(ValueError, match="detector_weights: no such file"):
        agents.make("hierarchical", detector="mlp", detector_weights=str(tmp_path / "x.npz"))
    with pytest.raises(ValueError, match="detector_weights: given, but 'feature' has "
                                         "detector='patch'"):
        agents.make("feature", detector_weights=weights)
    with pytest.raises(ValueError, match="detector_weights: given, but 'qlambda' has no"):
        agents.make("qlambda", detector_weights=weights)
    with pytest.raises(ValueError, match="feature_size: 4 is not 3 or 5"):
        detectors.TrainConfig(feature_size=4)
    with pytest.raises(ValueError, match=r"agents\[1\].detector: 'x' is not one of"):
        config.from_dict(dict(name="d", trials=1, episodes=1, agents=[
            dict(name="feature", label="a"), dict(name="feature", label="b", detector="x")]))

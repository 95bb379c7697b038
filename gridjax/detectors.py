"""The neural feature detector the thesis proposes (§4.2, Figure 4.1; §4.4): a multi-layer
perceptron "trained to recognize environmental features prior to inclusion in the RL
agent", whose input is the area around the agent and whose output is "an index
representing the current state to be used by the RL agent".

Input: an F×F obstacle patch of :func:`gridjax.features.patch` (1 an obstacle or outside
the map, 0 free; F = 3 by default, 5 allowed), read row-major as F² numbers.

The rule (:func:`label`), a wall-orientation reading of the patch that keeps only what a
move needs: for each side of the patch's centre cell (North: the row above, East, South,
West), whether the cell next to the centre on that side is blocked. The class index sets
bit 0 for North, 1 for East, 2 for South, 3 for West, so 16 classes (:data:`CLASSES`):

- 0 ``open area``: no neighbour blocked;
- 1, 4 ``horizontal wall N`` / ``S``; 2, 8 ``vertical wall E`` / ``W``: one blocked;
- 3, 6, 12, 9 ``corner NE``, ``corner SE``, ``corner SW``, ``corner NW``: two adjacent;
- 5 ``corridor E-W`` (walls N and S), 10 ``corridor N-S`` (walls E and W);
- 14, 13, 11, 7 ``dead end open N``, ``E``, ``S``, ``W``: three blocked;
- 15 ``enclosed``.

For the feature agent's patch, centred on the agent, the classes are exactly which of its
four moves hit something: 16 states where the raw patch has 2^(F²) (512 for F = 3), and
its diagonal cells are left out. For the hierarchical agent's low level, whose patch lies
just beyond the agent in the desired direction and is turned so that direction points up,
South is the cell straight ahead of the agent, North the one three ahead and East and West
the cells beside the one two ahead. The goal is no class of the detector: the patch counts
it as free, and the hierarchical agent's ``low_sees_goal`` doubles its states with the
goal's presence, whichever detector it uses.

Training (:func:`train`, a pure jitted function of a key): the patches around every cell of
maps of the thesis's generator (:func:`gridjax.maps.sample_map`, densities uniform in a
range, the cells of a margin outside the map included: the low level's patch can lie
there), labelled by the rule, sampled so that each class is drawn equally often (on random
maps an open area is far more common than a dead end), softmax cross-entropy minimised with
optax's Adam. :func:`evaluate` gives the accuracy, overall and per class, on the patches of
maps drawn from another key. The detectors that ship with the package
(``gridjax/data/detector_f3.npz`` and ``detector_f5.npz``, :func:`default_weights`) were
trained with

    gridjax train-detector --feature-size F --out gridjax/data/detector_fF.npz

(seed 0, :class:`TrainConfig`'s defaults; their accuracy is benchmarks/RESULTS.md item 72).
Weights are a dict of arrays ``w0, b0, w1, b1, ...`` (``w_i``: float32[inputs, outputs]),
saved and loaded as ``.npz`` with the patch size and the rule's name beside them.
"""

from __future__ import annotations

import dataclasses
import functools
from importlib import resources
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax

from gridjax import features, maps

__all__ = ["CLASSES", "classify", "default_weights", "evaluate", "init_weights", "label",
           "load", "logits", "RULE", "save", "TrainConfig", "train", "training_patches",
           "check_weights"]

RULE = "blocked_neighbours"
"""The name of the labelling rule, saved with the weights."""


def _class_name(index: int) -> str:
    blocked = [side for bit, side in enumerate("NESW") if index >> bit & 1]
    free = [side for side in "NESW" if side not in blocked]
    if not blocked:
        return "open area"
    if len(blocked) == 1:
        return ("horizontal wall " if blocked[0] in "NS" else "vertical wall ") + blocked[0]
    if len(blocked) == 2:
        if set(blocked) == {"N", "S"}:
            return "corridor E-W"
        if set(blocked) == {"E", "W"}:
            return "corridor N-S"
        return "corner " + "".join(sorted(blocked, key="NSEW".index))
    if len(blocked) == 3:
        return "dead end open " + free[0]
    return "enclosed"


CLASSES = tuple(_class_name(index) for index in range(16))
"""The detector's classes, by index (see the module's docstring)."""


def label(area) -> jax.Array:
    """The rule's class of an F×F patch (int8 or bool, or a batch ``[..., F, F]``): bit 0
    for a blocked cell North of the centre, 1 East, 2 South, 3 West. int32."""
    area = jnp.asarray(area)
    c = area.shape[-1] // 2
    sides = (area[..., c - 1, c], area[..., c, c + 1], area[..., c + 1, c], area[..., c, c - 1])
    return sum((side != 0).astype(jnp.int32) << bit for bit, side in enumerate(sides))


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """How a detector is trained (static: one compile per config).

    feature_size: F, odd, 3 or 5; hidden: the hidden layers' widths (ReLU); maps: maps
    drawn; map_size: their side; densities: the range their densities are drawn from;
    steps, batch, learning_rate: Adam's steps, patches per step and step size."""
    feature_size: int = 3
    hidden: tuple = (32,)
    maps: int = 64
    map_size: int = 16
    densities: tuple = (0.1, 0.4)
    steps: int = 1500
    batch: int = 256
    learning_rate: float = 0.01

    def __post_init__(self):
        size = self.feature_size
        if isinstance(size, bool) or not isinstance(size, int) or size not in (3, 5):
            raise ValueError(f"feature_size: {size!r} is not 3 or 5 (F)")
        if not self.hidden or any(not isinstance(h, int) or h < 1 for h in self.hidden):
            raise ValueError(f"hidden: {self.hidden!r} is not a non-empty tuple of widths >= 1")
        for name in ("maps", "steps", "batch"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name}: {value!r} is not an integer >= 1")
        if not isinstance(self.map_size, int) or self.map_size < 4:
            raise ValueError(f"map_size: {self.map_size!r} is not an integer >= 4")
        low, high = self.densities
        if not 0 <= low <= high < 1:
            raise ValueError(f"densities: {self.densities!r} is not a range within [0, 1)")
        if not self.learning_rate > 0:
            raise ValueError(f"learning_rate: {self.learning_rate!r} is not > 0")


def init_weights(key, feature_size: int, hidden: tuple) -> dict:
    """He-initialised weights of an MLP from F² inputs through ``hidden`` to the classes."""
    widths = (feature_size ** 2, *hidden, len(CLASSES))
    weights = {}
    for i, (n_in, n_out) in enumerate(zip(widths[:-1], widths[1:])):
        weights[f"w{i}"] = (jax.random.normal(jax.random.fold_in(key, i), (n_in, n_out))
                            * jnp.sqrt(2.0 / n_in)).astype(jnp.float32)
        weights[f"b{i}"] = jnp.zeros(n_out, jnp.float32)
    return weights


def logits(weights: dict, area) -> jax.Array:
    """The MLP's class scores for a patch (or a batch ``[..., F, F]``): float32[..., 16]."""
    area = jnp.asarray(area)
    x = area.reshape(*area.shape[:-2], -1).astype(jnp.float32)
    layers = len(weights) // 2
    for i in range(layers):
        x = x @ weights[f"w{i}"] + weights[f"b{i}"]
        if i < layers - 1:
            x = jax.nn.relu(x)
    return x


def classify(weights: dict, area) -> jax.Array:
    """The detector's class of a patch (its logits' argmax): int32, the state index the
    feature and hierarchical agents use with ``detector="mlp"``."""
    return jnp.argmax(logits(weights, area), axis=-1).astype(jnp.int32)


def training_patches(key, feature_size: int, n_maps: int, map_size: int, densities):
    """The patches around every cell (and a margin of F//2 + 1 cells outside) of ``n_maps``
    maps of the thesis's generator, densities uniform in ``densities``: (patches
    int8[N, F, F], labels int32[N], valid bool[N]; a map that found no path is not valid)."""
    k_density, k_maps = jax.random.split(key)
    density = jax.random.uniform(k_density, (n_maps,), minval=densities[0],
                                 maxval=densities[1])
    samples = jax.vmap(lambda k, d: maps.sample_map(k, map_size, map_size, d,
                                                    max_attempts=50))(
        jax.random.split(k_maps, n_maps), density)
    margin = feature_size // 2 + 1
    span = np.arange(-margin, map_size + margin)
    cells = jnp.asarray(np.stack(np.meshgrid(span, span, indexing="ij"), -1).reshape(-1, 2))
    around = lambda grid: jax.vmap(lambda cell: features.patch(
        grid, cell, features.CENTRED, feature_size))(cells)
    patches = jax.vmap(around)(samples.grid).reshape(-1, feature_size, feature_size)
    valid = jnp.repeat(samples.found, cells.shape[0])
    return patches, label(patches), valid


def _loss(weights, patches, labels):
    return optax.softmax_cross_entropy_with_integer_labels(
        logits(weights, patches), labels).mean()


@functools.partial(jax.jit, static_argnames="config")
def train(key, config: TrainConfig = TrainConfig()):
    """Train a detector: (weights, history) with history ``{"loss": float32[steps]}``, the
    mini-batch loss at each step. A pure function of ``key``."""
    k_data, k_init, k_steps = jax.random.split(key, 3)
    patches, labels, valid = training_patches(k_data, config.feature_size, config.maps,
                                              config.map_size, config.densities)
    counts = jnp.zeros(len(CLASSES)).at[labels].add(valid)
    # Each class drawn equally often: a patch's chance is 1 / (its class's count).
    chance = jnp.where(valid, 1.0 / jnp.maximum(counts[labels], 1), 0.0)
    weights = init_weights(k_init, config.feature_size, config.hidden)
    optimiser = optax.adam(config.learning_rate)

    def step(carry, key):
        weights, opt_state = carry
        rows = jax.random.choice(key, labels.shape[0], (config.batch,), p=chance)
        loss, grads = jax.value_and_grad(_loss)(weights, patches[rows], labels[rows])
        updates, opt_state = optimiser.update(grads, opt_state)
        return (optax.apply_updates(weights, updates), opt_state), loss

    (weights, _), losses = jax.lax.scan(step, (weights, optimiser.init(weights)),
                                        jax.random.split(k_steps, config.steps))
    return weights, {"loss": losses}


@functools.partial(jax.jit, static_argnames=("feature_size", "n_maps", "map_size"))
def _scores(weights, key, feature_size: int, n_maps: int, map_size: int, densities):
    patches, labels, valid = training_patches(key, feature_size, n_maps, map_size, densities)
    right = (classify(weights, patches) == labels) & valid
    per_class = jnp.zeros(len(CLASSES)).at[labels].add(valid)
    return right.sum() / valid.sum(), jnp.zeros(len(CLASSES)).at[labels].add(right), per_class


def evaluate(weights: dict, key, n_maps: int = 64, map_size: int = 32,
             densities=(0.2, 0.2)) -> dict:
    """The detector's accuracy on the patches of ``n_maps`` maps drawn from ``key`` (held
    out when it is not the training key), as :func:`training_patches` draws them:
    ``{"accuracy": float, "per_class": {name: accuracy or None}, "counts": {name: int}}``."""
    feature_size = check_weights(weights)
    accuracy, right, counts = jax.device_get(_scores(
        weights, key, feature_size, n_maps, map_size, jnp.asarray(densities, jnp.float32)))
    return {"accuracy": float(accuracy),
            "per_class": {name: float(r / n) if n else None
                          for name, r, n in zip(CLASSES, right, counts)},
            "counts": {name: int(n) for name, n in zip(CLASSES, counts)}}


def check_weights(weights, feature_size: int | None = None, field: str = "detector_weights"
                  ) -> int:
    """The patch size F of ``weights`` after checking that they are an MLP from F² inputs
    to the 16 classes (and that F equals ``feature_size`` when given); else ValueError
    naming ``field``."""
    if not isinstance(weights, dict) or not weights or len(weights) % 2:
        raise ValueError(f"{field}: expected a dict of arrays w0, b0, w1, b1, ...")
    layers = len(weights) // 2
    names = {f"{kind}{i}" for i in range(layers) for kind in "wb"}
    if set(weights) != names:
        raise ValueError(f"{field}: keys {sorted(weights)} are not w0, b0, ..., "
                         f"w{layers - 1}, b{layers - 1}")
    shapes = [(np.shape(weights[f"w{i}"]), np.shape(weights[f"b{i}"])) for i in range(layers)]
    for i, (w, b) in enumerate(shapes):
        if len(w) != 2 or b != w[1:] or (i and w[0] != shapes[i - 1][0][1]):
            raise ValueError(f"{field}: layer {i} has weights {w} and biases {b}, which do "
                             f"not chain")
    inputs, outputs = shapes[0][0][0], shapes[-1][0][1]
    size = int(round(inputs ** 0.5))
    if size * size != inputs:
        raise ValueError(f"{field}: {inputs} inputs are not an F×F patch")
    if outputs != len(CLASSES):
        raise ValueError(f"{field}: {outputs} outputs, the rule {RULE!r} has "
                         f"{len(CLASSES)} classes")
    if feature_size is not None and size != feature_size:
        raise ValueError(f"{field}: weights for {size}×{size} patches, the agent's "
                         f"feature_size is {feature_size}")
    return size


def save(path, weights: dict) -> Path:
    """Write ``weights`` to ``path`` (.npz) with their patch size and rule."""
    size = check_weights(weights, field="weights")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as file:
        np.savez(file, feature_size=size, rule=RULE,
                 **{name: np.asarray(value, np.float32) for name, value in weights.items()})
    return path


@functools.lru_cache(maxsize=16)
def _load_file(path: str, mtime: float) -> dict:
    try:
        with np.load(path) as data:
            stored = {name: data[name] for name in data.files}
    except FileNotFoundError:
        raise ValueError(f"detector_weights: no such file {path!r}") from None
    except (OSError, ValueError) as error:
        raise ValueError(f"detector_weights: {path!r} is not a detector's .npz: {error}"
                         ) from None
    rule = str(stored.pop("rule", ""))
    if rule != RULE:
        raise ValueError(f"detector_weights: {path!r} was trained for the rule {rule!r}, "
                         f"not {RULE!r}")
    stored.pop("feature_size", None)
    return {name: np.asarray(value, np.float32) for name, value in stored.items()}


def load(path, feature_size: int | None = None) -> dict:
    """Weights saved by :func:`save` (checked; F must equal ``feature_size`` when given)."""
    path = Path(path)
    mtime = path.stat().st_mtime if path.exists() else 0.0
    weights = dict(_load_file(str(path), mtime))
    check_weights(weights, feature_size)
    return weights


def default_weights(feature_size: int = 3) -> dict:
    """The detector that ships with the package for F×F patches (see the module's
    docstring for how it was trained)."""
    name = f"detector_f{feature_size}.npz"
    shipped = resources.files("gridjax") / "data" / name
    if not shipped.is_file():
        raise ValueError(f"detector_weights: no detector ships for feature_size "
                         f"{feature_size}; train one with `gridjax train-detector "
                         f"--feature-size {feature_size}` and pass its path")
    with resources.as_file(shipped) as path:
        return load(path, feature_size)

"""gridjax: tabular reinforcement learning on gridworlds as pure, jit-compiled JAX functions."""

from gridjax import rng

rng.lower_threefry()  # as GRIDJAX_THREEFRY says, before anything is lowered (gridjax.rng)

from gridjax import agents, features, maps, metrics  # noqa: E402
from gridjax.env import EnvParams, EnvState, GridWorld  # noqa: E402
from gridjax.pool import run_trial, run_trials  # noqa: E402
from gridjax.trial import TrialResult  # noqa: E402
from gridjax.version import __version__  # noqa: E402

__all__ = ["EnvParams", "EnvState", "GridWorld", "TrialResult", "agents", "features", "maps",
           "metrics", "run_trial", "run_trials", "__version__"]

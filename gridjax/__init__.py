"""gridjax: tabular reinforcement learning on gridworlds as pure, jit-compiled JAX functions."""

from importlib.metadata import PackageNotFoundError, version

from gridjax import features, maps
from gridjax.env import EnvParams, EnvState, GridWorld

try:
    __version__ = version("gridjax")
except PackageNotFoundError:  # running from a checkout that was not installed
    __version__ = "0.0.0"

__all__ = ["EnvParams", "EnvState", "GridWorld", "features", "maps", "__version__"]

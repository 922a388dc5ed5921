"""The MM-DEGAT multi-UAV coverage simulator from Python.

The physics lives in the Rust crate `mmdegat` (exact, seeded, property-tested); this package
puts it behind the interfaces Python RL code expects:

- `UavCoverageEnv`: a `gymnasium.Env` (one environment, the team reward);
- `parallel_env(...)`: a PettingZoo `ParallelEnv`, one agent per UAV;
- `VectorEnv(num_envs, ...)`: a `gymnasium.vector.VectorEnv` stepped in Rust on a thread pool;
- `NumpyCoverageEnv` (in `mmdegat.numpy_env`): the same step written in plain NumPy, a readable
  reference of the physics and the speed baseline.

    >>> import mmdegat
    >>> env = mmdegat.UavCoverageEnv("k4n100")
    >>> obs, info = env.reset(seed=1)
    >>> obs["image"].shape
    (2, 64, 64)
"""

import gymnasium

from ._config import load_config, scenario_names
from .env import UavCoverageEnv
from .parallel import ParallelUavCoverageEnv, parallel_env
from .vector import VectorEnv

#: The Gymnasium id: `gymnasium.make("mmdegat/UavCoverage-v0", scenario="k4n150")`.
ENV_ID = "mmdegat/UavCoverage-v0"
if ENV_ID not in gymnasium.registry:
    gymnasium.register(ENV_ID, entry_point="mmdegat.env:UavCoverageEnv")

__all__ = [
    "ENV_ID",
    "UavCoverageEnv",
    "ParallelUavCoverageEnv",
    "parallel_env",
    "VectorEnv",
    "load_config",
    "scenario_names",
]

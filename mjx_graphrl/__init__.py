"""mjx_graphrl: graph-neural-network controllers for MJX creatures and robot swarms, in JAX.

Folders by job: `envs/` (simulators and the registry), `graphs/` (topologies, message passing),
`policies/` (networks), `algos/` (imitation, PPO), `benchmarks/` (throughput).
"""

from mjx_graphrl.errors import ConfigError

__version__ = "0.1.0"
__all__ = ["ConfigError", "__version__"]

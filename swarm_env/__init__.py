"""The simulator: forest layouts, the pymunk world and the PettingZoo ParallelEnv."""

from swarm_env.forests import Forest, forest_i, forest_ii, load, random_forest

__all__ = [
    "Forest",
    "forest_i",
    "forest_ii",
    "load",
    "random_forest",
]

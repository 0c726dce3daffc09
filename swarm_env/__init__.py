"""The simulator: forest layouts, the pymunk world, the tree index, the PettingZoo ParallelEnv."""

from swarm_env import forest_v0, forest_v1
from swarm_env.config import RewardWeights
from swarm_env.forest_env import ForestEnv
from swarm_env.forest_env_v1 import ForestEnvV1
from swarm_env.forests import (
    FORESTS,
    Forest,
    forest_i,
    forest_ii,
    load,
    make_forest,
    random_forest,
    scaled_forest,
)
from swarm_env.rendering import record_episode, write_gif
from swarm_env.sensing import TreeIndex

__all__ = [
    "FORESTS",
    "Forest",
    "ForestEnv",
    "ForestEnvV1",
    "RewardWeights",
    "TreeIndex",
    "forest_i",
    "forest_ii",
    "forest_v0",
    "forest_v1",
    "load",
    "make_forest",
    "random_forest",
    "record_episode",
    "scaled_forest",
    "write_gif",
]

"""The simulator: forest layouts, the pymunk world, the tree index, the PettingZoo ParallelEnvs.

Build an env by its registered id: ``swarm_env.make("forest_v1", n_agents=300)`` (the
ParallelEnv), ``swarm_env.make_aec(...)`` (the AEC form); ``swarm_env.registered_envs()``
lists the ids.
"""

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
from swarm_env.registry import EnvSpec, env_spec, make, make_aec, register, registered_envs
from swarm_env.rendering import record_episode, write_gif
from swarm_env.sensing import TreeIndex

__all__ = [
    "FORESTS",
    "EnvSpec",
    "Forest",
    "ForestEnv",
    "ForestEnvV1",
    "RewardWeights",
    "TreeIndex",
    "env_spec",
    "forest_i",
    "forest_ii",
    "forest_v0",
    "forest_v1",
    "load",
    "make",
    "make_aec",
    "make_forest",
    "random_forest",
    "record_episode",
    "register",
    "registered_envs",
    "scaled_forest",
    "write_gif",
]

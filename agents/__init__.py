"""Controllers that act in swarm_env.

The paper's potential-field controller, a random floor, and trained stable-baselines3
policies loaded from a file.
"""

from agents.loading import SB3Policy, load_policy
from agents.potential_field import (
    PlannedMixture,
    PotentialFieldConfig,
    PotentialFieldController,
    PotentialFieldPolicy,
)
from agents.random_policy import RandomPolicy

__all__ = [
    "PlannedMixture",
    "PotentialFieldConfig",
    "PotentialFieldController",
    "PotentialFieldPolicy",
    "RandomPolicy",
    "SB3Policy",
    "load_policy",
]

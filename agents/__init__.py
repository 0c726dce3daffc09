"""Controllers that act in swarm_env.

The paper's potential-field controller, a random floor, and trained policies loaded from a
file (the package's policy file, which holds no code; with ``trust_pickle=True`` a
stable-baselines3 zip or an RLlib checkpoint). One registry (:mod:`agents.policies`) resolves
every policy name: ``make_policy(name, env)``. All three follow one protocol
(:class:`agents.protocol.Policy`):
``actions = policy(observations)``, a dict of agent to observation in, a dict of agent to
action of shape (2,) out, for exactly the live agents given; each is built for one env
(``PotentialFieldPolicy(env)``, ``RandomPolicy(env, seed)``, ``load_policy(path, env)``;
``load_policy("pretrained", env)`` is the policy shipped in the package).
The module :mod:`agents.protocol` states what each reads from the env beyond observations.
Any of them can wear the safety shield (``Shielded(policy, env, ShieldConfig())``,
:mod:`agents.shielded`); :func:`set_torch_threads` sets torch's threads by one rule.
"""

from agents.attraction import attraction_gradient, kde_on_grid, kde_window
from agents.avoidance import avoidance_gradient, avoidance_potential, nearest_surface
from agents.benchmark import SUITE, BenchmarkSuite, run_suite
from agents.config import PotentialFieldConfig
from agents.controller import PotentialFieldController
from agents.evaluation import (
    ROW_KEYS,
    make_env,
    make_policy,
    resolve_forest,
    resolve_reference,
    run_episode,
    swarm_goal_distance,
)
from agents.flow import feedforward, mean_flow, responsibilities
from agents.loading import SB3Policy, load_policy
from agents.planned_density import planned_density_on_grid
from agents.policies import PolicySpec, policy_env_id, register_policy, registered_policies
from agents.policy_model import FilePolicy
from agents.potential_field_policy import PotentialFieldPolicy
from agents.protocol import Policy
from agents.random_policy import RandomPolicy
from agents.residual_env import PaperCommandObservation
from agents.residual_policy import ResidualActorCriticPolicy
from agents.rllib_policy import RLlibPolicy
from agents.safety import limit_step, safety_filter, saturate
from agents.shielded import Shielded, wear_shield
from agents.suite_summary import summarise
from agents.torch_threads import set_torch_threads
from swarm_env.shield import ShieldConfig

__all__ = [
    "ROW_KEYS",
    "SUITE",
    "BenchmarkSuite",
    "FilePolicy",
    "PaperCommandObservation",
    "Policy",
    "PolicySpec",
    "PotentialFieldConfig",
    "PotentialFieldController",
    "PotentialFieldPolicy",
    "RLlibPolicy",
    "RandomPolicy",
    "ResidualActorCriticPolicy",
    "SB3Policy",
    "ShieldConfig",
    "Shielded",
    "attraction_gradient",
    "avoidance_gradient",
    "avoidance_potential",
    "feedforward",
    "kde_on_grid",
    "kde_window",
    "limit_step",
    "load_policy",
    "make_env",
    "make_policy",
    "mean_flow",
    "nearest_surface",
    "planned_density_on_grid",
    "policy_env_id",
    "register_policy",
    "registered_policies",
    "resolve_forest",
    "resolve_reference",
    "responsibilities",
    "run_episode",
    "run_suite",
    "safety_filter",
    "saturate",
    "set_torch_threads",
    "summarise",
    "swarm_goal_distance",
    "wear_shield",
]

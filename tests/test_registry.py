"""The env registry: every registered id builds, unknown ids and arguments are one line."""

import pytest
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

import agents  # noqa: F401 - registers forest_residual_v1 before the ids are listed
import swarm_env
from swarm_env import forest_v0, forest_v1


def test_registered_ids_are_the_package_versions():
    assert {"forest_v0", "forest_v1", "forest_residual_v1"} <= set(swarm_env.registered_envs())
    assert list(swarm_env.registered_envs()) == sorted(swarm_env.registered_envs())


@pytest.mark.parametrize("env_id", swarm_env.registered_envs())
def test_every_registered_id_builds_resets_and_steps(env_id):
    env = swarm_env.make(env_id, n_agents=6, forest="forest-ii", max_steps=3)
    assert env.metadata["name"] == env_id
    observations, _ = env.reset(seed=0)
    assert set(observations) == set(env.possible_agents)
    env.step({a: env.action_space(a).sample() for a in env.agents})
    aec = swarm_env.make_aec(env_id, n_agents=6, forest="forest-ii")
    assert isinstance(aec, OrderEnforcingWrapper)


def test_make_is_the_versioned_modules_parallel_env():
    a = swarm_env.make("forest_v0", n_agents=5, forest="forest-ii")
    b = forest_v0.parallel_env(n_agents=5, forest="forest-ii")
    assert type(a) is type(b)
    assert a.reset(seed=3)[0]["agent_0"].tolist() == b.reset(seed=3)[0]["agent_0"].tolist()
    assert type(swarm_env.make("forest_v1", n_agents=5)) is type(forest_v1.parallel_env(n_agents=5))


def test_unknown_id_is_one_line_naming_the_registered_ones():
    with pytest.raises(ValueError) as info:
        swarm_env.make("forest_v9")
    message = str(info.value)
    assert "\n" not in message
    assert "'forest_v9'" in message and "forest_v0" in message and "forest_v1" in message


def test_unknown_argument_names_it_and_the_env():
    with pytest.raises(ValueError, match=r"\['n_agent'\] for env 'forest_v1'"):
        swarm_env.make("forest_v1", n_agent=5)


def test_ids_must_be_versioned_and_registered_once():
    with pytest.raises(ValueError, match="NAME_vN"):
        swarm_env.register("forest", object, "no version")
    with pytest.raises(ValueError, match="already registered"):
        swarm_env.register("forest_v0", object, "again")

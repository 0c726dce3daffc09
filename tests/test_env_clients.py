"""forest_v0 as clients nobody here wrote use it: copies, PettingZoo's tests, RLlib's render."""

import copy
import inspect
import pickle

import numpy as np
import pytest
from pettingzoo.test import max_cycles_test
from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from swarm_env import forest_v0
from swarm_env.config import EnvConfig
from swarm_env.forest_env import ForestEnv


def _actions(env, steps, seed=0):
    """Commands that drive the swarm into the trees and into each other."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(steps):
        A = rng.uniform(-1, 1, size=(env.n_agents, 2)).astype(np.float32)
        A[:, 0] = np.abs(A[:, 0])
        out.append(dict(zip(env.possible_agents, A, strict=True)))
    return out


def _run(env, actions):
    log = []
    for a in actions:
        obs, rew, _, _, infos = env.step(a)
        log.append(
            (
                np.stack([obs[k] for k in env.possible_agents]),
                np.array([rew[k] for k in env.possible_agents]),
                env.positions.copy(),
                [(i["tree_contacts"], i["agent_contacts"]) for i in infos.values()],
            )
        )
    return log


@pytest.mark.parametrize(
    "kwargs",
    [
        {"n_agents": 150, "forest": "forest-ii"},
        {"n_agents": 60, "forest": "forest-i", "reference": "snmm-di", "render_mode": "rgb_array"},
    ],
)
def test_pickled_and_deep_copied_envs_continue_bit_identically(kwargs):
    env = forest_v0.parallel_env(max_steps=200, **kwargs)
    env.reset(seed=4)
    actions = _actions(env, 80)
    _run(env, actions[:30])  # contacts cached in the physics by now
    if env.render_mode:
        env.render()  # a figure the copies must not carry
    pickled = pickle.loads(pickle.dumps(env))
    copied = copy.deepcopy(env)
    assert pickled._renderer is None and copied._renderer is None
    logs = [_run(e, actions[30:]) for e in (env, pickled, copied)]
    contacts = sum(c for _, c in logs[0][-1][3])
    assert contacts > 0  # the copies had contacts to get right
    for other in logs[1:]:
        for step, step_other in zip(logs[0], other, strict=True):
            for x, y in zip(step, step_other, strict=True):
                np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(pickled.np_random.random(3), env.np_random.random(3))
    if env.render_mode:
        assert pickled.render().shape == env.render().shape


def test_an_env_pickles_before_reset_and_resets_like_the_original():
    env = forest_v0.parallel_env(n_agents=20, forest="forest-ii")
    twin = pickle.loads(pickle.dumps(env))
    a, _ = env.reset(seed=3)
    b, _ = twin.reset(seed=3)
    for k in env.possible_agents:
        np.testing.assert_array_equal(a[k], b[k])


def test_pettingzoo_max_cycles_test_passes():
    max_cycles_test(forest_v0)


def test_max_cycles_is_an_alias_of_max_steps():
    assert forest_v0.parallel_env(max_cycles=7).config.max_steps == 7
    assert forest_v0.parallel_env(max_steps=7, max_cycles=7).config.max_steps == 7
    assert forest_v0.parallel_env().config.max_steps == EnvConfig().max_steps
    with pytest.raises(ValueError, match="max_steps=5, max_cycles=6"):
        forest_v0.parallel_env(max_steps=5, max_cycles=6)


def test_render_accepts_and_ignores_a_mode():
    env = forest_v0.parallel_env(n_agents=5, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render("rgb_array")
    assert frame.dtype == np.uint8 and frame.ndim == 3
    np.testing.assert_array_equal(env.render("human"), frame)  # the env's own mode wins
    env.close()


def test_raw_env_is_unwrapped_and_env_enforces_order():
    raw = forest_v0.raw_env(n_agents=3, max_steps=5)
    assert type(raw) is parallel_to_aec_wrapper
    assert not isinstance(raw, OrderEnforcingWrapper)
    assert isinstance(raw.unwrapped, ForestEnv)
    wrapped = forest_v0.env(n_agents=3, max_steps=5)
    assert isinstance(wrapped, OrderEnforcingWrapper)
    with pytest.raises(AttributeError):
        wrapped.agent_selection  # noqa: B018 - before reset: the wrapper refuses
    raw.reset(seed=0)
    assert raw.agent_selection == "agent_0"


def test_the_signature_lists_every_argument():
    parameters = inspect.signature(ForestEnv).parameters
    fields = [f for f in EnvConfig.__dataclass_fields__]
    assert list(parameters) == fields  # EnvConfig is the one list of the arguments
    assert all(p.kind is inspect.Parameter.KEYWORD_ONLY for p in parameters.values())
    assert parameters["n_agents"].default == 300
    assert parameters["forest"].default == "forest-i"
    assert parameters["agent_radius"].default == EnvConfig().agent_radius
    with pytest.raises(ValueError, match=r"unknown argument\(s\) \['n_agent'\]"):
        ForestEnv(n_agent=3)
    with pytest.raises(ValueError, match=r"unknown argument\(s\) \['n_agent'\]"):
        forest_v0.parallel_env(n_agent=3)


def test_an_unhashable_reference_is_named():
    with pytest.raises(ValueError, match="reference must be one of") as info:
        forest_v0.parallel_env(reference={})
    assert "unhashable" not in str(info.value)

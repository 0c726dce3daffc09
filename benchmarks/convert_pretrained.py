"""Convert the shipped stable-baselines3 zip into a policy file and check it acts the same.

Usage (the old zip is in git history, before the policy file replaced it)::

    git show 449b75a:agents/pretrained/forest_v1_ppo.zip > /tmp/forest_v1_ppo_sb3.zip
    python benchmarks/convert_pretrained.py /tmp/forest_v1_ppo_sb3.zip \
        agents/pretrained/forest_v1_ppo.zip [--steps 300] [--n-agents 300]

It converts OLD into NEW (``snmm_swarm.convert_policy.convert_policy`` with the training
command of README's "The shipped policy"), then runs the held-out suite's first layout
(``agents.benchmark.SUITE.layouts[0]``, episode seed ``EPISODE_SEEDS[0]``) for ``--steps``
control periods, driving the env with OLD's actions (``PPO.load`` and ``predict``) and
asking NEW (``agents.load_policy``, no unpickling) for its actions on the same observations
at every step; it prints how many actions were compared and how many differ in any bit.
"""

import argparse
import hashlib

import numpy as np

from agents.benchmark import EPISODE_SEEDS, SUITE, SUITE_REFERENCE
from agents.loading import SB3Policy, load_policy
from snmm_swarm.checkpoints import training_manifest
from snmm_swarm.convert_policy import convert_policy
from snmm_swarm.train import EnvSettings, PPOSettings

#: README's command for the shipped policy.
COMMAND = (
    "snmm-swarm train --n-agents 100 --n-envs 4 --max-steps 400 --n-steps 128 "
    "--batch-size 12800 --n-epochs 4 --learning-rate 3e-4 --gamma 0.99 --gae-lambda 0.95 "
    "--ent-coef 0.0 --net-arch 64,64 --timesteps 24012800 --checkpoint-every 20 --seed 0 "
    "--out results/train/ppo_v1_s0.zip"
).split()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old")
    parser.add_argument("new")
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--n-agents", type=int, default=300)
    args = parser.parse_args()

    from stable_baselines3 import PPO

    import swarm_env

    settings = EnvSettings(n_agents=100, n_envs=4, max_steps=400)
    config = training_manifest(settings, PPOSettings(batch_size=12800), timesteps=0, seed=0)
    convert_policy(
        args.old,
        args.new,
        trust_pickle=True,
        env_id="forest_v1",
        env_config=config["env_config"],
        command=COMMAND,
    )
    env = swarm_env.make(
        "forest_v1",
        n_agents=args.n_agents,
        forest=SUITE.layouts[0].build(),
        reference=SUITE_REFERENCE,
    )
    old = SB3Policy(PPO.load(args.old, device="cpu"))
    new = load_policy(args.new, env)
    observations, _ = env.reset(seed=EPISODE_SEEDS[0])
    compared = differ = steps = 0
    digest = hashlib.sha256()
    while env.agents and steps < args.steps:
        a_old, a_new = old(observations), new(observations)
        for agent, action in a_old.items():
            compared += 1
            differ += not np.array_equal(action.view(np.uint32), a_new[agent].view(np.uint32))
            digest.update(action.tobytes())
        observations, *_ = env.step(a_old)
        steps += 1
    env.close()
    print(
        f"{steps} steps, {compared} actions compared, {differ} differ in any bit; "
        f"sha256 of the old actions {digest.hexdigest()[:16]}"
    )


if __name__ == "__main__":
    main()

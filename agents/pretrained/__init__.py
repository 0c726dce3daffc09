"""Policies shipped with the package, read by ``agents.load_policy("pretrained", env)``.

Both are policy files (:mod:`agents.policy_file`: a JSON manifest and safetensors weights,
loaded with no unpickling); pyproject's package-data ships every ``*.zip`` here.

- ``forest_residual_v1_ppo.zip`` (:data:`agents.loading.PRETRAINED_FILE`, ``--policy
  pretrained``): residual PPO on the paper's controller for ``forest_residual_v1``, trained
  wearing the safety shield for 768,000 agent-steps (seed 0; docs/training.md has the
  command and how its budget was chosen).
- ``forest_v1_ppo.zip`` (``--policy pretrained-ppo``): the plain PPO policy shipped before,
  for ``swarm_env.forest_v1``, converted from the stable-baselines3 zip of commit 449b75a
  (``benchmarks/convert_pretrained.py``: the same weights, the same actions bit for bit).

README's leaderboard gives their results.
"""

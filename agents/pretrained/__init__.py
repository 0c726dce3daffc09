"""Policies shipped with the package, read by ``agents.load_policy("pretrained", env)``.

``forest_v1_ppo.zip`` (:data:`agents.loading.PRETRAINED_FILE`), when present, is a policy
file (:mod:`agents.policy_file`: a JSON manifest and safetensors weights, loaded with no
unpickling) of a stable-baselines3 PPO policy for ``swarm_env.forest_v1``; pyproject's
package-data ships every ``*.zip`` here. It was converted from the stable-baselines3 zip of
commit 449b75a (``benchmarks/convert_pretrained.py``: the same weights, the same actions bit
for bit). README's leaderboard gives its training command and results.
"""

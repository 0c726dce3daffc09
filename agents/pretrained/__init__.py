"""Policies shipped with the package, read by ``agents.load_policy("pretrained", env)``.

``forest_v1_ppo.zip`` (:data:`agents.loading.PRETRAINED_FILE`), when present, is a
stable-baselines3 PPO policy for ``swarm_env.forest_v1``; pyproject's package-data ships every
``*.zip`` here. README's leaderboard gives its training command and results.
"""

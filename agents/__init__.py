"""Controllers that act in swarm_env."""

__all__: list[str] = []

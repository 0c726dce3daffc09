"""The simulator: forest layouts, the pymunk world and the PettingZoo ParallelEnv."""

__all__: list[str] = []

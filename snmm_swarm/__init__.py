"""The ``snmm-swarm`` command: the paper's experiments, planning, evaluation and training.

The top layer of the project: it imports ``agents``, ``swarm_env`` and ``planners``, and
nothing in those packages imports it. :func:`snmm_swarm.cli.main` is the console script
``snmm-swarm`` (also ``python -m snmm_swarm``); each subcommand is a thin layer over a
``command(**options)`` function in its own module (``plan``, ``evaluate``, ``train``,
``experiment_a``, ``table_i``, ``ablation``, ``demo``), which calls the library.
"""

__all__: list[str] = []

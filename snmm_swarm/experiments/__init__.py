"""The paper's experiments and the studies around them, one module a subcommand.

``experiment_a`` (Experiment A: NLL against N_C), ``table_i`` (Experiment B, Table I end
to end), ``ablation`` (the controller's terms), ``paper_controller_sweep`` and
``repulsion_sweep`` (parameter grids over :mod:`~snmm_swarm.experiments.sweeps`), ``vlsr``
(10,000 agents across a scaled forest) and ``demo`` (what ``make demo`` runs). Each module
owns its subcommand's arguments (``add_arguments(parser)``, ``run(args)``) beside the
library function that does the work.
"""

__all__: list[str] = []

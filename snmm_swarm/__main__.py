"""``python -m snmm_swarm``: the ``snmm-swarm`` command."""

from snmm_swarm.cli import main

raise SystemExit(main())

"""Experiment A of the paper.

The same as ``snmm-swarm experiment-a ARGS``; ``--help`` lists the options.
"""

import sys

from snmm_swarm.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["experiment-a", *sys.argv[1:]]))

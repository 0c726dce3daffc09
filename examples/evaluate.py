"""Evaluate a controller on forest_v0.

The same as ``snmm-swarm evaluate ARGS``; ``--help`` lists the options.
"""

import sys

from snmm_swarm.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["evaluate", *sys.argv[1:]]))

"""Evaluate a controller in the env its policy records (else forest_v0; --env to choose).

The same as ``snmm-swarm evaluate ARGS``; ``--help`` lists the options.
"""

import sys

from snmm_swarm.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["evaluate", *sys.argv[1:]]))

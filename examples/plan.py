"""Plan a swarm's distribution through a forest.

The same as ``snmm-swarm plan ARGS``; ``--help`` lists the options.
"""

import sys

from snmm_swarm.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["plan", *sys.argv[1:]]))

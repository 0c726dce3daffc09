"""What make demo runs.

The same as ``snmm-swarm demo ARGS``; ``--help`` lists the options.
"""

import sys

from snmm_swarm.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["demo", *sys.argv[1:]]))

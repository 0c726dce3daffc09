"""The controller ablation.

The same as ``snmm-swarm ablation ARGS``; ``--help`` lists the options.
"""

import sys

from snmm_swarm.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["ablation", *sys.argv[1:]]))

"""Train a shared PPO policy on forest_v0.

The same as ``snmm-swarm train ARGS``; ``--help`` lists the options.
"""

import sys

from snmm_swarm.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["train", *sys.argv[1:]]))

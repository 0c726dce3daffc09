"""Train a shared PPO policy on a registered env (forest_v1 unless --env names another).

The same as ``snmm-swarm train ARGS``; ``--help`` lists the options.
"""

import sys

from snmm_swarm.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["train", *sys.argv[1:]]))

"""Table I of the paper end to end.

The same as ``snmm-swarm table-i ARGS``; ``--help`` lists the options.
"""

import sys

from snmm_swarm.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["table-i", *sys.argv[1:]]))

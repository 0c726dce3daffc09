"""Run every benchmark in this folder, one after another, and print their tables.

Usage: ``python benchmarks/run_all.py`` (``make bench``). Each ``bench_*.py`` measures a
figure against a reference in the same run and prints a small table; BENCHMARKS.md
records those tables with the command that made them.
"""

import subprocess
import sys
from pathlib import Path


def main() -> int:
    here = Path(__file__).resolve().parent
    failed = []
    for script in sorted(here.glob("bench_*.py")):
        print(f"\n=== {script.name} ===", flush=True)
        if subprocess.run([sys.executable, str(script)], check=False).returncode != 0:
            failed.append(script.name)
    if failed:
        print(f"\nfailed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())

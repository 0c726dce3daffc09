"""How much the results move with the machine's BLAS kernel: Table I, Experiment A, goldens.

OpenBLAS picks a kernel for the processor it runs on, and every kernel sums and rounds its
own way. This script runs the project's iterative results once per kernel the installed
OpenBLAS offers and runs here, each in a subprocess with ``OPENBLAS_CORETYPE`` set for that
subprocess alone (tests and CI never set it), and reports every column's min, max and
spread across kernels:

- ``golden``: the default SNMM-APF and GMM-APF plans on the tests' small three-tree layout
  (``tests/small_forest.py``): step count, final distance, the means at fixed steps;
- ``table_i``: Table I as ``make demo`` runs it (``snmm_swarm.table_i.run`` for every cell,
  seed 0, 300 agents, the learned start), every column;
- ``experiment_a``: Experiment A at its defaults (``snmm_swarm.experiment_a.run``, seed 0,
  N_C = 1..5, with Algorithm 1): every NLL, the BIC choices.

Besides the kernels, ``--libm KERNEL`` adds a run under KERNEL with glibc's math functions
forced to their variants without fused multiply-adds (``GLIBC_TUNABLES``), which is what a processor
without FMA (Sandy Bridge, Ivy Bridge) computes ``exp`` and ``log`` with: a second source
of last-bit differences between machines that no BLAS setting removes.

Usage::

    python benchmarks/bench_kernels.py [--cases golden,table_i,experiment_a] [--libm KERNEL]
        [--kernels Haswell,Sandybridge,...] [--jobs N] [--json PATH] [--log PATH]
    python benchmarks/bench_kernels.py --report PATH   # the tables of a saved --json

Timing columns (``planning_seconds``, ``fit_seconds``) are reported but are wall-clock
times under whatever load the machine has; they are not part of the spread's verdict.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]

#: The kernels to try: the names OpenBLAS's DYNAMIC_ARCH build accepts for x86-64. Names
#: the build does not carry map onto one it does (Zen -> Haswell, Core2 -> Prescott, ...);
#: the worker reports the kernel really loaded, and duplicates are dropped. (The Prescott
#: kernel reports itself as "Katmai": the build aliases the older name onto it.)
CANDIDATE_KERNELS = (
    "Prescott",
    "Core2",
    "Nehalem",
    "Barcelona",
    "Sandybridge",
    "Bulldozer",
    "Haswell",
    "Zen",
    "SkylakeX",
    "Cooperlake",
    "SapphireRapids",
)

#: glibc's tunable that hides FMA and AVX2 from its ifunc selection (exp, log, pow, ...).
NO_FMA_LIBM = "glibc.cpu.hwcaps=-AVX2_Usable,-FMA_Usable,-AVX2,-FMA"

CASES = ("golden", "table_i", "experiment_a")

#: Steps of the golden plans at which the means are recorded.
GOLDEN_STEPS = (500, 1000, 2000)


# -- the worker: one case under the kernel its environment forces ------------------------


def _kernel_loaded() -> str:
    import numpy  # noqa: F401  (loads OpenBLAS)
    from threadpoolctl import threadpool_info

    names = sorted(
        {i.get("architecture") or "?" for i in threadpool_info() if i["user_api"] == "blas"}
    )
    return "/".join(names)


def _golden() -> dict[str, Any]:
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "small_forest", ROOT / "tests" / "small_forest.py"
    )
    small_forest = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(small_forest)
    GOAL, START = small_forest.GOAL, small_forest.START

    from planners import plan_gmm_apf, plan_snmm_apf

    out: dict[str, Any] = {}
    for name, plan in (("snmm-apf", plan_snmm_apf), ("gmm-apf", plan_gmm_apf)):
        p = plan(START, GOAL, verbose=False)
        out[f"{name}.n_steps"] = int(p.n_steps)
        out[f"{name}.final_distance"] = float(p.final_distance)
        for k in GOLDEN_STEPS:
            for i, value in enumerate(p.means[k].ravel()):
                out[f"{name}.means[{k}][{i}]"] = float(value)
        out[f"{name}.planning_seconds"] = float(p.planning_seconds)
    return out


def _table_i() -> dict[str, Any]:
    from snmm_swarm import table_i

    out: dict[str, Any] = {}
    for forest, planner in table_i.cells():
        row = table_i.run(forest, planner, seed=0, figures=None, verbose=False)
        for key in (
            "steps",
            "length_mean",
            "length_std",
            "plan_converged",
            "swarm_success",
            "success",
            "episode_steps",
            "max_tree_penetration",
            "final_distance",
            "tree_contacts",
            "agent_contacts",
            "planning_seconds",
        ):
            value = row[key]
            out[f"{forest}/{planner}.{key}"] = value if isinstance(value, bool) else float(value)
    return out


def _experiment_a() -> dict[str, Any]:
    from snmm_swarm import experiment_a

    result = experiment_a.run(seed=0, max_components=5, algorithm_1=True, verbose=False)
    out: dict[str, Any] = {"truth_nll": float(result["truth_nll"])}
    for model, values in result["nll"].items():
        for k, value in zip(result["n_components"], values, strict=True):
            out[f"nll.{model}[N_C={k}]"] = float(value)
    for model, k in result["bic_choice"].items():
        out[f"bic_choice.{model}"] = float(k)
    for model, values in result["fit_seconds"].items():
        out[f"fit_seconds.{model}"] = float(sum(values))
    return out


def worker(case: str) -> None:
    """Run ``case`` and print its columns as one JSON line (the parent reads the last line)."""
    t0 = time.perf_counter()
    columns = {"golden": _golden, "table_i": _table_i, "experiment_a": _experiment_a}[case]()
    doc = {"kernel": _kernel_loaded(), "seconds": time.perf_counter() - t0, "columns": columns}
    print(json.dumps(doc))


# -- the parent: one subprocess per kernel and case ----------------------------------------


def _child_env(kernel: str, libm: bool) -> dict[str, str]:
    env = dict(os.environ)
    env["OPENBLAS_CORETYPE"] = kernel
    # One BLAS thread per run, so that --jobs runs share the cores (the planners' results do
    # not depend on the thread count: tests/test_apf.py checks it).
    env["OPENBLAS_NUM_THREADS"] = "1"
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    if libm:
        env["GLIBC_TUNABLES"] = NO_FMA_LIBM
    else:
        env.pop("GLIBC_TUNABLES", None)
    return env


def probe(kernel: str) -> tuple[str | None, str]:
    """The kernel OpenBLAS loads for ``OPENBLAS_CORETYPE=kernel``, or None and why not."""
    code = (
        "import numpy as np; a = np.ones((64, 64)); a @ a; "
        "from threadpoolctl import threadpool_info; "
        "print('/'.join(sorted({i['architecture'] for i in threadpool_info() "
        "if i['user_api'] == 'blas'})))"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code],
        env=_child_env(kernel, False),
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode != 0:
        signal = -proc.returncode if proc.returncode < 0 else None
        why = f"exit {proc.returncode}" + (" (illegal instruction)" if signal == 4 else "")
        return None, why
    return proc.stdout.strip().splitlines()[-1], ""


def run_case(kernel: str, libm: bool, case: str) -> dict[str, Any]:
    """One case under one kernel, in its own process."""
    proc = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), "--worker", case],
        env=_child_env(kernel, libm),
        capture_output=True,
        text=True,
        check=False,
        cwd=ROOT,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"{case} under {kernel} failed:\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _is_timing(column: str) -> bool:
    return "seconds" in column


def spread(results: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """Per column: min, max, spread (max - min), relative spread, and whether all agree."""
    configs = list(results)
    columns = list(next(iter(results.values())))
    rows = []
    for column in columns:
        values = [results[c][column] for c in configs]
        numeric = [float(v) for v in values]
        lo, hi = min(numeric), max(numeric)
        scale = max(abs(lo), abs(hi))
        rows.append(
            {
                "column": column,
                "values": dict(zip(configs, values, strict=True)),
                "min": lo,
                "max": hi,
                "spread": hi - lo,
                "relative_spread": (hi - lo) / scale if scale > 0 else 0.0,
                "identical": len({repr(v) for v in values}) == 1,
                "timing": _is_timing(column),
            }
        )
    return rows


def format_table(case: str, rows: list[dict[str, Any]]) -> str:
    """A markdown table: one row per column, one column per kernel, then min/max/spread."""
    configs = list(rows[0]["values"])
    head = ["column", *configs, "spread", "rel. spread", "identical"]
    lines = [f"### {case}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [_fmt(r["values"][c]) for c in configs]
        same = "timing" if r["timing"] else ("yes" if r["identical"] else "**no**")
        lines.append(
            f"| {r['column']} | " + " | ".join(cells) + f" | {r['spread']:.3g} | "
            f"{r['relative_spread']:.2g} | {same} |"
        )
    return "\n".join(lines)


def _fmt(value: Any) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if float(value).is_integer() and abs(value) < 1e9:
        return str(int(value))
    return f"{value:.10g}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worker", choices=CASES, help=argparse.SUPPRESS)
    parser.add_argument("--cases", default=",".join(CASES))
    parser.add_argument("--kernels", default=",".join(CANDIDATE_KERNELS))
    parser.add_argument(
        "--libm",
        metavar="KERNEL",
        help="also run under KERNEL with libm's variants without FMA (a processor without "
        "FMA: --libm Sandybridge)",
    )
    parser.add_argument("--jobs", type=int, default=1, help="runs at once (default 1)")
    parser.add_argument("--json", type=Path, help="write the results as JSON here")
    parser.add_argument("--log", type=Path, help="append progress lines here too")
    parser.add_argument(
        "--report", type=Path, metavar="JSON", help="print the tables of a saved --json and exit"
    )
    args = parser.parse_args(argv)
    if args.worker:
        worker(args.worker)
        return 0
    if args.report is not None:
        saved = json.loads(args.report.read_text())
        for case, results in saved["results"].items():
            if results:
                print(format_table(case, spread(results)) + "\n")
        return 0
    cases = [c for c in args.cases.split(",") if c]
    for c in cases:
        if c not in CASES:
            parser.error(f"--cases: unknown case {c!r}; known: {', '.join(CASES)}")
    log_file = args.log.open("a") if args.log else None

    def say(line: str) -> None:
        print(line, flush=True)
        if log_file is not None:
            log_file.write(line + "\n")
            log_file.flush()

    say(f"bench_kernels {time.strftime('%Y-%m-%d %H:%M:%S')} load {os.getloadavg()}")
    configs: dict[str, tuple[str, bool]] = {}
    skipped: dict[str, str] = {}
    for name in args.kernels.split(","):
        loaded, why = probe(name)
        if loaded is None:
            skipped[name] = why
            say(f"  {name}: does not run here ({why})")
        elif loaded not in configs:
            configs[loaded] = (name, False)
            say(f"  {name}: loads {loaded}")
        else:
            say(f"  {name}: loads {loaded} (already listed)")
    if args.libm:
        loaded, why = probe(args.libm)
        if loaded is None:
            parser.error(f"--libm: kernel {args.libm} does not run here ({why})")
        configs[f"{loaded}+libm-no-FMA"] = (args.libm, True)
    results: dict[str, dict[str, dict[str, Any]]] = {c: {} for c in cases}
    seconds: dict[str, dict[str, float]] = {c: {} for c in cases}
    lock = threading.Lock()

    def one(case: str, label: str) -> None:
        name, libm = configs[label]
        t0 = time.perf_counter()
        try:
            doc = run_case(name, libm, case)
        except RuntimeError as exc:  # reported, and the other runs go on
            say(f"  {case} under {label}: FAILED\n{exc}")
            return
        with lock:
            results[case][label] = doc["columns"]
            seconds[case][label] = doc["seconds"]
            load = os.getloadavg()[0]
            say(f"  {case} under {label}: {time.perf_counter() - t0:.0f} s, load {load:.1f}")
            if args.json is not None:
                _write(args.json, configs, skipped, seconds, results)

    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        for future in [pool.submit(one, case, label) for case in cases for label in configs]:
            future.result()
    for case in cases:  # in the order of the configs, whatever order the runs ended in
        results[case] = {c: results[case][c] for c in configs if c in results[case]}
    for case in cases:
        if results[case]:
            say("\n" + format_table(case, spread(results[case])))
    if log_file is not None:
        log_file.close()
    return 0


def _write(path: Path, configs, skipped, seconds, results) -> None:
    """The JSON document so far (rewritten after every run, atomically)."""
    from snmm_swarm.output import write_json  # the package is installed (make test, make demo)

    doc = {
        "configs": {
            label: {"OPENBLAS_CORETYPE": n, "libm_no_fma": m} for label, (n, m) in configs.items()
        },
        "not_runnable": skipped,
        "seconds": seconds,
        "results": results,
        "spread": {case: spread(r) for case, r in results.items() if r},
    }
    write_json(path, doc, indent=1)


if __name__ == "__main__":
    sys.exit(main())

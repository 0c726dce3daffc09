"""benchmarks/bench_kernels.py: the spread of each column across kernels, and its table."""

import importlib.util
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_kernels.py"
spec = importlib.util.spec_from_file_location("bench_kernels", SCRIPT)
bench = importlib.util.module_from_spec(spec)
spec.loader.exec_module(bench)


def test_spread_per_column():
    results = {
        "Haswell": {"steps": 1405.0, "ok": True, "planning_seconds": 16.0},
        "Sandybridge": {"steps": 1409.0, "ok": True, "planning_seconds": 19.0},
    }
    rows = {r["column"]: r for r in bench.spread(results)}
    assert rows["steps"]["spread"] == 4.0 and not rows["steps"]["identical"]
    assert rows["steps"]["relative_spread"] == 4.0 / 1409.0
    assert rows["ok"]["identical"] and rows["ok"]["spread"] == 0.0
    assert rows["planning_seconds"]["timing"]
    table = bench.format_table("table_i", list(rows.values()))
    assert "| steps | 1405 | 1409 | 4 |" in table and "**no**" in table and "timing" in table

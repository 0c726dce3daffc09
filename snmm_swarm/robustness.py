"""``snmm-swarm benchmark --suite forest-robustness-v1``: the robustness suite's ranking.

Runs :data:`agents.robustness.ROBUSTNESS_SUITE` (held-out layouts x each disturbance at two
strengths x the episode seeds) with the controllers of :data:`agents.robustness.CONTROLLERS`
(the paper's controller and a learned policy, each open loop and re-planning every 20
control periods), prints one line per (disturbance, strength, controller) and, with
``--json``, writes the suite, the summary and every row. The learned rows use
``--policy`` when it names a policy file (or ``pretrained``); with the default
``--policy baseline`` they use the shipped ``pretrained`` policy.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from agents.robustness import (
    CONTROLLERS,
    ROBUSTNESS_METRICS,
    ROBUSTNESS_SUITE,
    run_robustness,
    summarise_robustness,
)
from snmm_swarm.output import write_json
from swarm_env.shield import ShieldConfig

__all__ = ["command", "controllers_for", "format_ranking"]


def format_ranking(summary: list[dict[str, Any]]) -> str:
    """A fixed-width table of :func:`agents.robustness.summarise_robustness`'s output."""
    names = list(ROBUSTNESS_METRICS)
    head = f"{'disturbance':<14} {'strength':>8} {'controller':<20} " + " ".join(
        f"{n:>15}" for n in names
    )
    lines = [head, "-" * len(head)]
    for s in summary:
        values = " ".join(f"{s[n]:>15.3f}" for n in names)
        lines.append(f"{s['disturbance']:<14} {s['strength']:>8.2f} {s['controller']:<20} {values}")
    return "\n".join(lines)


def controllers_for(policy: str, learned: bool = True) -> tuple[str, tuple]:
    """The learned policy ranked and the controllers run: (label, policy, replan_every) each.

    The learned rows use ``policy`` when it names a policy file (or ``pretrained``), the
    shipped ``pretrained`` policy for ``baseline`` and ``random``; ``learned=False`` keeps
    the paper's controller's rows only.
    """
    learned_policy = "pretrained" if policy in ("baseline", "random") else policy
    controllers = tuple(
        (label, learned_policy if name == "pretrained" else name, k)
        for label, name, k in CONTROLLERS
        if learned or name != "pretrained"
    )
    return learned_policy, controllers


def command(
    *,
    policy: str = "baseline",
    n_agents: int = 300,
    json_path: Path | None = None,
    workers: int = 2,
    quiet: bool = False,
    shield: bool = False,
    learned: bool = True,
    torch_threads: int | None = None,
) -> dict[str, Any]:
    """Run the robustness suite, print the ranking, write the JSON; the document.

    ``shield``: every controller wears the safety shield. ``learned=False`` runs the
    paper's controller's rows only (open and closed loop).
    """
    learned_policy, controllers = controllers_for(policy, learned)
    t0 = time.perf_counter()
    rows = run_robustness(
        ROBUSTNESS_SUITE,
        controllers,
        n_agents=n_agents,
        workers=workers,
        progress=not quiet,
        shield=ShieldConfig() if shield else None,
        torch_threads=torch_threads,
    )
    summary = summarise_robustness(rows)
    print(f"{ROBUSTNESS_SUITE.name} ({n_agents} agents), learned policy {learned_policy}")
    print(format_ranking(summary))
    if not quiet:
        print(f"({time.perf_counter() - t0:.1f} s with {workers} worker(s))")
    document = {
        "suite": ROBUSTNESS_SUITE.name,
        "n_agents": n_agents,
        "controllers": [list(c) for c in controllers],
        "shield": shield,
        "episode_seeds": list(ROBUSTNESS_SUITE.episode_seeds),
        "summary": summary,
        "rows": rows,
    }
    if json_path is not None:
        write_json(json_path, document, indent=1)
    return document

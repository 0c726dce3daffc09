"""The held-out benchmark suite: fixed layouts, fixed episode seeds, one summary.

:data:`SUITE` (``forest-suite-v1``) is what ``snmm-swarm benchmark`` runs: Forest-I,
Forest-II and the 22 random forests of :data:`HELD_OUT_LAYOUTS`, an explicit table of
(tree count, radius, layout seed) with every seed in
:data:`swarm_env.layouts.HELD_OUT_SEEDS`, which the training sampler
(:func:`swarm_env.layouts.sample_training_forest`) never draws, so a policy trained on
random forests is judged only on layouts it cannot have seen. The tree counts (10 to 60) and
radii (0.3 to 1 m) lie inside the default :class:`~swarm_env.layouts.RandomForestSpec`.
Every layout is run for the episode seeds :data:`EPISODE_SEEDS` (10**9 and 10**9 + 1: the env's
``reset(seed=...)`` draws the start positions, and the random policy uses the same seed).
Changing a layout, a seed or the environment's settings makes a new suite: give it a new
name.

The environment is :data:`SUITE_ENV` (``swarm_env.forest_v1``, the egocentric env a learned
controller is trained in; the paper's controller acts in it as in forest_v0) with
``reference="snmm-di"``, ``n_agents`` agents and the env's default ``max_steps``; every row
names the suite and the env.

:func:`run_suite` runs every (layout, seed) episode, each in a fresh env, in parallel
worker processes; the rows come back sorted by layout then seed and are the same for any
number of workers. :func:`summarise` (:mod:`agents.suite_summary`) reduces them to one
number a metric and its spread over layouts.
"""

from __future__ import annotations

import math
import multiprocessing
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any

from agents.suite_summary import METRICS, summarise
from planners.validation import check_bool, check_int
from swarm_env.forests import FORESTS, Forest
from swarm_env.layouts import HELD_OUT_SEEDS, TRAINING_SEEDS, held_out_forest, training_forest
from swarm_env.shield import ShieldConfig

__all__ = [
    "EPISODE_SEEDS",
    "HELD_OUT_LAYOUTS",
    "METRICS",
    "SUITE",
    "SUITES",
    "SUITE_ENV",
    "SUITE_ENVS",
    "SUITE_REFERENCE",
    "VALIDATION_LAYOUTS",
    "VALIDATION_SUITE",
    "BenchmarkSuite",
    "SuiteLayout",
    "check_policy",
    "run_suite",
    "start_worker",
    "suite_env",
    "summarise",
    "worker_policy",
    "worker_pool",
]

#: The suite's random layouts: (tree count, radius m, layout seed in HELD_OUT_SEEDS).
HELD_OUT_LAYOUTS: tuple[tuple[int, float, int], ...] = (
    (10, 0.30, 1_000_000_000),
    (10, 0.60, 1_000_000_001),
    (10, 1.00, 1_000_000_002),
    (12, 0.80, 1_000_000_003),
    (14, 0.70, 1_000_000_004),
    (15, 0.50, 1_000_000_005),
    (18, 0.90, 1_000_000_006),
    (20, 0.35, 1_000_000_007),
    (20, 0.60, 1_000_000_008),
    (24, 0.45, 1_000_000_009),
    (25, 0.75, 1_000_000_010),
    (30, 0.30, 1_000_000_011),
    (30, 0.50, 1_000_000_012),
    (35, 0.40, 1_000_000_013),
    (36, 0.65, 1_000_000_014),
    (40, 0.55, 1_000_000_015),
    (45, 0.35, 1_000_000_016),
    (50, 0.40, 1_000_000_017),
    (50, 0.50, 1_000_000_018),
    (55, 0.30, 1_000_000_019),
    (60, 0.30, 1_000_000_020),
    (60, 0.45, 1_000_000_021),
)
#: The validation suite's layouts: (tree count, radius m, layout seed in TRAINING_SEEDS),
#: the first 12 draws of ``sample_training_forest(RandomForestSpec(), default_rng(2026))``.
VALIDATION_LAYOUTS: tuple[tuple[int, float, int], ...] = (
    (53, 0.42, 26_417_538),
    (42, 0.55, 79_828_050),
    (25, 0.41, 966_962_200),
    (16, 0.66, 644_543_242),
    (33, 0.54, 157_239_618),
    (24, 0.40, 226_333_056),
    (31, 0.49, 663_180_620),
    (52, 0.30, 465_818_301),
    (18, 0.43, 477_551_855),
    (40, 0.53, 435_313_155),
    (43, 0.51, 935_244_700),
    (27, 0.62, 946_819_790),
)
#: Episode seeds run on every layout (``reset(seed=...)``: the start positions). They come
#: from HELD_OUT_SEEDS like the layouts, and training refuses them (``snmm-swarm train``
#: seeds its env copies from TRAINING_SEEDS only), so no training run resets with them.
EPISODE_SEEDS = (HELD_OUT_SEEDS[0], HELD_OUT_SEEDS[0] + 1)
#: The reference planner of every episode.
SUITE_REFERENCE = "snmm-di"
#: The env module (in ``swarm_env``) every episode runs in.
SUITE_ENV = "forest_v1"
#: The envs a suite episode may run in: forest_v1 and its observation variants (a policy file
#: trained on one of them runs in it; the world, the layouts and the metrics are the same).
SUITE_ENVS = ("forest_v1", "forest_residual_v1")


@dataclass(frozen=True)
class SuiteLayout:
    """One layout of a suite: a named forest, or a held-out random one.

    Parameters
    ----------
    name : str
        A key of :data:`swarm_env.FORESTS`, or the layout's
        :func:`~swarm_env.layouts.layout_name`.
    n_trees, radius, seed : int, float, int, optional
        A random layout's parameters (None for a named forest).
    held_out : bool
        Whether ``seed`` is a held-out seed (:func:`~swarm_env.layouts.held_out_forest`) or
        a training one (:func:`~swarm_env.layouts.training_forest`, validation suites only).
    """

    name: str
    n_trees: int | None = None
    radius: float | None = None
    seed: int | None = None
    held_out: bool = True

    def build(self) -> Forest:
        """The layout's :class:`~swarm_env.Forest` (raises ValueError if it cannot be built)."""
        if self.seed is None:
            return FORESTS[self.name]()
        if self.held_out:
            return held_out_forest(self.n_trees, self.radius, self.seed)
        return training_forest(self.n_trees, self.radius, self.seed)


@dataclass(frozen=True)
class BenchmarkSuite:
    """A named, fixed set of layouts and the episode seeds run on each.

    Parameters
    ----------
    name : str
        The suite's version, recorded in every result file.
    layouts : tuple of SuiteLayout
    episode_seeds : tuple of int
    """

    name: str
    layouts: tuple[SuiteLayout, ...]
    episode_seeds: tuple[int, ...] = EPISODE_SEEDS

    def episodes(self) -> list[tuple[int, int]]:
        """Every (layout index, episode seed), in the order rows are returned."""
        return [(i, s) for i in range(len(self.layouts)) for s in self.episode_seeds]


def _held_out(n_trees: int, radius: float, seed: int) -> SuiteLayout:
    from swarm_env.layouts import layout_name

    if seed not in HELD_OUT_SEEDS:  # the table above is checked when the module loads
        raise ValueError(f"suite layout seed {seed} is not in HELD_OUT_SEEDS")
    return SuiteLayout(layout_name(n_trees, radius, seed), n_trees, radius, seed)


#: The held-out benchmark suite, version 1.
SUITE = BenchmarkSuite(
    name="forest-suite-v1",
    layouts=(
        SuiteLayout("forest-i"),
        SuiteLayout("forest-ii"),
        *(_held_out(n, r, s) for n, r, s in HELD_OUT_LAYOUTS),
    ),
)


def _training(n_trees: int, radius: float, seed: int) -> SuiteLayout:
    from swarm_env.layouts import layout_name

    return SuiteLayout(layout_name(n_trees, radius, seed), n_trees, radius, seed, held_out=False)


#: The validation suite, version 1: training-range layouts and episode seeds, on which
#: settings (rewards, PPO's settings) are tuned, so that :data:`SUITE` is never used to tune.
VALIDATION_SUITE = BenchmarkSuite(
    name="forest-validation-v1",
    layouts=tuple(_training(n, r, s) for n, r, s in VALIDATION_LAYOUTS),
    episode_seeds=(7,),
)
#: The suites by name: ``snmm-swarm benchmark --suite NAME``.
SUITES: dict[str, BenchmarkSuite] = {s.name: s for s in (SUITE, VALIDATION_SUITE)}


def suite_env(policy: str) -> str:
    """The env id a suite episode of ``policy`` runs in.

    :data:`SUITE_ENV`, or the variant of it the policy records (one of :data:`SUITE_ENVS`:
    the same world, layouts and rewards, another observation, e.g. ``forest_residual_v1``
    for a residual policy).
    """
    from agents.policies import policy_env_id

    recorded = policy_env_id(policy)
    return recorded if recorded in SUITE_ENVS else SUITE_ENV


def _make_env(forest: Forest, n_agents: int, max_steps: int | None, env_id: str = SUITE_ENV) -> Any:
    import swarm_env

    kwargs: dict[str, Any] = {"n_agents": n_agents, "forest": forest, "reference": SUITE_REFERENCE}
    if max_steps is not None:
        kwargs["max_steps"] = max_steps
    return swarm_env.make(env_id, **kwargs)


#: This process's loaded policy: ((name, trust_pickle, file stat), policy). A worker process
#: loads a file once and reuses it for every episode it runs (a Ray worker too).
_LOADED: list[tuple[tuple[Any, ...], Any]] = []


def _stat(name: str) -> tuple[int, int] | None:
    from pathlib import Path

    try:
        info = Path(name).stat()
    except (OSError, ValueError):
        return None
    return info.st_mtime_ns, info.st_size


def worker_policy(policy: str, env: Any, trust_pickle: bool = False) -> Any:
    """The policy ``policy`` for this process, loaded on first use and then reused.

    Returns None for a policy built afresh every episode (``baseline``, ``random``:
    :func:`agents.policies.reusable`). A file is reloaded only if it changed on disk.
    """
    from agents.policies import make_policy, reusable

    if not reusable(policy):
        return None
    key = (policy, bool(trust_pickle), _stat(policy))
    if not _LOADED or _LOADED[0][0] != key:
        _LOADED.clear()
        _LOADED.append((key, make_policy(policy, env, trust_pickle=trust_pickle)))
    return _LOADED[0][1]


def start_worker(policy: str, torch_threads: int | None, workers: int) -> int | None:
    """Set torch's threads in this process by the rule, if ``policy`` runs torch.

    :func:`agents.torch_threads.set_torch_threads` with ``torch_threads`` (None: the rule,
    ``max(1, cores // workers)``) and ``workers`` the processes running the suite side by
    side; every worker process calls it when it starts (the pool's initializer), the parent
    too with ``workers=1``. Returns the threads set, or None for a policy without torch.
    """
    from agents.policies import uses_torch

    if not uses_torch(policy):
        return None
    from agents.torch_threads import set_torch_threads

    return set_torch_threads(torch_threads, workers=workers)


def _episode(
    suite: BenchmarkSuite,
    index: int,
    seed: int,
    policy: str,
    n_agents: int,
    max_steps: int | None,
    trust_pickle: bool = False,
    shield: ShieldConfig | None = None,
) -> dict[str, Any]:
    """One suite episode in a fresh env; its row (no timings, so reruns are equal)."""
    from agents.evaluation import run_episode

    layout = suite.layouts[index]
    env_id = suite_env(policy)
    env = _make_env(layout.build(), n_agents, max_steps, env_id)
    try:
        ready = worker_policy(policy, env, trust_pickle)
        row, _ = run_episode(env, policy, seed, policy=ready, verbose=False, shield=shield)
    finally:
        env.close()
    row.pop("planning_seconds")
    return {"suite": suite.name, "env": env_id, "layout": index, **row}


def check_policy(policy: str, n_agents: int = 300, *, trust_pickle: bool = False) -> None:
    """Fail fast: build ``policy`` for the suite's first layout (a file must fit the env).

    Raises
    ------
    ValueError
        For a missing, refused or misfitting policy file, or no pretrained policy.
    """
    from agents.evaluation import make_policy

    env = _make_env(SUITE.layouts[0].build(), n_agents, None, suite_env(policy))
    try:
        env.reset(seed=0)
        make_policy(policy, env, 0, trust_pickle=trust_pickle)
    finally:
        env.close()


def _check_capacity(suite: BenchmarkSuite, n_agents: int) -> None:
    """Refuse, before any worker starts, more agents than the first layout's start holds.

    :func:`swarm_env.scenario.check_start_capacity` on ``suite.layouts[0]`` (the suites'
    layouts share one start region; every episode's env checks its own again).
    """
    from swarm_env.config import EnvConfig
    from swarm_env.scenario import check_start_capacity

    if suite.layouts:
        check_start_capacity(suite.layouts[0].build(), n_agents, EnvConfig().agent_radius)


def run_suite(
    policy: str,
    *,
    n_agents: int = 300,
    workers: int = 2,
    progress: bool = True,
    suite: BenchmarkSuite = SUITE,
    max_steps: int | None = None,
    ray: bool = False,
    address: str | None = None,
    trust_pickle: bool = False,
    shield: ShieldConfig | None = None,
    torch_threads: int | None = None,
) -> list[dict[str, Any]]:
    """Run every episode of ``suite`` with one policy, in worker processes or as Ray tasks.

    Parameters
    ----------
    policy : str
        ``baseline``, ``random``, ``pretrained`` or the path of a saved policy
        (:func:`agents.policies.make_policy`). A file is loaded once per worker process
        (:func:`worker_policy`); ``baseline`` and ``random`` are built for every episode.
    n_agents : int, >= 1
    workers : int, >= 1
        Worker processes (spawned); 1 runs the episodes in this process.
    progress : bool
        A tqdm bar over the episodes.
    suite : BenchmarkSuite
        Default :data:`SUITE`; a smaller one for tests.
    max_steps : int, optional
        The episode limit (the env's default when None; the suite's results use the default).
    ray : bool
        Run every episode as a Ray task of one CPU instead (``workers`` is then unused): on
        the cluster at ``address``, else at ``RAY_ADDRESS``, else on a local Ray started for
        the run (:func:`agents.ray_session.ray_session`). The bar advances as tasks finish
        (``ray.wait``). Needs the ``distributed`` extra.
    address : str, optional
        The Ray cluster to join (only with ``ray``).
    trust_pickle : bool
        Allow a pickle-based policy (an SB3 zip, an RLlib checkpoint): unpickling runs any
        code hidden in the file. Without it such a file is refused, unread, in one line.
    shield : ShieldConfig, optional
        The policy wears the safety shield in every episode (:func:`agents.shielded.wear_shield`);
        the rows' ``policy`` is then ``policy + "+shield"``. None: off.
    torch_threads : int >= 1, optional
        torch's threads in every process running a torch policy (:func:`start_worker`, at
        each worker's start); None: the rule of :mod:`agents.torch_threads` with ``workers``
        processes side by side (1 thread a worker on 2 cores with 2 workers; with ``ray``,
        one a task of one CPU).

    Returns
    -------
    list of dict
        One row per (layout, seed) of ``suite.episodes()``, in that order: the keys of
        :data:`agents.evaluation.ROW_KEYS` without ``planning_seconds``, plus ``suite``,
        ``env``, ``layout`` (its index) and ``max_tree_penetration``. Equal for any
        ``workers``, and with ``ray``.

    Raises
    ------
    ValueError
        On bad arguments or a policy that cannot be built.
    """
    from tqdm.auto import tqdm

    n_agents = check_int(n_agents, "n_agents", low=1)
    workers = check_int(workers, "workers", low=1)
    progress = check_bool(progress, "progress")
    if max_steps is not None:
        max_steps = check_int(max_steps, "max_steps", low=1)
    if not isinstance(suite, BenchmarkSuite):
        raise ValueError(f"suite must be a BenchmarkSuite; got {suite!r}")
    ray = check_bool(ray, "ray")
    trust_pickle = check_bool(trust_pickle, "trust_pickle")
    if address is not None and not ray:
        raise ValueError(f"address is only used with ray=True; got address={address!r}")
    if shield is not None and not isinstance(shield, ShieldConfig):
        raise ValueError(f"shield must be a ShieldConfig or None; got {shield!r}")
    if torch_threads is not None:
        torch_threads = check_int(torch_threads, "torch_threads", low=1)
    _check_capacity(suite, n_agents)
    episodes = suite.episodes()
    rows: dict[tuple[int, int], dict[str, Any]] = {}
    bar = tqdm(total=len(episodes), disable=not progress, desc=suite.name, unit="episode")
    args = (policy, n_agents, max_steps, trust_pickle, shield)
    if ray:
        rows = _on_ray(
            suite, episodes, args, address, bar, quiet=not progress, threads=torch_threads
        )
    elif workers == 1:
        start_worker(policy, torch_threads, 1)
        for i, s in episodes:
            rows[i, s] = _episode(suite, i, s, *args)
            bar.update(1)
    else:
        with worker_pool(policy, workers, torch_threads) as pool:
            futures = {pool.submit(_episode, suite, i, s, *args): (i, s) for i, s in episodes}
            for future in as_completed(futures):
                rows[futures[future]] = future.result()
                bar.update(1)
    bar.close()
    return [rows[key] for key in episodes]


def worker_pool(policy: str, workers: int, torch_threads: int | None) -> ProcessPoolExecutor:
    """The suite's ``workers`` spawned processes, each starting with :func:`start_worker`."""
    return ProcessPoolExecutor(
        max_workers=workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=start_worker,
        initargs=(policy, torch_threads, workers),
    )


def _ray_episode(threads: int | None, *args: Any) -> dict[str, Any]:
    """:func:`_episode` in a Ray task of one CPU: torch's threads set first (1 by the rule)."""
    from agents.torch_threads import available_cores

    start_worker(args[3], threads, available_cores())
    return _episode(*args)


def _on_ray(
    suite: BenchmarkSuite,
    episodes: list[tuple[int, int]],
    args: tuple[Any, ...],
    address: str | None,
    bar: Any,
    *,
    quiet: bool,
    threads: int | None = None,
) -> dict[tuple[int, int], dict[str, Any]]:
    """Every episode as a Ray task (:func:`_episode` on one CPU); rows by (layout, seed)."""
    from agents.ray_session import ray_session

    rows: dict[tuple[int, int], dict[str, Any]] = {}
    with ray_session(address, quiet=quiet) as ray:
        task = ray.remote(num_cpus=1, max_retries=0)(_ray_episode)
        pending = {task.remote(threads, suite, i, s, *args): (i, s) for i, s in episodes}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                try:
                    rows[pending.pop(ref)] = ray.get(ref)
                except ray.exceptions.RayTaskError as exc:  # the task's own one-line error
                    cause = getattr(exc, "cause", None)
                    if isinstance(cause, ValueError):
                        raise ValueError(str(cause)) from None
                    raise
                bar.update(1)
    return rows


def _check_table(layouts: tuple[tuple[int, float, int], ...]) -> None:
    seeds = [s for _, _, s in layouts]
    if len(set(seeds)) != len(seeds) or any(s not in HELD_OUT_SEEDS for s in seeds):
        raise ValueError("HELD_OUT_LAYOUTS must use distinct seeds from HELD_OUT_SEEDS")
    if any(not math.isclose(r, round(r, 2)) for _, r, _ in layouts):
        raise ValueError("HELD_OUT_LAYOUTS radii must be multiples of 1 cm")


_check_table(HELD_OUT_LAYOUTS)
if any(s not in TRAINING_SEEDS for _, _, s in VALIDATION_LAYOUTS) or any(
    s not in TRAINING_SEEDS for s in VALIDATION_SUITE.episode_seeds
):
    raise ValueError("VALIDATION_LAYOUTS and its episode seeds must come from TRAINING_SEEDS")

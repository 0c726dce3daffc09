"""Training throughput before and after, same run: another checkout's code against this one's.

Usage::

    python benchmarks/bench_training_speedup.py --before /path/to/old/checkout \\
        [--rollouts 6] [--repeats 2] [--residual] [--json PATH]

Each measurement is one fresh process (``PYTHONPATH`` set to the tree it measures) that
trains stable-baselines3 PPO with the shipped policy's settings (``snmm-swarm train``'s
README command: forest_v1, a random layout per reset, 4 copies of 100 agents, ``n_steps``
128, ``batch_size`` 12800, 4 epochs, 2 x 64, reference SNMM-DI, ``max_steps`` 400;
``--residual``: the residual policy on forest_residual_v1 with the shield in training) for
``rollouts`` rollouts after one warm-up rollout, and reports agent-steps per second end to
end split into **env** (the VecEnv's step and reset), **policy** (the rest of
``collect_rollouts``: forward passes, the buffer) and **updates** (``train()``).

Variants (the rows): ``before`` (the other checkout, its defaults), ``after`` (this tree,
workers 0 and layout reuse 1: the same computation), ``after, 2 env workers``, ``after, 2 env
workers, layout reuse 4``. The variants alternate within each repeat, so that other load on
the machine falls on all of them alike; the table gives totals over the repeats and the
ratio of each row's end-to-end rate to ``before``'s.

The untrained policy's episodes run to the time limit (400 steps, so a copy resets every
400 steps); a trained policy's end sooner (about 220 steps), so resets, and the layout
reuse's saving, weigh more in a real run than here.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = textwrap.dedent(
    """
    import json, sys, time
    args = json.loads(sys.argv[1])
    import torch
    import agents  # registers forest_residual_v1
    from stable_baselines3 import PPO
    from agents.evaluation import env_arguments
    from swarm_env.vec_env import make_vec_env

    def main():
        kw = env_arguments(n_agents=100, forest="random", reference="snmm-di", max_steps=400)
        kw.update(args["env_extra"])
        if args["residual"]:
            from swarm_env.shield import ShieldConfig
            from agents.residual_policy import ResidualActorCriticPolicy as policy
            kw["shield"] = ShieldConfig()
            env_id = "forest_residual_v1"
        else:
            policy, env_id = "MlpPolicy", "forest_v1"
        vec = make_vec_env(env_id, 4, **kw, **args["vec_extra"])
        clock = {"env": 0.0}
        step, reset = vec.step, vec.reset
        def timed_step(a):
            t0 = time.perf_counter(); out = step(a); clock["env"] += time.perf_counter() - t0
            return out
        def timed_reset():
            t0 = time.perf_counter(); out = reset(); clock["env"] += time.perf_counter() - t0
            return out
        vec.step, vec.reset = timed_step, timed_reset

        class Timed(PPO):
            rollout_s = 0.0
            train_s = 0.0
            def collect_rollouts(self, *a, **k):
                t0 = time.perf_counter(); out = super().collect_rollouts(*a, **k)
                self.rollout_s += time.perf_counter() - t0
                return out
            def train(self):
                t0 = time.perf_counter(); super().train(); self.train_s += time.perf_counter() - t0

        policy_kwargs = {"net_arch": [64, 64]}
        if args["residual"]:
            # forest_residual_v1's last two columns are the paper's command
            policy_kwargs["command_index"] = vec.observation_space.shape[0] - 2
        torch.set_num_threads(args["torch_threads"])
        model = Timed(policy, vec, n_steps=128, batch_size=12800, n_epochs=4,
                      learning_rate=3e-4, gamma=0.99, seed=0, device="cpu", verbose=0,
                      policy_kwargs=policy_kwargs)
        per = 128 * vec.num_envs
        model.learn(per)
        clock["env"] = model.rollout_s = model.train_s = 0.0
        model.learn(args["rollouts"] * per, reset_num_timesteps=False)
        vec.close()
        print(json.dumps({"env": clock["env"], "policy": model.rollout_s - clock["env"],
                          "updates": model.train_s, "agent_steps": args["rollouts"] * per}))

    if __name__ == "__main__":
        main()
    """
)

VARIANTS = {
    "before": ("before", {}, {}),
    "after": ("after", {}, {"workers": 0}),
    "after, 2 env workers": ("after", {}, {"workers": 2}),
    "after, 2 env workers, layout reuse 4": ("after", {"layout_reuse": 4}, {"workers": 2}),
}


def measure(tree: Path, args: dict) -> dict:
    script = Path(os.environ.get("TMPDIR", "/tmp")) / "snmm_bench_training_child.py"
    script.write_text(CHILD)
    env = dict(os.environ, PYTHONPATH=str(tree))
    out = subprocess.run(
        [sys.executable, str(script), json.dumps(args)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        cwd=tree,
    ).stdout
    return json.loads(out.strip().splitlines()[-1])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", type=Path, required=True, help="the other checkout")
    parser.add_argument("--rollouts", type=int, default=6)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--torch-threads", type=int, default=2)
    parser.add_argument("--residual", action="store_true")
    parser.add_argument("--only", nargs="*", default=None, help="variants to run")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    if not (args.before / "swarm_env").is_dir():
        parser.error(f"--before {str(args.before)!r} is not a checkout of this project")
    unknown = sorted(set(args.only or ()) - set(VARIANTS))
    if unknown:
        parser.error(f"--only: unknown variant(s) {unknown}; expected some of {list(VARIANTS)}")
    if args.json is not None and not os.access(args.json.resolve().parent, os.W_OK):
        parser.error(f"--json {str(args.json)!r}: its folder is not writable")
    trees = {"before": args.before.resolve(), "after": ROOT}
    names = args.only or list(VARIANTS)
    totals = {n: {"env": 0.0, "policy": 0.0, "updates": 0.0, "agent_steps": 0} for n in names}
    load = []
    for _ in range(args.repeats):
        for name in names:
            tree, env_extra, vec_extra = VARIANTS[name]
            child = {
                "rollouts": args.rollouts,
                "residual": args.residual,
                "torch_threads": args.torch_threads,
                "env_extra": env_extra,
                "vec_extra": vec_extra,
            }
            for key, value in measure(trees[tree], child).items():
                totals[name][key] += value
            load.append(os.getloadavg()[0])
    what = "residual PPO with the shield" if args.residual else "PPO (the shipped settings)"
    print(
        f"{what}: 4 x 100 agents, n_steps 128, batch 12800, 4 epochs; {args.rollouts} "
        f"rollouts x {args.repeats} repeats; torch threads {args.torch_threads}; load average "
        f"{min(load):.1f}-{max(load):.1f}"
    )
    print("| variant | agent-steps/s end to end | vs before | env [s] | policy [s] | updates [s] |")
    print("|---|---|---|---|---|---|")
    rows = []
    for name, t in totals.items():
        total = t["env"] + t["policy"] + t["updates"]
        rows.append({"variant": name, "agent_steps_per_second": t["agent_steps"] / total, **t})
    base = rows[0]["agent_steps_per_second"]
    for row in rows:
        total = row["env"] + row["policy"] + row["updates"]
        print(
            f"| {row['variant']} | {row['agent_steps_per_second']:,.0f} | "
            f"{row['agent_steps_per_second'] / base:.2f}x | {row['env']:.1f} "
            f"({row['env'] / total:.0%}) | {row['policy']:.1f} ({row['policy'] / total:.0%}) | "
            f"{row['updates']:.1f} ({row['updates'] / total:.0%}) |"
        )
    if args.json is not None:
        args.json.write_text(json.dumps({"settings": vars(args), "rows": rows}, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

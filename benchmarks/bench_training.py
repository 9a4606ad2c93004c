"""Training benchmarks: learner update throughput vs a bare torch loop, and an episodes-to-convergence study.

Usage::

    python benchmarks/bench_training.py speed [--episodes 5]
    python benchmarks/bench_training.py actors [--episodes 20] [--actors 0 1 2]
    python benchmarks/bench_training.py inference
    python benchmarks/bench_training.py study [--episodes 6000] [--seeds 0 1 2] \
        [--set key=value ...] [--out DIR]

``speed`` measures, in one run and on the same network and batch: (a) ``learner.update()`` (replay
sampling, target, backward, Adam, priority update) on a full replay buffer, (b) a bare torch loop of the
same forward/backward/Adam step on fixed tensors, (c) gradient updates per wall second of real training
episodes of the paper scenario (simulation included), and the extrapolated wall time of 6000 episodes.

``actors`` runs the same ``--episodes`` training episodes of the paper scenario (improved DQN, default
objective, ``--set`` overrides, e.g. ``training.work_conserving=true`` for the shipped recipe) once per
actor count, one after the other in one run, and reports episodes/s, updates/s and the 6000-episode wall
time each implies, with the ratio to ``--actors 0`` (the paper's in-process loop).

``inference`` times the acting forward pass, numpy against torch, on the observation batches of real
decision epochs (collected from one episode of the paper scenario).

``study`` trains DQN, improved DQN and both ablations (utilitarian only, PER only) for each seed and
reports episodes to convergence: the first episode after which the moving average of total revenue
(window ``min(100, episodes // 3)``) stays within 5 % of its final value. It also evaluates each final
policy greedily, next to greedy and hungarian, on 5 held-out seeds.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np
import torch

from policies.learning.dqn import DQNPolicy, ImprovedDQNPolicy
from policies.learning.networks import limit_blas_threads
from rmfs_agents.config import build_config, parse_value
from rmfs_agents.experiments.training import episode_seed, train

VARIANTS = {
    "dqn": ("dqn", {}),
    "improved_dqn": ("improved_dqn", {}),
    "utilitarian_only": ("improved_dqn", {"training.prioritized": False}),
    "per_only": ("improved_dqn", {"training.utilitarian": False}),
}


def _filled(cls, n: int = 10_000):
    agent = cls(learning=True, seed=0)
    rng = np.random.default_rng(0)
    k, d = agent.training.max_next, agent.obs_dim
    agent.buffer.add(
        rng.random((n, d)),
        rng.integers(0, 2, n),
        rng.random(n),
        rng.random((n, k, d)),
        rng.random((n, k)) < 0.5,
        rng.random(n) < 0.05,
    )
    return agent


def bare_loop(agent, steps: int) -> float:
    """Updates/s of the same network, batch and optimizer settings on fixed tensors."""
    t = agent.training
    net, tgt = agent.online, agent.target
    opt = torch.optim.Adam(net.parameters(), lr=t.learning_rate, foreach=True)  # as the learner's
    b, k, d = t.batch_size, t.max_next, agent.obs_dim
    obs, nobs = torch.rand(b, d), torch.rand(b, k, d)
    act, r = torch.randint(0, 2, (b, 1)), torch.rand(b)
    t0 = time.perf_counter()
    for _ in range(steps):
        with torch.no_grad():
            y = r + t.gamma * tgt(nobs).amax(-1).amax(-1)
        q = net(obs).gather(1, act).squeeze(1)
        loss = (y - q).pow(2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return steps / (time.perf_counter() - t0)


def learner_loop(agent, steps: int) -> float:
    t0 = time.perf_counter()
    for _ in range(steps):
        agent.update()
    return steps / (time.perf_counter() - t0)


def speed(args) -> dict:
    torch.set_num_threads(1)
    out = {}
    for name, cls in (("improved_dqn", ImprovedDQNPolicy), ("dqn", DQNPolicy)):
        agent = _filled(cls)
        learner_loop(agent, 50)
        bare_loop(agent, 50)  # warm-up
        # many short alternating blocks: on a shared machine both loops see the same load
        rates = [(learner_loop(agent, args.steps), bare_loop(agent, args.steps)) for _ in range(args.reps)]
        lr, br = (float(np.median(x)) for x in zip(*rates, strict=True))
        ratios = sorted(a / b for a, b in rates)
        out[name] = {
            "learner_updates_per_s": lr,
            "bare_updates_per_s": br,
            "ratio": lr / br,
            "ratio_per_block_median": float(np.median(ratios)),
            "ratio_per_block_range": [ratios[0], ratios[-1]],
        }
    for algo in ("improved_dqn", "dqn"):
        tmp = Path(args.out) / f"speed_{algo}"
        if tmp.exists():
            import shutil

            shutil.rmtree(tmp)
        res = train(build_config(None), algo, args.episodes, tmp, progress=False, checkpoint_every=10**9)
        per_ep = res["wall_s"] / args.episodes
        out[algo]["train_loop_updates_per_s"] = res["updates"] / res["wall_s"]
        out[algo]["train_loop_ratio"] = (
            out[algo]["train_loop_updates_per_s"] / out[algo]["bare_updates_per_s"]
        )
        out[algo]["s_per_episode"] = per_ep
        out[algo]["est_6000_episodes_min"] = per_ep * 6000 / 60
    t0 = time.perf_counter()
    from rmfs_agents.model import RMFSModel

    for e in range(args.episodes):
        m = RMFSModel(policy="greedy", seed=episode_seed(0, e))
        m.run()
        m.close()
    out["greedy_sim_s_per_episode"] = (time.perf_counter() - t0) / args.episodes
    return out


def convergence_episode(revenue: np.ndarray, window: int, tol: float = 0.05) -> int | None:
    """First episode after which the moving average stays within ``tol`` of its final value."""
    if len(revenue) < window:
        return None
    ma = np.convolve(revenue, np.ones(window) / window, mode="valid")
    inside = np.abs(ma - ma[-1]) <= tol * abs(ma[-1])
    outside = np.flatnonzero(~inside)
    first = 0 if len(outside) == 0 else int(outside[-1]) + 1
    return first + window - 1  # index of the episode that completes the first in-band window


def evaluate(policy, config, seeds) -> dict:
    from rmfs_agents.model import RMFSModel

    rev, mk, conf = [], [], []
    for s in seeds:
        m = RMFSModel(config, policy=policy, seed=s)
        summ = m.run()
        m.close()
        rev.append(summ["total_revenue"])
        mk.append(summ["makespan_s"])
        conf.append(summ["conflicts"])
    return {
        "revenue": float(np.mean(rev)),
        "makespan_s": float(np.mean(mk)),
        "conflicts": float(np.mean(conf)),
    }


def study(args) -> dict:
    torch.set_num_threads(1)
    overrides = {k: parse_value(v) for k, v in (s.split("=", 1) for s in args.sets)}
    window = min(100, max(1, args.episodes // 3))
    eval_seeds = [10_000 + i for i in range(5)]
    results: dict = {"window": window, "episodes": args.episodes, "overrides": overrides, "runs": {}}
    base = build_config(None, **overrides)
    results["baselines"] = {p: evaluate(p, base, eval_seeds) for p in ("greedy", "hungarian")}
    for variant, (algo, extra) in VARIANTS.items():
        for seed in args.seeds:
            cfg = build_config(None, **{**overrides, **extra, "seed": seed})
            out = Path(args.out) / f"{variant}_s{seed}"
            res = train(cfg, algo, args.episodes, out, resume=True, progress=False, checkpoint_every=50)
            rows = np.genfromtxt(out / "history.csv", delimiter=",", names=True)
            conv = convergence_episode(np.atleast_1d(rows["total_revenue"]), window)
            cls = ImprovedDQNPolicy if algo == "improved_dqn" else DQNPolicy
            ev = evaluate(cls(out / "policy.pt"), base, eval_seeds)
            results["runs"][f"{variant}_s{seed}"] = {
                "variant": variant,
                "seed": seed,
                "converged_at": conv,
                "wall_s": res["wall_s"],
                "last100_revenue": float(np.mean(np.atleast_1d(rows["total_revenue"])[-window:])),
                "conflicts_last": float(np.mean(np.atleast_1d(rows["conflicts"])[-window:])),
                "eval": ev,
            }
            print(variant, seed, results["runs"][f"{variant}_s{seed}"], flush=True)
    return results


def actors(args) -> dict:
    """Episodes/s of the paper's training for each actor count, side by side in one run."""
    torch.set_num_threads(1)
    overrides = {k: parse_value(v) for k, v in (s.split("=", 1) for s in args.sets)}
    out: dict = {"episodes": args.episodes, "overrides": overrides, "runs": {}}
    for n in args.actors:
        cfg = build_config(None, **{**overrides, "training.actors": n})
        tmp = Path(args.out) / f"actors_{n}"
        if tmp.exists():
            import shutil

            shutil.rmtree(tmp)
        import resource

        def cpu() -> float:
            me = resource.getrusage(resource.RUSAGE_SELF)
            kids = resource.getrusage(resource.RUSAGE_CHILDREN)  # the actors, once they have exited
            return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime

        c0, t0 = cpu(), time.perf_counter()
        res = train(cfg, "improved_dqn", args.episodes, tmp, progress=False, checkpoint_every=10**9)
        wall, cpu_s = time.perf_counter() - t0, cpu() - c0
        out["runs"][n] = {
            "wall_s": wall,
            "cpu_s": cpu_s,
            "cpu_s_per_episode": cpu_s / args.episodes,
            "cores_used": cpu_s / wall,
            "episodes_per_s": args.episodes / wall,
            "updates_per_s": res["updates"] / wall,
            "updates": res["updates"],
            "est_6000_episodes_min": wall / args.episodes * 6000 / 60,
        }
        print(n, out["runs"][n], flush=True)
    base = out["runs"].get(0)
    if base:
        for r in out["runs"].values():
            r["speedup_vs_actors_0"] = r["episodes_per_s"] / base["episodes_per_s"]
    return out


def inference(args) -> dict:
    """Acting forward pass: numpy against torch on the batches of real decision epochs."""
    from rmfs_agents.mdp import observation
    from rmfs_agents.model import RMFSModel

    torch.set_num_threads(1)
    agent = ImprovedDQNPolicy(learning=True, seed=0)
    batches = []

    class Recorder(ImprovedDQNPolicy):
        def decide(self, ctx):
            batches.append(observation(ctx).reshape(-1, agent.obs_dim))
            return agent.act(ctx, explore=False)

    RMFSModel(policy=Recorder(learning=False, checkpoint=None), seed=episode_seed(0, 0)).run()
    sizes = np.array([len(b) for b in batches])
    net = agent.online
    rates: dict[str, list[float]] = {"numpy, BLAS threaded": [], "numpy, BLAS 1 thread": [], "torch": []}
    cpus = os.cpu_count() or 1
    for _ in range(5):  # interleaved repetitions: all see the same machine load
        for name, fn in (
            ("numpy, BLAS threaded", net.numpy_q_values),
            ("numpy, BLAS 1 thread", net.numpy_q_values),
            ("torch", net.q_values),
        ):
            limit_blas_threads(1 if "1 thread" in name else cpus)
            t0 = time.perf_counter()
            for b in batches:
                fn(b)
            rates[name].append((time.perf_counter() - t0) / len(batches))
    limit_blas_threads(1)
    med = {k: float(np.median(v)) * 1e3 for k, v in rates.items()}
    return {
        "epochs": len(batches),
        "pairs_per_epoch": {"median": float(np.median(sizes)), "max": int(sizes.max())},
        "ms_per_epoch": med,
        "torch_over_numpy_1_thread": med["torch"] / med["numpy, BLAS 1 thread"],
    }


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("mode", choices=["speed", "study", "actors", "inference"])
    p.add_argument("--actors", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--episodes", type=int, default=None)
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--reps", type=int, default=9)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--set", dest="sets", action="append", default=[])
    p.add_argument("--out", default="runs/bench_training")
    args = p.parse_args()
    args.episodes = args.episodes or {"speed": 5, "actors": 20}.get(args.mode, 6000)
    res = {"speed": speed, "study": study, "actors": actors, "inference": inference}[args.mode](args)
    res["machine"] = (
        f"{platform.processor() or platform.machine()}, {platform.system()}, {os.cpu_count()} CPUs, "
        f"torch {torch.__version__}"
    )
    res["date"] = time.strftime("%Y-%m-%d %H:%M")
    Path(args.out).mkdir(parents=True, exist_ok=True)
    (Path(args.out) / f"{args.mode}.json").write_text(json.dumps(res, indent=2))
    print(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()

"""Training benchmarks: learner update throughput vs a bare torch loop, and an episodes-to-convergence study.

Usage::

    python benchmarks/bench_training.py speed [--episodes 5]
    python benchmarks/bench_training.py study [--episodes 6000] [--seeds 0 1 2] \
        [--set key=value ...] [--out DIR]

``speed`` measures, in one run and on the same network and batch: (a) ``learner.update()`` (replay
sampling, target, backward, Adam, priority update) on a full replay buffer, (b) a bare torch loop of the
same forward/backward/Adam step on fixed tensors, (c) gradient updates per wall second of real training
episodes of the paper scenario (simulation included), and the extrapolated wall time of 6000 episodes.

``study`` trains DQN, improved DQN and both ablations (utilitarian only, PER only) for each seed and
reports episodes to convergence: the first episode after which the moving average of total revenue
(window ``min(100, episodes // 3)``) stays within 5 % of its final value. It also evaluates each final
policy greedily, next to greedy and hungarian, on 5 held-out seeds.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np
import torch

from policies.dqn import DQNPolicy, ImprovedDQNPolicy
from rmfs_agents.config import build_config, parse_value
from rmfs_agents.training import episode_seed, train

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
    opt = torch.optim.Adam(net.parameters(), lr=t.learning_rate)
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
        rates = [(learner_loop(agent, args.steps), bare_loop(agent, args.steps)) for _ in range(3)]
        lr, br = (float(np.median(x)) for x in zip(*rates, strict=True))
        out[name] = {"learner_updates_per_s": lr, "bare_updates_per_s": br, "ratio": lr / br}
    for algo in ("improved_dqn", "dqn"):
        tmp = Path(args.out) / f"speed_{algo}"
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


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("mode", choices=["speed", "study"])
    p.add_argument("--episodes", type=int, default=None)
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--set", dest="sets", action="append", default=[])
    p.add_argument("--out", default="runs/bench_training")
    args = p.parse_args()
    args.episodes = args.episodes or (5 if args.mode == "speed" else 6000)
    res = speed(args) if args.mode == "speed" else study(args)
    res["machine"] = (
        f"{platform.processor() or platform.machine()}, {platform.system()}, torch {torch.__version__}"
    )
    res["date"] = time.strftime("%Y-%m-%d %H:%M")
    Path(args.out).mkdir(parents=True, exist_ok=True)
    (Path(args.out) / f"{args.mode}.json").write_text(json.dumps(res, indent=2))
    print(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()

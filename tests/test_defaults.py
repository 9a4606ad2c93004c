"""One default everywhere: the policy, the ``rmfs train`` recipe, and candidate pruning that scales."""

from __future__ import annotations

import argparse
import os
import shlex
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from rmfs_agents.config import ScenarioConfig, build_config
from rmfs_agents.config.scenario import AUTO_CANDIDATES, AUTO_PRUNE_MIN_PAIRS
from rmfs_agents.model import RMFSModel

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "rmfs_agents" / "data"


# ------------------------------------------------------------------------------------------ policy
def test_the_default_policy_is_one_setting_that_every_face_shares(tmp_path: Path) -> None:
    from rmfs_agents.cli import RUN_DEFAULT_POLICY, main

    default = ScenarioConfig.model_fields["policy"].default
    assert default == "improved_dqn" == RUN_DEFAULT_POLICY
    assert ScenarioConfig().policy == default == build_config(None).policy
    model = RMFSModel(n_robots=3, n_tasks=5, block_rows=2, block_cols=3, n_stations=2)
    assert model.config.policy == default and type(model.policy).__name__ == "ImprovedDQNPolicy"
    model.close()
    out = tmp_path / "scenario.toml"
    assert main(["config", "--out", str(out)]) == 0
    assert tomllib.loads(out.read_text())["policy"] == default  # running the dumped config keeps it
    assert (
        RMFSModel(out, n_robots=3, n_tasks=5, block_rows=2, block_cols=3, n_stations=2).config.policy
        == default
    )


def test_without_torch_the_default_says_how_to_install_it(tmp_path: Path) -> None:
    from policies.base import TORCH_INSTALL

    (tmp_path / "sitecustomize.py").write_text(
        "import sys\n"
        "class _NoTorch:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'torch' or name.startswith('torch.'):\n"
        "            raise ModuleNotFoundError(f'No module named {name!r}', name=name)\n"
        "sys.meta_path.insert(0, _NoTorch())\n"
    )
    code = (
        "from rmfs_agents import RMFSModel\n"
        "try:\n    RMFSModel()\nexcept ValueError as exc:\n    print(type(exc).__name__, exc)\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(ROOT)])}
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("PolicyUnavailable ") and TORCH_INSTALL in res.stdout
    assert "'improved_dqn' needs torch" in res.stdout


# ------------------------------------------------------------------------------------- rmfs train
def _readme_recipe(algo: str) -> dict:
    """The ``rmfs train`` command of ``algo`` in rmfs_agents/data/README.md, parsed."""
    text = (DATA / "README.md").read_text()
    block = text.split("## How they were made", 1)[1].split("```", 2)[1]
    commands = [c for c in block.replace("\\\n", " ").splitlines() if c.strip().startswith("rmfs train")]
    (command,) = [c for c in commands if f"--algo {algo} " in c]
    p = argparse.ArgumentParser()
    for flag in ("--algo", "--episodes", "--seed", "--out", "--checkpoint-every"):
        p.add_argument(flag)
    p.add_argument("--set", action="append", default=[])
    args = p.parse_args(shlex.split(command)[2:])
    sets = dict(s.split("=", 1) for s in args.set)
    return {
        "algo": args.algo,
        "episodes": int(args.episodes),
        "seed": int(args.seed),
        "checkpoint_every": int(args.checkpoint_every),
        "sets": {k: {"true": True, "false": False}.get(v, v) for k, v in sets.items()},
    }


def _train_defaults(*argv: str) -> tuple[argparse.Namespace, ScenarioConfig, int]:
    from rmfs_agents.experiments.training import build_parser, recipe_config

    args = build_parser().parse_args(list(argv))
    args.out = args.out or Path("unused")
    config, episodes = recipe_config(args)
    return args, config, episodes


def _setting(config: ScenarioConfig, key: str):
    section, _, field = key.partition(".")
    return getattr(getattr(config, section), field)


@pytest.mark.parametrize("algo", ["improved_dqn", "dqn"])
def test_rmfs_train_with_no_flags_runs_the_documented_recipe(algo: str) -> None:
    recipe = _readme_recipe(algo)
    args, config, episodes = _train_defaults() if algo == "improved_dqn" else _train_defaults("--algo", algo)
    assert args.algo == recipe["algo"] == algo
    assert episodes == recipe["episodes"] and args.checkpoint_every == recipe["checkpoint_every"]
    assert config.seed == recipe["seed"]
    assert recipe["sets"] and all(_setting(config, k) == int_or(v) for k, v in recipe["sets"].items())


def int_or(v):
    return int(v) if isinstance(v, str) and v.isdigit() else v


def test_the_recipe_equals_the_shipped_checkpoints_stored_config() -> None:
    from rmfs_agents.experiments.reproduce import recipe

    stored, _, stored_episodes = recipe(DATA / "improved_dqn_wc300.pt")  # its config as it trained
    _, config, episodes = _train_defaults()
    assert stored.seed == config.seed and stored_episodes == episodes
    for key in _readme_recipe("improved_dqn")["sets"]:
        assert _setting(stored, key) == _setting(config, key), key
    assert stored.reward.objective == config.reward.objective


def test_explicit_flags_keep_their_meaning(tmp_path: Path) -> None:
    _, config, episodes = _train_defaults(
        "--episodes",
        "7",
        "--set",
        "training.warm_start_episodes=0",
        "--set",
        "training.work_conserving=false",
    )
    assert episodes == 7
    assert config.training.warm_start_episodes == 0 and config.training.work_conserving is False
    assert config.training.eval_every == 50  # what was not given is the recipe's
    cfg_file = tmp_path / "c.toml"
    cfg_file.write_text("[training]\neval_every = 0\nepisodes = 12\n")
    _, config, episodes = _train_defaults("--config", str(cfg_file))
    assert config.training.eval_every == 0 and episodes == 12  # the file's settings win over the recipe


# ------------------------------------------------------------------------------- candidate pruning
BIG = {
    "policy": "greedy",
    "n_robots": 500,
    "n_tasks": 450,  # the first epoch: 500 free robots x 450 open tasks = 225,000 pairs
    "block_rows": 30,
    "block_cols": 36,
    "n_stations": 25,
    "seed": 2,
}


@pytest.mark.filterwarnings("ignore:energy.*chargers:UserWarning")
def test_pruning_turns_on_by_itself_above_the_threshold_and_says_so(first_epoch) -> None:  # noqa: ANN001
    assert 500 * 450 >= AUTO_PRUNE_MIN_PAIRS > 100 * 200  # well above the largest unpruned test scenario
    model = RMFSModel(**BIG)
    rows = first_epoch(model)
    ctx = model.picking.pending
    assert len(rows) * ctx.n_tasks >= AUTO_PRUNE_MIN_PAIRS
    assert ctx.feasible.sum(axis=1).max() <= AUTO_CANDIDATES
    assert model.picking.auto_pruned_epochs == 1
    summary = model.summary()
    assert (
        summary["auto_pruned_epochs"] == 1 and "auto: 16 nearest open tasks" in summary["candidate_pruning"]
    )
    model.close()

    off = RMFSModel(**BIG, max_candidates_per_robot=0)  # 0: never pruned
    first_epoch(off)
    assert off.picking.pending.feasible.sum(axis=1).max() > AUTO_CANDIDATES
    assert off.picking.auto_pruned_epochs == 0 and "candidate_pruning" not in off.summary()
    off.close()

    four = RMFSModel(**BIG, max_candidates_per_robot=4)  # a number keeps its meaning
    first_epoch(four)
    assert four.picking.pending.feasible.sum(axis=1).max() <= 4 and four.picking.auto_pruned_epochs == 0
    four.close()


def test_the_paper_scenario_is_never_pruned_and_its_summary_is_unchanged() -> None:
    model = RMFSModel(policy="greedy", seed=1)
    summary = model.run()
    assert model.picking.auto_pruned_epochs == 0
    assert "candidate_pruning" not in summary and "auto_pruned_epochs" not in summary
    assert ScenarioConfig().max_candidates_per_robot is None  # auto
    with pytest.raises(ValueError, match="max_candidates_per_robot"):
        build_config(max_candidates_per_robot=-1)


def test_the_readme_large_fleet_example_states_its_settings() -> None:
    text = (ROOT / "README.md").read_text()
    after = text.split("--set max_candidates_per_robot=8\n", 1)[1].splitlines()
    comment = " ".join(line.strip() for line in after[: next(i for i, x in enumerate(after) if "#" not in x)])
    assert "sets 8" in comment and "Unset (auto)" in comment and "0: never pruned" in comment
    assert f">= {AUTO_PRUNE_MIN_PAIRS:,} robot x task pairs, then the {AUTO_CANDIDATES} nearest" in comment
    assert f"first epoch has {200 * 800:,}" in comment  # below the threshold: auto would not prune it


# ------------------------------------------------------------------------------------------ --seeds
def test_seeds_mean_one_thing_in_every_command() -> None:
    from rmfs_agents.experiments.backends import parse_seeds
    from rmfs_agents.experiments.compare import compare_seeds, make_parser
    from rmfs_agents.experiments.sweep import make_sweep_parser
    from rmfs_agents.overrides import UsageError

    assert parse_seeds("0,1,2") == [0, 1, 2] and parse_seeds("0-19") == list(range(20))
    assert parse_seeds("0-4,10, 12-13") == [0, 1, 2, 3, 4, 10, 12, 13] and parse_seeds("7") == [7]
    for bad in ("", "x", "-1", "5-2", "1,1", "0-2,2"):
        with pytest.raises(UsageError, match="--seeds"):
            parse_seeds(bad)
    sweep = make_sweep_parser().parse_args(["--seeds", "0-2,5", "--episodes", "1", "--out", "o"])
    assert sweep.seeds == [0, 1, 2, 5]

    def cmp(*argv: str) -> tuple[list[int], str | None]:
        args = make_parser().parse_args([*argv, "--out", "o"])
        return compare_seeds(args), getattr(args, "seeds_note", None)

    assert cmp("--seeds", "0-4") == ([0, 1, 2, 3, 4], None) and cmp("--seeds", "3,9") == ([3, 9], None)
    assert cmp() == ([0, 1, 2, 3, 4], None)  # the default: five seeds
    assert cmp("--n-seeds", "3", "--seed-start", "2") == ([2, 3, 4], None)
    seeds, note = cmp("--seeds", "5")  # the old count, for one more release
    assert seeds == [0, 1, 2, 3, 4] and "deprecated" in note and "--seeds 0-4" in note
    with pytest.raises(ValueError, match="give one of them"):
        cmp("--seeds", "0-4", "--n-seeds", "5")
    for line in (ROOT / "README.md").read_text().splitlines():  # the README's commands use lists and ranges
        if line.startswith(".venv/bin/rmfs ") and " --seeds " in line:
            value = line.split(" --seeds ", 1)[1].split()[0]
            assert not value.isdigit() and parse_seeds(value), line

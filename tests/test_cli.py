"""The rmfs command line: exit codes, one-paragraph errors, JSON summary keys."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import pytest

from rmfs_agents.cli import main

REQUIRED = {
    "n_tasks",
    "completed_tasks",
    "makespan_s",
    "throughput_tasks_per_h",
    "total_revenue",
    "livelocks",
    "invariant_violations",
    "policy",
    "seed",
}
SMALL = [
    "--set",
    "n_robots=3",
    "--set",
    "n_tasks=15",
    "--set",
    "block_rows=2",
    "--set",
    "block_cols=3",
    "--set",
    "n_stations=2",
]


def test_run_writes_summary_json(tmp_path, capsys) -> None:
    out = tmp_path / "s.json"
    assert main(["run", "--policy", "hungarian", "--seed", "4", "--json", str(out), *SMALL]) == 0
    data = json.loads(out.read_text())
    assert set(data) >= REQUIRED
    assert data["policy"] == "hungarian" and data["seed"] == 4 and data["completed_tasks"] == data["n_tasks"]
    assert "makespan" in capsys.readouterr().out


def test_run_shows_the_energy_neutral_makespan_and_the_faults_it_counted(tmp_path, capsys) -> None:
    out = tmp_path / "s.json"
    argv = ["run", "--policy", "greedy", "--seed", "2", "--json", str(out), *SMALL]
    assert main([*argv, "--set", "faults.robot_rate_per_h=20"]) == 0
    data = json.loads(out.read_text())
    text = capsys.readouterr().out
    assert data["breakdowns"] > 0
    neutral = f"{data['energy_neutral_makespan_s']:.0f} s"
    assert re.search(
        rf"energy-neutral makespan\s+{neutral} \(the fleet ends {data['energy_borrowed_pct']:.1f} ", text
    )
    assert re.search(rf"breakdowns / energy stops\s+{data['breakdowns']} / {data['energy_stops']} ", text)
    assert main(argv) == 0
    assert "breakdowns / energy stops" not in capsys.readouterr().out  # shown only when something broke


def test_run_shows_late_lines_only_when_lines_have_due_times(tmp_path, capsys) -> None:
    out = tmp_path / "s.json"
    argv = ["run", "--policy", "greedy", "--seed", "1", "--json", str(out), *SMALL]
    assert main([*argv, "--set", "orders.due_s=120"]) == 0
    data = json.loads(out.read_text())
    text = capsys.readouterr().out
    assert data["lines_with_due"] > 0
    assert re.search(rf"late lines\s+{data['late_lines']} / {data['lines_with_due']} ", text)
    assert main(argv) == 0
    assert "late lines" not in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["run", "--set", "n_robots=0"], ["fleet.n_robots", "0"]),
        (["run", "--policy", "nope"], ["policy", "nope"]),
        (["run", "--set", "wheels=4"], ["wheels"]),
        (["run", "--set", "nonsense"], ["key=value", "nonsense"]),
        (["run", "--seed", "abc"], ["--seed", "abc"]),
        (["run", "--config", "/no/such/file.toml"], ["/no/such/file.toml"]),
        (["run", "--bogus"], ["--bogus"]),
    ],
)
def test_bad_input_exits_2_with_one_paragraph(argv: list[str], words: list[str], capsys) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and "\n\n" not in err
    for w in words:
        assert w in err


def test_console_script_help_and_exit_codes(tmp_path) -> None:
    exe = [sys.executable, "-m", "rmfs_agents.cli"]
    helped = subprocess.run([*exe, "run", "--help"], capture_output=True, text=True, check=True)
    for opt in ("--config", "--policy", "--seed", "--set", "--json", "--checkpoint", "--animate"):
        assert opt in helped.stdout
    bad = subprocess.run([*exe, "run", "--set", "n_tasks=-3"], capture_output=True, text=True)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr and "orders.n_tasks" in bad.stderr
    out = tmp_path / "layout.txt"
    assert subprocess.run([*exe, "layout", "--out", str(out)], check=True).returncode == 0
    assert out.read_text().count("P") == 6
    cfg = tmp_path / "c.yaml"
    assert main(["config", "--set", "n_robots=7", "--out", str(cfg)]) == 0
    assert (
        main(
            [
                "run",
                "--config",
                str(cfg),
                "--quiet",
                "--json",
                str(tmp_path / "o.json"),
                "--set",
                "n_tasks=10",
            ]
        )
        == 0
    )
    assert json.loads((tmp_path / "o.json").read_text())["n_robots"] == 7


def test_policies_lists_every_policy_with_one_line_of_description(capsys) -> None:
    from policies.base import registered_policies

    assert main(["policies"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == registered_policies()
    assert all(len(line.split(None, 1)) == 2 for line in lines)  # every name has a description
    assert any(line.startswith("queue_aware") and "station wait" in line for line in lines)


def test_main_public_names_import_from_the_package() -> None:
    import subprocess
    import sys

    code = (
        "import sys, rmfs_agents; assert 'rmfs_agents.model' not in sys.modules; "
        "from rmfs_agents import RMFSModel, ScenarioConfig, makespan_lower_bound, register_policy; "
        "from rmfs_agents.model import RMFSModel as M; assert RMFSModel is M; "
        "assert 'RMFSModel' in dir(rmfs_agents)"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
    import rmfs_agents

    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        rmfs_agents.nope  # noqa: B018


def test_a_reader_that_stops_early_is_not_an_error() -> None:
    """``rmfs config --keys | head``: the closed pipe ends the command quietly with status 0."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "rmfs_agents.cli", "config", "--keys"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    proc.stdout.close()  # the reader is gone before the first line is written
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 0, err
    assert "Broken pipe" not in err and "Traceback" not in err


def test_help_names_every_exit_status(capsys) -> None:
    for argv in (["--help"], ["run", "--help"]):
        with pytest.raises(SystemExit):
            main(argv)
        text = " ".join(capsys.readouterr().out.split())
        assert "2" in text and "bad input" in text
        assert "4" in text and "plugin policy failed" in text


def test_a_json_that_cannot_be_written_at_the_end_is_one_paragraph(monkeypatch, tmp_path, capsys) -> None:
    """The disk fills up during the run (ENOSPC at write time): the KPIs are printed, then one paragraph."""
    import rmfs_agents.cli as cli

    monkeypatch.setattr(cli, "check_output_file", lambda path, option: path)  # pass the up-front check
    rc = main(["run", "--policy", "greedy", *SMALL, "--json", "/dev/full"])
    captured = capsys.readouterr()
    assert rc == 2
    assert "makespan" in captured.out  # the KPIs came first, so the run is not lost
    err = captured.err.strip()
    assert "\n" not in err and "Traceback" not in err
    assert "--json" in err and "/dev/full" in err and "No space left" in err


def test_a_json_kept_atomic_when_its_write_fails(monkeypatch, tmp_path, capsys) -> None:
    """A write that fails leaves the JSON of an earlier run as it was (atomic replace), not truncated."""
    import rmfs_agents.files as files

    out = tmp_path / "s.json"
    out.write_text('{"old": true}')

    def full(path, data):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(files, "atomic_write", full)
    assert main(["run", "--quiet", "--policy", "greedy", *SMALL, "--json", str(out)]) == 2
    assert out.read_text() == '{"old": true}'
    assert "s.json" in capsys.readouterr().err


def test_layout_legend_says_r_cells_are_closed_to_loaded_robots(capsys) -> None:
    assert main(["layout"]) == 0
    assert "R robot start: closed to loaded robots" in capsys.readouterr().out

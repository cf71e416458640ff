"""The uavplan command line: solve / generate / plot end to end, and one-line errors for bad input."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from app.cli import main
from models.io import read_instance, read_plan
from models.problem import evaluate, violations

BAD = Path(__file__).parent / "data" / "bad"


@pytest.fixture
def generated(tmp_path) -> Path:
    """One generated N = 300, K = 6 instance file."""
    assert main(["generate", "--targets", "300", "--uavs", "6", "--count", "1", "-o", str(tmp_path)]) == 0
    return next(tmp_path.glob("*.json"))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["random+alns", "random+ortools", "kmeans+alns", "kmeans+ortools", "pyvrp"])
def test_solve_writes_a_feasible_plan_whose_objective_is_evaluate(generated, tmp_path, name):
    """`uavplan solve` writes a feasible plan whose objective equals evaluate()."""
    out = tmp_path / f"{name}.json"
    assert main(["solve", str(generated), "--planner", name, "--time-limit", "1.5", "-o", str(out)]) == 0
    instance, plan = read_instance(generated), read_plan(out)
    assert violations(instance, plan) == []
    assert json.loads(out.read_text())["objective"] == evaluate(instance, plan).objective
    assert plan.wall_s <= 1.5 + 0.5


@pytest.mark.slow
def test_solve_in_a_fresh_process_keeps_its_time_limit(generated, tmp_path):
    """A whole `uavplan solve` process, start-up included, ends within the limit plus a few seconds."""
    start = time.perf_counter()
    result = subprocess.run(
        [sys.executable, "-m", "app.cli", "solve", str(generated), "--planner", "kmeans+ortools",
         "--time-limit", "2", "-o", str(tmp_path / "p.json")],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    # The whole process took 7.0 s (2 s of it planning) under a load average of 7 on 2 cores; a
    # planner that ignored its limit would run far longer than 12 s.
    assert time.perf_counter() - start < 2 + 10
    assert "objective" in result.stdout


@pytest.mark.slow
def test_solve_reads_chao_files(chao_dir, tmp_path):
    """A Chao TOP file is accepted directly and scored by prize alone."""
    path = chao_dir / "instances" / "p2.2.a.txt"
    out = tmp_path / "p.json"
    assert main(["solve", str(path), "--planner", "kmeans+ortools", "--time-limit", "1", "-o", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["objective"] == data["prize"]


@pytest.mark.slow
def test_plot_draws_a_png(generated, tmp_path):
    """`uavplan plot` writes a PNG of a plan."""
    plan, png = tmp_path / "plan.json", tmp_path / "routes.png"
    assert main(["solve", str(generated), "--planner", "kmeans+alns", "--time-limit", "1", "-o", str(plan)]) == 0
    assert main(["plot", str(plan), "--instance", str(generated), "-o", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["solve", str(BAD / "PrizeNegative.json")], "targets[0].prize: must be >= 0, got -1"),
        (["solve", str(BAD / "ChaoPointShort.txt")], "point line 2 needs 'x y score'"),
        (["solve", "does-not-exist.json"], "cannot read"),
        (["solve", str(BAD / "FleetEmpty.json"), "--planner", "nope"], "fleet: expected a non-empty list"),
        (["curves", "no-such-run"], "no-such-run/log.csv: no such training log"),
        (["curves", str(BAD), "--labels", "a,b"], "--labels names 2 runs, but 1 are given"),
        (["bench", "--planners", "mcts+trans:sims=4", "--count", "1"], "bad planner option 'sims=4'"),
        (["bench", "--sizes", "10"], "bench: --planners is required (or name a benchmark"),
        (["bench", "large", "--sizes", "10:1", "--planners", "nope"], "unknown planner 'nope'"),
        (["bench", "large", "--sizes", "10:1", "--count", "0", "--planners", "pyvrp"], "count must be at least 1"),
        (["bench", "service", "--url", "http://127.0.0.1:9", "--targets", "2", "--uavs", "1"], "127.0.0.1:9: "),
        (["bench", "throughput", "--repeats", "0"], "repeats must be at least 1, got 0"),
    ],
    ids=[
        "negative-prize",
        "chao-short-line",
        "missing-file",
        "empty-fleet",
        "no-log",
        "labels",
        "planner-option",
        "bench-no-planners",
        "large-unknown-planner",
        "large-no-missions",
        "service-unreachable",
        "throughput-repeats",
    ],
)
def test_bad_input_is_one_line_and_exit_2(capsys, argv, message):
    """Bad input ends with one `uavplan: error:` line naming the problem, exit status 2, no traceback."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("uavplan: error: ") and message in err and err.count("\n") == 1


def test_unknown_planner_lists_the_known_ones(generated, capsys):
    """An unknown planner name is an error that lists the registered names."""
    assert main(["solve", str(generated), "--planner", "nope"]) == 2
    assert "unknown planner 'nope' (known: " in capsys.readouterr().err


def test_bad_time_limit_is_rejected_by_the_parser(generated):
    """A non-positive time limit is refused before anything runs."""
    with pytest.raises(SystemExit) as info:
        main(["solve", str(generated), "--time-limit", "0"])
    assert info.value.code == 2


@pytest.mark.slow
def test_bench_gives_each_planner_its_own_time_limit(tmp_path):
    """`uavplan bench --planners A@S,B` runs A with S seconds and B with --time-limit, into one table."""
    import csv

    records, table = tmp_path / "runs.csv", tmp_path / "table.md"
    argv = ["bench", "--planners", "kmeans+alns@0.2,random+alns", "--sizes", "12", "--uavs", "2", "--count", "2",
            "--time-limit", "0.4", "--records", str(records), "--markdown", str(table)]  # fmt: skip
    assert main(argv) == 0
    limits = {(row["planner"], float(row["time_limit"])) for row in csv.DictReader(records.open())}
    assert limits == {("kmeans+alns", 0.2), ("random+alns", 0.4)}
    assert "kmeans+alns" in table.read_text() and "random+alns" in table.read_text()


def test_bench_rejects_a_bad_per_planner_limit(capsys):
    """A per-planner time limit that is not a positive number is a one-line error."""
    assert main(["bench", "--planners", "pyvrp@soon", "--sizes", "10", "--count", "1"]) == 2
    assert "--planners: pyvrp@soon: time limit" in capsys.readouterr().err


def test_bench_pairs_may_name_planners_with_options():
    """In --pairs, B starts at the first ':'-part that is not an option (options always hold '=')."""
    from app.cli.args import pair_list as _pairs

    assert _pairs("mcts+trans:simulations=40:kmeans+trans,pyvrp:mcts+trans:value_pomo=true") == [
        ("mcts+trans:simulations=40", "kmeans+trans"),
        ("pyvrp", "mcts+trans:value_pomo=true"),
    ]


@pytest.mark.slow
def test_bench_large_writes_the_tables_and_every_run(tmp_path):
    """`uavplan bench large` scores each run, writes its command, the tables, peak memory, the bound and the runs."""
    import csv

    from models.bench.large import knapsack_bound, missions

    table, records = tmp_path / "large.md", tmp_path / "large.csv"
    argv = ["bench", "large", "--sizes", "20:2", "--count", "1", "--planners", "kmeans+alns@0.2,pyvrp",
            "--time-limit", "0.3", "--pairs", "pyvrp:kmeans+alns",
            "--markdown", str(table), "--records", str(records)]  # fmt: skip
    assert main(argv) == 0
    rows = list(csv.DictReader(records.open()))
    assert [(r["planner"], float(r["time_limit"])) for r in rows] == [("kmeans+alns", 0.2), ("pyvrp", 0.3)]
    assert all(r["feasible"] == "True" and r["set_name"] == "n20-k2" for r in rows)
    text = table.read_text()
    assert text.startswith("Command: `uavplan ") and "bench large --sizes 20:2" in text
    for part in ("### n20-k2 (N = 20, 1 instance)", "pyvrp vs. kmeans+alns", "### Peak memory", "### Upper bound"):
        assert part in text
    bound = knapsack_bound(missions(20, 2, 1)[0])
    assert f"| {bound:.2f} |" in text


def test_bench_large_sizes_must_read_n_colon_k():
    """--sizes of `bench large` is N:K pairs; anything else is refused by the parser."""
    for sizes in ("1000", "1000:20:3", "0:5", "a:b"):
        with pytest.raises(SystemExit) as info:
            main(["bench", "large", "--sizes", sizes, "--planners", "pyvrp"])
        assert info.value.code == 2


def test_bench_throughput_prints_greedy_then_pomo(capsys):
    """`uavplan bench throughput` prints one line per decoding with its rate."""
    assert main(["bench", "throughput", "--targets", "6", "--count", "4", "--repeats", "1", "--threads", "1"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split(":")[0] for line in lines] == ["greedy", "POMO-8"]
    assert all("4 sub-problems of 6 targets" in line and "/s (slowest" in line for line in lines)


def test_bench_chao_takes_file_names_beside_set_names(tmp_path):
    """`--chao p2.2.a,p3` reads the one file and the whole set p3; a name that is neither is refused by name."""
    from app.cli.commands import CliError, _chao_paths

    paths = _chao_paths("p2.2.a,p3")
    assert paths[0].name == "p2.2.a.txt" and len(paths) == 1 + 60
    with pytest.raises(CliError, match=r"'p2\.9\.z' is neither"):
        _chao_paths("p2.9.z")

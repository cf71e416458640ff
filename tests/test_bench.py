"""Spec tests for models.bench.runs (benchmark runs) and models.bench.tables (Tables 2-3, 7-8 and the Chao gaps)."""

from __future__ import annotations

import dataclasses
import math
import os
import re
import time
from pathlib import Path

import numpy as np
import pytest

from models.bench.runs import Record, default_set_name, read_bks, read_records, run, write_csv
from models.bench.tables import chao_table, factorial_table, relative_gap
from models.problem import Plan

# -- fake planners (module level, so they pickle for jobs > 1) -------------------------
ROUTES = {
    # line3, UAV 0 flies T0 out and back: length 2, load 0.5 (usage 0.5, UAV 1 idle).
    "first": ((0,), ()),
    # UAV 0: T0 -> T1 -> depot, length 1 + 1 + 2 = 4; UAV 1: T2, length 2.
    "both": ((0, 1), (2,)),
    # UAV 1: T0 -> T1 -> T2 -> depot, length 2 + sqrt(5) + 1 > range 2.5.
    "overlong": ((), (0, 1, 2)),
    # One route for a fleet of two: cannot be scored.
    "broken": ((0,),),
}


class FakePlanner:
    """Returns a fixed plan (or the empty plan for ``empty``), optionally after a nap."""

    def __init__(self, name: str) -> None:
        self.name = name

    def solve(self, instance, time_limit, seed):
        if self.name == "sleepy":
            time.sleep(0.05)
        if self.name in ("empty", "sleepy"):
            return Plan.empty(instance, self.name)
        return Plan(ROUTES[self.name], self.name)


class LazyPlanner:
    """Pays a one-off 0.2 s "import" on its first solve in the process, like a solver imported inside solve()."""

    imported = False

    def __init__(self, name: str) -> None:
        self.name = name

    def solve(self, instance, time_limit, seed):
        if not LazyPlanner.imported:
            time.sleep(0.2)
            LazyPlanner.imported = True
        return Plan.empty(instance, self.name)


def rec(set_name, instance, planner, objective, tcr=0.5, wall_s=1.0, feasible=True, prize=None, n=10):
    """A record with the fields a table reads; the rest are placeholders."""
    prize = objective if prize is None else prize
    return Record(
        set_name, instance, planner, objective, prize, 0.0, 0.0, round(tcr * n), n, tcr, wall_s, feasible, 1.0
    )


# -- run ---------------------------------------------------------------------------------
def test_run_scores_each_plan_by_eq1(line3):
    """Each record holds the terms of J for the planner's plan on the instance."""
    first, empty = run(["first", "empty"], [line3], time_limit=1.0, seed=0, progress=False, planner_factory=FakePlanner)
    # first: prize 2, distance 2, usage [0.5, 0] -> Psi = 0.0625; J = 2 - 0.02 - 0.00625.
    assert (first.set_name, first.instance, first.planner) == ("line3", "line3", "first")
    assert first.objective == pytest.approx(1.97375)
    assert (first.prize, first.distance, first.balance) == pytest.approx((2.0, 2.0, 0.0625))
    assert (first.served, first.num_targets, first.tcr) == (1, 3, pytest.approx(1 / 3))
    assert first.feasible and first.time_limit == 1.0 and first.wall_s >= 0.0
    assert (empty.objective, empty.served, empty.tcr, empty.feasible) == (0.0, 0, 0.0, True)


def test_run_two_uavs_hand_checked(line3):
    """Two routes: J = 6 - 0.01 * 6 - 0.1 * var([1, 0.5]) = 5.93375, all targets served."""
    (both,) = run(["both"], [line3], time_limit=1.0, seed=0, progress=False, planner_factory=FakePlanner)
    assert both.objective == pytest.approx(5.93375)
    assert (both.served, both.tcr, both.feasible) == (3, 1.0, True)


def test_run_flags_infeasible_plans(line3):
    """A plan that breaks a range is scored but marked infeasible."""
    (rec_,) = run(["overlong"], [line3], time_limit=1.0, seed=0, progress=False, planner_factory=FakePlanner)
    assert not rec_.feasible
    assert rec_.distance == pytest.approx(2 + math.sqrt(5) + 1)


def test_run_unscorable_plan_has_nan_terms(line3):
    """A plan with the wrong number of routes is infeasible with NaN objective, not a crash."""
    (rec_,) = run(["broken"], [line3], time_limit=1.0, seed=0, progress=False, planner_factory=FakePlanner)
    assert not rec_.feasible and math.isnan(rec_.objective) and rec_.served == 0


def test_run_measures_wall_time_of_solve(line3):
    """wall_s is the time spent inside solve()."""
    (rec_,) = run(["sleepy"], [line3], time_limit=1.0, seed=0, progress=False, planner_factory=FakePlanner)
    assert 0.05 <= rec_.wall_s < 1.0


def test_run_warms_up_each_planner_untimed(line3):
    """The first timed run does not pay for imports made inside solve(): a warm-up solve comes first."""
    LazyPlanner.imported = False
    (rec_,) = run(["lazy"], [line3], time_limit=1.0, progress=False, planner_factory=LazyPlanner)
    assert LazyPlanner.imported and rec_.wall_s < 0.1


def test_run_without_warm_up_times_the_first_call(line3):
    """With warm_up=False the first run's wall time includes the one-off cost."""
    LazyPlanner.imported = False
    (rec_,) = run(["lazy"], [line3], time_limit=1.0, progress=False, planner_factory=LazyPlanner, warm_up=False)
    assert rec_.wall_s >= 0.2


def test_run_order_is_instance_major_and_independent_of_jobs(line3):
    """Records come for each instance, each planner, in input order, whatever the number of processes."""
    other = line3.replace(name="line3-b", alpha=0.0)
    instances, names = [line3, other], ["both", "first", "empty"]
    sets = {"line3": "S", "line3-b": "S"}
    serial = run(names, instances, sets, time_limit=1.0, seed=3, jobs=1, progress=False, planner_factory=FakePlanner)
    pooled = run(names, instances, sets, time_limit=1.0, seed=3, jobs=2, progress=False, planner_factory=FakePlanner)
    assert [(r.instance, r.planner) for r in serial] == [(i.name, p) for i in instances for p in names]
    assert [dataclasses.replace(r, wall_s=0.0) for r in pooled] == [dataclasses.replace(r, wall_s=0.0) for r in serial]
    assert {r.set_name for r in serial} == {"S"}


def test_run_rejects_bad_arguments(line3):
    """The time limit must be positive and jobs at least 1."""
    with pytest.raises(ValueError, match="time_limit"):
        run(["empty"], [line3], time_limit=0.0, progress=False, planner_factory=FakePlanner)
    with pytest.raises(ValueError, match="jobs"):
        run(["empty"], [line3], jobs=0, progress=False, planner_factory=FakePlanner)


@pytest.mark.parametrize(
    ("name", "set_name"),
    [("p4.2.j", "p4"), ("p7.4.t", "p7"), ("uniform-n80-k6-s2026-007", "uniform-n80-k6"), ("line3", "line3")],
)
def test_default_set_name(line3, name, set_name):
    """Chao names give their set pS, generated names drop the seed and index, others are their own set."""
    assert default_set_name(line3.replace(name=name)) == set_name


# -- files -------------------------------------------------------------------------------
def test_records_round_trip_through_csv(tmp_path, line3):
    """write_csv then read_records gives back the same records."""
    records = run(["both", "broken"], [line3], time_limit=1.0, progress=False, planner_factory=FakePlanner)
    write_csv(records, tmp_path / "runs.csv")
    back = read_records(tmp_path / "runs.csv")
    assert back[0] == records[0]
    assert back[1].planner == "broken" and math.isnan(back[1].objective) and back[1].feasible is False


def test_write_csv_unions_columns(tmp_path):
    """Rows of different kinds share one CSV; missing cells stay empty."""
    write_csv([{"row": "a", "x": 1}, {"row": "b", "y": 2.5}], tmp_path / "t.csv")
    assert (tmp_path / "t.csv").read_text().splitlines() == ["row,x,y", "a,1,", "b,,2.5"]


def test_read_bks_shared_table(chao_dir):
    """The shared table holds 387 BKS values; p4.2.j is the literature 965, p1.2.a is 0."""
    bks = read_bks(chao_dir / "bks.csv")
    assert len(bks) == 387
    assert (bks["p4.2.j"], bks["p1.2.a"]) == (965.0, 0.0)


def test_read_bks_needs_its_columns(tmp_path):
    """A CSV without the instance and bks columns is rejected."""
    (tmp_path / "b.csv").write_text("name,score\np1.2.a,0\n")
    with pytest.raises(ValueError, match="'instance' and 'bks'"):
        read_bks(tmp_path / "b.csv")


# -- Tables 2-3, 7-8 -----------------------------------------------------------------------
def test_relative_gap_rules():
    """Gap = (best - value) / |best| * 100; 0 when both are 0; NaN when only best is 0."""
    assert relative_gap(11.0, 8.5) == pytest.approx(250 / 11)
    assert relative_gap(-2.0, -3.0) == pytest.approx(50.0)
    assert relative_gap(0.0, 0.0) == 0.0
    assert math.isnan(relative_gap(0.0, -1.0))


def two_planner_records():
    """Set N80: A scores 10 and 12 (mean 11), B 8 and 9 (mean 8.5). Set N100: B best (20 vs A 15)."""
    return [
        rec("N80", "i1", "A", 10.0, tcr=0.5, wall_s=1.0),
        rec("N80", "i1", "B", 8.0, tcr=0.4, wall_s=3.0),
        rec("N80", "i2", "A", 12.0, tcr=0.7, wall_s=2.0),
        rec("N80", "i2", "B", 9.0, tcr=0.6, wall_s=5.0, feasible=False),
        rec("N100", "j1", "A", 15.0, n=100),
        rec("N100", "j1", "B", 20.0, n=100),
    ]


def test_factorial_table_gap_time_tcr_va():
    """Per set: mean Obj, gap to the set's best mean, mean time, TCR %, VA % = 100 - TCR %, feasible count."""
    markdown, rows = factorial_table(two_planner_records())
    methods = {(r["set"], r["planner"]): r for r in rows if r["row"] == "method"}
    a, b = methods["N80", "A"], methods["N80", "B"]
    assert (a["obj"], a["gap_pct"], a["time_s"], a["runs"], a["feasible"]) == (11.0, 0.0, 1.5, 2, 2)
    # B: gap (11 - 8.5) / 11 * 100 = 22.727...; TCR (0.4 + 0.6) / 2 = 50%; VA 50%; 1 of 2 feasible.
    assert b["obj"] == pytest.approx(8.5) and b["gap_pct"] == pytest.approx(22.7272727)
    assert (b["time_s"], b["tcr_pct"], b["va_pct"], b["feasible"]) == (4.0, pytest.approx(50.0), pytest.approx(50.0), 1)
    assert (a["tcr_pct"], a["va_pct"]) == (pytest.approx(60.0), pytest.approx(40.0))
    # The gap is relative to each set's own best: in N100, A trails B by (20 - 15) / 20 = 25%.
    assert methods["N100", "A"]["gap_pct"] == pytest.approx(25.0) and methods["N100", "B"]["gap_pct"] == 0.0
    assert "### N80 (N = 10, 2 instances)" in markdown and "### N100 (N = 100, 1 instance)" in markdown
    assert "| B | 8.50 | 22.73 | 4.00 | 50.0 | 50.0 | 1/2 |" in markdown
    assert "Paired" not in markdown


def test_factorial_table_pairs_wilcoxon_and_ci():
    """A pair gets the Wilcoxon p on paired objectives and each planner's 95% CI (Tables 7-8)."""
    markdown, rows = factorial_table(two_planner_records(), pairs=[("A", "B")])
    pair = next(r for r in rows if r["row"] == "pair" and r["set"] == "N80")
    # Differences [2, 3]: exact two-sided p = 2 * P(W+ = 0) = 2 / 4 = 0.5.
    assert (pair["pairs"], pair["statistic"], pair["p_value"]) == (2, 0.0, pytest.approx(0.5))
    # A: 11 ± 1.96 * sqrt(2) / sqrt(2) = [9.04, 12.96]; B: 8.5 ± 1.96 * 0.7071 / 1.4142 = [7.52, 9.48].
    assert (pair["mean_a"], pair["ci_a_low"], pair["ci_a_high"]) == pytest.approx((11.0, 9.04, 12.96))
    assert (pair["mean_b"], pair["ci_b_low"], pair["ci_b_high"]) == pytest.approx((8.5, 7.52, 9.48))
    assert "| N80 | A vs. B | 2 | 0.5000 | 11.00 [9.04, 12.96] | 8.50 [7.52, 9.48] |" in markdown
    # One pair in N100: a single CI collapses to the mean.
    one = next(r for r in rows if r["row"] == "pair" and r["set"] == "N100")
    assert (one["pairs"], one["ci_a_low"], one["ci_a_high"]) == (1, 15.0, 15.0)


def test_factorial_table_pair_with_missing_planner():
    """A pair naming a planner absent from a set has no pairs and NaN statistics."""
    _, rows = factorial_table(two_planner_records(), pairs=[("A", "C")])
    pair = next(r for r in rows if r["row"] == "pair")
    assert pair["pairs"] == 0 and math.isnan(pair["p_value"])


# -- Chao gap ---------------------------------------------------------------------------------
def chao_records():
    """Planner X on three instances (gaps 20%, 0%, 0%); planner Y beats the BKS of p1.2.b."""
    return [
        rec("p1", "p1.2.b", "X", 12.0),
        rec("p1", "p1.2.a", "X", 0.0),
        rec("p2", "p2.3.c", "X", 20.0),
        rec("p1", "p1.2.b", "Y", 16.0),
        rec("p1", "p9.9.z", "Y", 5.0),
    ]


def test_chao_gap_per_instance_and_by_set():
    """Gap = (bks - prize) / bks * 100 (0 when both are 0), averaged by set and overall."""
    bks = {"p1.2.a": 0.0, "p1.2.b": 15.0, "p2.3.c": 20.0}
    markdown, rows = chao_table(chao_records(), bks)
    gaps = {(r["instance"], r["planner"]): r["gap_pct"] for r in rows if r["row"] == "instance"}
    assert gaps["p1.2.b", "X"] == pytest.approx(20.0)  # (15 - 12) / 15
    assert gaps["p1.2.a", "X"] == 0.0
    assert gaps["p1.2.b", "Y"] == pytest.approx(-100 / 15)  # 16 > 15: a negative gap
    summary = {(r["set"], r["planner"]): r for r in rows if r["row"] == "summary"}
    assert summary["p1", "X"]["mean_gap_pct"] == pytest.approx(10.0)
    assert summary["p2", "X"]["mean_gap_pct"] == 0.0
    assert summary["all", "X"]["mean_gap_pct"] == pytest.approx(20 / 3)
    assert (summary["all", "X"]["matched"], summary["all", "X"]["max_gap_pct"]) == (2, pytest.approx(20.0))
    assert "| p1 | X | 2 | 10.00 | 20.00 | 1 | 2/2 | 1.00 |" in markdown
    # Instances come in natural order, p1.2.a before p1.2.b.
    assert [r["instance"] for r in rows if r["row"] == "instance" and r["planner"] == "X"] == [
        "p1.2.a",
        "p1.2.b",
        "p2.3.c",
    ]


def test_chao_summary_without_the_suspect_rows():
    """Suspect instances (BKS in doubt) that ran get an overall row without them; the others stay as they were."""
    bks = {"p1.2.a": 0.0, "p1.2.b": 15.0, "p2.3.c": 20.0}
    markdown, rows = chao_table(chao_records(), bks, suspect={"p1.2.b", "p7.4.t"})
    summary = {(r["set"], r["planner"]): r for r in rows if r["row"] == "summary"}
    apart = summary["all but suspect", "X"]
    assert (apart["instances"], apart["matched"], apart["max_gap_pct"]) == (2, 2, 0.0)  # p1.2.b's 20 % left out
    assert summary["all", "X"]["instances"] == 3 and summary["all", "X"]["max_gap_pct"] == pytest.approx(20.0)
    assert "all but suspect: without the 1 instance(s) whose BKS is in doubt: p1.2.b" in markdown
    _, rows = chao_table(chao_records(), bks, suspect={"p7.4.t"})  # none of them ran: no such row
    assert not [r for r in rows if r.get("set") == "all but suspect"]


def test_shipped_suspect_rows(chao_dir):
    """benchmarks/top_chao/suspect.csv names the three rows of issue 26 and the three with published evidence."""
    from models.bench.runs import read_suspect

    assert read_suspect(chao_dir / "suspect.csv") == {"p1.3.h", "p5.3.e", "p5.3.f", "p1.3.o", "p2.3.h", "p6.4.k"}
    assert read_suspect(chao_dir / "absent.csv") == frozenset()


def test_chao_notes_prize_above_bks_and_missing_bks():
    """A prize above the BKS and an instance without a BKS are both noted."""
    markdown, _ = chao_table(chao_records(), {"p1.2.a": 0.0, "p1.2.b": 15.0, "p2.3.c": 20.0})
    assert "p1.2.b: Y prize 16 > BKS 15 (feasible)" in markdown
    assert "no BKS for 1 instance(s), left out of the means: p9.9.z" in markdown


def test_pool_workers_run_one_thread(monkeypatch):
    """The pool initializer pins BLAS/OpenMP and torch to one thread (restored afterwards)."""
    import torch

    from models.bench.runs import one_thread_per_worker

    for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        monkeypatch.delenv(name, raising=False)
    before = torch.get_num_threads()
    try:
        one_thread_per_worker()
        assert torch.get_num_threads() == 1 and os.environ["OMP_NUM_THREADS"] == "1"
    finally:
        torch.set_num_threads(before)


# -- uavplan bench large: missions, fresh-process runs, the bound ----------------------------
def test_knapsack_bound_hand_checked(line3):
    """The bound takes targets by prize / demand, the last one fractionally, up to the fleet's total capacity."""
    from models.bench.large import knapsack_bound

    # line3: prize / demand = 4, 6, 1 -> T1 (q 0.5), T0 (q 0.5), T2 (q 1.0); total capacity 3.
    # T1 and T0 fit (prize 5, load 1), then 2 of T2's demand of 1 would fit: all of it, prize 6.
    assert knapsack_bound(line3) == pytest.approx(6.0)
    # Capacity 0.75 in all: T1 whole (3), then 0.25 / 0.5 of T0 (1): 4.
    assert knapsack_bound(line3.replace(capacity=[0.5, 0.25])) == pytest.approx(4.0)
    # No target fits whole: a 0.2 / 0.5 fraction of T1's prize of 3.
    assert knapsack_bound(line3.replace(capacity=[0.1, 0.1])) == pytest.approx(1.2)


def test_knapsack_bound_is_above_every_plan(line3):
    """No plan's objective exceeds the bound (here: the best of every feasible plan of line3 tried)."""
    from models.bench.large import knapsack_bound
    from models.problem import evaluate

    plans = [Plan(routes, "x") for routes in (ROUTES["first"], ROUTES["both"], ((1,), (0,)), ((0, 1), ()))]
    assert max(evaluate(line3, plan).objective for plan in plans) < knapsack_bound(line3)


def test_large_missions_move_the_depot_and_do_not_depend_on_count():
    """Mission i has its depot at a seeded random point (every UAV based there) whatever the count."""
    from models.bench.large import missions, set_name

    two, three = missions(20, 2, 2, seed=5), missions(20, 2, 3, seed=5)
    assert [m.name for m in two] == [m.name for m in three[:2]]
    for a, b in zip(two, three, strict=False):
        np.testing.assert_array_equal(a.depot, b.depot)
        np.testing.assert_array_equal(a.xy, b.xy)
        np.testing.assert_array_equal(a.start, np.tile(a.depot, (2, 1)))
    assert not np.allclose(two[0].depot, [0.5, 0.5]) and not np.allclose(two[0].depot, two[1].depot)
    assert set_name(two[0]) == "n20-k2"


def test_large_missions_of_a_regime_keep_the_depot_and_name_their_set():
    """A regime's large missions have the paper mission's depot and are reported as <regime>-n<N>-k<K>."""
    from models.bench.large import missions, set_name

    paper, light, clustered = (missions(20, 2, 1, seed=5, regime=r)[0] for r in ("paper", "light", "clustered"))
    np.testing.assert_array_equal(light.depot, paper.depot)
    np.testing.assert_allclose(light.demand, paper.demand / 10)
    assert (set_name(light), set_name(clustered)) == ("light-n20-k2", "clustered-n20-k2")


@pytest.mark.slow
def test_large_run_measures_each_planner_in_a_fresh_process():
    """Each run is scored by Eq. (1) in the caller, with the peak memory of its own process, mission-major."""
    from models.bench.large import knapsack_bound, missions, report, run

    seen = []
    measured, bounds = run({"kmeans+alns": 0.3, "random+alns": 0.2}, [(15, 2)], 2, seed=3, on_run=seen.append)
    assert seen == measured
    assert [(m.record.instance[-3:], m.record.planner) for m in measured] == [
        ("000", "kmeans+alns"), ("000", "random+alns"), ("001", "kmeans+alns"), ("001", "random+alns"),
    ]  # fmt: skip
    instances = missions(15, 2, 2, seed=3)
    assert bounds == {i.name: knapsack_bound(i) for i in instances}
    for m in measured:
        assert m.record.feasible and m.record.set_name == "n15-k2"
        assert m.record.objective <= bounds[m.record.instance]
        assert m.peak_mib > 10 and m.worker_peak_mib >= 0
    assert measured[1].record.time_limit == 0.2
    markdown = report(measured, bounds, [("kmeans+alns", "random+alns")])
    assert "### Peak memory (max over missions)" in markdown and "kmeans+alns vs. random+alns" in markdown
    mean_bound = np.mean(list(bounds.values()))
    assert "| n15-k2 | kmeans+alns |" in markdown and f"| {mean_bound:.2f} |" in markdown


def test_large_run_rejects_bad_arguments():
    """No missions or no planners are errors, not empty tables."""
    from models.bench.large import measure, missions, run

    with pytest.raises(ValueError, match="count must be at least 1"):
        run({"pyvrp": 1.0}, [(10, 1)], 0)
    with pytest.raises(ValueError, match="planners must name at least one planner"):
        run({}, [(10, 1)], 1)
    with pytest.raises(ValueError, match="time_limit must be positive"):
        measure("pyvrp", missions(10, 1, 1)[0], 0.0, 0)


# -- uavplan bench throughput -----------------------------------------------------------------
def test_router_throughput_times_greedy_then_pomo():
    """Each decoding is timed `repeats` times on `count` sub-problems; POMO-8 scores at least greedy."""
    import torch

    from models.bench.throughput import router_throughput

    before = torch.get_num_threads()
    greedy, pomo = router_throughput(targets=8, count=6, repeats=2, threads=1)
    assert torch.get_num_threads() == before  # restored
    assert (greedy.decoding, pomo.decoding) == ("greedy", "POMO-8")
    assert len(greedy.walls_s) == 2 and greedy.rate(greedy.median_s) == pytest.approx(6 / greedy.median_s)
    assert pomo.mean_objective >= greedy.mean_objective - 1e-9  # best of 8 symmetric rollouts, greedy among them
    assert greedy.line().startswith("greedy: 6 sub-problems of 8 targets, median ")
    with pytest.raises(ValueError, match="repeats must be at least 1, got 0"):
        router_throughput(repeats=0)


# -- scripts/ ---------------------------------------------------------------------------------
SCRIPTS = sorted((Path(__file__).resolve().parents[1] / "scripts").glob("*"))


@pytest.mark.parametrize("path", [p for p in SCRIPTS if p.name != "__init__.py"], ids=lambda p: p.name)
def test_scripts_hold_no_machine_paths_or_path_edits(path):
    """A script names no absolute machine path (/work, /tmp, /home) and never edits sys.path."""
    text = path.read_text()
    assert "sys.path" not in text
    assert not re.search(r"[\"'\s(=](/work|/tmp|/home)/", text), "absolute machine path"
    if path.suffix == ".py":
        assert f"python -m scripts.{path.stem}" in text, "the docstring gives the invocation"


PY_SCRIPTS = [p for p in SCRIPTS if p.suffix == ".py" and p.stem != "__init__"]


@pytest.mark.parametrize("path", PY_SCRIPTS, ids=lambda p: p.stem)
def test_scripts_import_as_modules(path):
    """Every Python script imports as ``scripts.NAME`` (what it uses still exists) and has a ``main``."""
    import importlib

    module = importlib.import_module(f"scripts.{path.stem}")
    assert callable(module.main)


def test_chao_summary_against_the_proved_values():
    """A proved value below the BKS (the optimum of a row whose reference is wrong) gives an overall
    row with that instance's gap taken to it; a proved value at or above the BKS changes nothing."""
    bks = {"p1.2.a": 0.0, "p1.2.b": 15.0, "p2.3.c": 20.0}
    markdown, rows = chao_table(chao_records(), bks, proved={"p1.2.b": 12.0, "p2.3.c": 20.0})
    summary = {(r["set"], r["planner"]): r for r in rows if r["row"] == "summary"}
    fixed = summary["all, proved values", "X"]
    assert (fixed["instances"], fixed["matched"], fixed["max_gap_pct"]) == (3, 3, 0.0)  # 12 of 12 on p1.2.b
    assert summary["all", "X"]["max_gap_pct"] == pytest.approx(20.0)  # the BKS rows stay as they were
    assert "all, proved values: gaps to the proved value where it is below the BKS: p1.2.b 12" in markdown
    _, rows = chao_table(chao_records(), bks, proved={"p2.3.c": 25.0})
    assert not [r for r in rows if r.get("set") == "all, proved values"]


def test_shipped_proved_values(chao_dir):
    """benchmarks/top_chao/suspect.csv carries the value proved for each of its six rows."""
    from models.bench.runs import read_proved

    proved = read_proved(chao_dir / "suspect.csv")
    assert proved == {"p1.3.h": 70, "p1.3.o": 205, "p2.3.h": 165, "p5.3.e": 95, "p5.3.f": 110, "p6.4.k": 528}
    assert read_proved(chao_dir / "absent.csv") == {}

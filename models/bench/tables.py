"""Result tables from benchmark records (see :mod:`models.bench.runs`).

* :func:`factorial_table`: the paper's Tables 2-3 (Obj., Gap, Time per method
  and scale) with the task completion rate and the virtual-agent share of
  Table 6, and the paired comparisons of Tables 7-8 (Wilcoxon p-value, 95% CI).
* :func:`chao_table`: gap to the best known solution on the Chao TOP benchmark.
* :func:`toptw_table`: gap to the optimum or best known prize on the TOPTW files, with the runs an
  independent re-timer found wrong.

Each returns ``(markdown, rows)``: a report in Markdown and the same numbers
as a list of flat dicts (for :func:`models.bench.runs.write_csv`); every row has a
``row`` key naming its kind. Records only need the attributes of
:class:`models.bench.runs.Record`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Collection, Iterable, Mapping, Sequence

import numpy as np

from ..problem import TOLERANCE
from .stats import mean_ci95, wilcoxon_pair

__all__ = ["bks_gap", "chao_table", "factorial_table", "markdown_table", "relative_gap", "toptw_table"]


def relative_gap(best: float, value: float) -> float:
    """Gap of ``value`` to ``best`` in percent: ``(best - value) / |best| * 100`` (Table 2).

    Zero when both are zero; NaN when only ``best`` is zero (undefined).
    """
    if best == 0:
        return 0.0 if value == 0 else math.nan
    return (best - value) / abs(best) * 100.0


def bks_gap(prize: float, bks: float) -> float:
    """Gap of a prize to the best known solution in percent: ``(bks - prize) / bks * 100``.

    Zero when both are zero; NaN when only ``bks`` is zero (undefined).
    """
    return relative_gap(bks, prize)


# -- formatting --------------------------------------------------------------------
def _ordered(values: Iterable) -> list:
    """The distinct values in order of first appearance."""
    return list(dict.fromkeys(values))


def _natural(text: str) -> list:
    """Sort key that puts ``p2`` before ``p10``."""
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", text)]


def _num(value: float, digits: int = 2) -> str:
    return "–" if not math.isfinite(value) else f"{value:.{digits}f}"


def _pvalue(p: float) -> str:
    if not math.isfinite(p):
        return "–"
    return f"{p:.2e}" if p < 1e-3 else f"{p:.4f}"


def markdown_table(header: Sequence[str], lines: Iterable[Sequence[str]], text_columns: int = 1) -> str:
    """A Markdown table, the first ``text_columns`` columns left-aligned and the rest right-aligned."""
    rule = [":---"] * text_columns + ["---:"] * (len(header) - text_columns)
    return "\n".join("| " + " | ".join(cells) + " |" for cells in [header, rule, *lines])


# -- Tables 2-3 and 6-8 ------------------------------------------------------------
def _method_row(set_name: str, planner: str, runs: list) -> dict:
    objective = np.array([r.objective for r in runs], dtype=float)
    tcr = np.array([r.tcr for r in runs], dtype=float)
    mean, low, high = mean_ci95(objective)
    return {
        "row": "method",
        "set": set_name,
        "planner": planner,
        "runs": len(runs),
        "obj": mean,
        "obj_ci_low": low,
        "obj_ci_high": high,
        "gap_pct": math.nan,  # filled in once the set's best is known
        "time_s": float(np.mean([r.wall_s for r in runs])),
        "tcr_pct": float(tcr.mean() * 100.0),
        "va_pct": float((1.0 - tcr).mean() * 100.0),
        "feasible": sum(bool(r.feasible) for r in runs),
    }


def _pair_row(set_name: str, a: str, b: str, runs: list) -> dict:
    obj_a = {r.instance: r.objective for r in runs if r.planner == a and math.isfinite(r.objective)}
    obj_b = {r.instance: r.objective for r in runs if r.planner == b and math.isfinite(r.objective)}
    common = [name for name in obj_a if name in obj_b]
    row = {"row": "pair", "set": set_name, "planner_a": a, "planner_b": b, "pairs": len(common)}
    if not common:
        nan = math.nan
        return row | dict.fromkeys(
            ["statistic", "p_value", "mean_a", "ci_a_low", "ci_a_high", "mean_b", "ci_b_low", "ci_b_high"], nan
        )
    x, y = [obj_a[name] for name in common], [obj_b[name] for name in common]
    statistic, p_value = wilcoxon_pair(x, y)
    (mean_a, a_low, a_high), (mean_b, b_low, b_high) = mean_ci95(x), mean_ci95(y)
    return row | {
        "statistic": statistic,
        "p_value": p_value,
        "mean_a": mean_a,
        "ci_a_low": a_low,
        "ci_a_high": a_high,
        "mean_b": mean_b,
        "ci_b_low": b_low,
        "ci_b_high": b_high,
    }


def factorial_table(records: Iterable, pairs: Sequence[tuple[str, str]] = ()) -> tuple[str, list[dict]]:
    """Per-set comparison of planners in the form of the paper's Tables 2-3.

    For each set (in order of first appearance) and each planner: Obj (mean
    objective J over all runs, Eq. (1)), Gap % to the best planner's mean in
    that set (:func:`relative_gap`), Time (mean wall seconds), TCR % (mean
    task completion rate), VA % (mean share of targets left to the virtual
    agent, 1 - TCR, as in Table 6) and Feasible (feasible runs / runs).

    For each pair ``(a, b)`` and each set: the Wilcoxon signed-rank p-value on
    the per-instance objectives both planners scored (Table 7) and each
    one's mean objective with its 95% CI over those instances (Table 8).

    Returns
    -------
    markdown : str
        One table per set, then the paired comparisons.
    rows : list of dict
        ``row="method"`` rows (set, planner, runs, obj, obj_ci_low,
        obj_ci_high, gap_pct, time_s, tcr_pct, va_pct, feasible) and
        ``row="pair"`` rows (set, planner_a, planner_b, pairs, statistic,
        p_value, mean_a, ci_a_low, ci_a_high, mean_b, ci_b_low, ci_b_high).
    """
    records = list(records)
    rows: list[dict] = []
    blocks: list[str] = []
    sets = _ordered(r.set_name for r in records)
    for set_name in sets:
        runs = [r for r in records if r.set_name == set_name]
        planners = _ordered(r.planner for r in runs)
        methods = [_method_row(set_name, p, [r for r in runs if r.planner == p]) for p in planners]
        scored = [row["obj"] for row in methods if math.isfinite(row["obj"])]
        best = max(scored) if scored else math.nan
        for row in methods:
            row["gap_pct"] = relative_gap(best, row["obj"]) if scored else math.nan
        rows.extend(methods)
        sizes = sorted({r.num_targets for r in runs})
        size = f"N = {sizes[0]}" if len(sizes) == 1 else f"N = {sizes[0]}..{sizes[-1]}"
        count = len({r.instance for r in runs})
        lines = [
            [
                row["planner"],
                _num(row["obj"]),
                _num(row["gap_pct"]),
                _num(row["time_s"]),
                _num(row["tcr_pct"], 1),
                _num(row["va_pct"], 1),
                f"{row['feasible']}/{row['runs']}",
            ]
            for row in methods
        ]
        header = ["Method", "Obj", "Gap %", "Time (s)", "TCR %", "VA %", "Feasible"]
        plural = "" if count == 1 else "s"
        blocks.append(f"### {set_name} ({size}, {count} instance{plural})\n\n" + markdown_table(header, lines))
    if pairs:
        pair_rows = [_pair_row(s, a, b, [r for r in records if r.set_name == s]) for a, b in pairs for s in sets]
        rows.extend(pair_rows)
        lines = [
            [
                row["set"],
                f"{row['planner_a']} vs. {row['planner_b']}",
                str(row["pairs"]),
                _pvalue(row["p_value"]),
                f"{_num(row['mean_a'])} [{_num(row['ci_a_low'])}, {_num(row['ci_a_high'])}]",
                f"{_num(row['mean_b'])} [{_num(row['ci_b_low'])}, {_num(row['ci_b_high'])}]",
            ]
            for row in pair_rows
        ]
        header = ["Set", "Comparison", "Pairs", "p-value", "Mean Obj A [95% CI]", "Mean Obj B [95% CI]"]
        title = "### Paired comparisons (Wilcoxon signed-rank test, two-sided; 95% CI by normal approximation)"
        blocks.append(f"{title}\n\n" + markdown_table(header, lines, text_columns=2))
    return "\n\n".join(blocks) + "\n", rows


# -- Chao TOP benchmark ------------------------------------------------------------
#: The set of the summary row without the suspect instances.
_SUSPECT_APART = "all but suspect"
#: The set of the summary row whose gaps are taken to a proved value where it is below the BKS.
_PROVED = "all, proved values"


def _gap_summary(runs: list[dict]) -> dict:
    """The mean and largest finite ``gap_pct`` of ``runs`` (NaN when none is finite) and how many
    runs matched their reference (gap <= ``TOLERANCE``): the gap columns of every summary row."""
    gaps = np.array([row["gap_pct"] for row in runs], dtype=float)
    gaps = gaps[np.isfinite(gaps)]
    return {
        "mean_gap_pct": float(gaps.mean()) if gaps.size else math.nan,
        "max_gap_pct": float(gaps.max()) if gaps.size else math.nan,
        "matched": int((gaps <= TOLERANCE).sum()),
    }


def _chao_summary(set_name: str, planner: str, runs: list[dict]) -> dict:
    return {
        "row": "summary",
        "set": set_name,
        "planner": planner,
        "instances": len(runs),
        **_gap_summary(runs),
        "feasible": sum(bool(row["feasible"]) for row in runs),
        "time_s": float(np.mean([row["wall_s"] for row in runs])),
    }


def chao_table(
    records: Iterable,
    bks: Mapping[str, float],
    suspect: Collection[str] = (),
    proved: Mapping[str, float] | None = None,
) -> tuple[str, list[dict]]:
    """Gap to the best known solution (BKS) on the Chao TOP benchmark.

    Each run's gap is ``(bks - prize) / bks * 100`` (:func:`bks_gap`; 0 when
    both are 0). The summary gives, per set (``p1``..``p7``, from the records'
    ``set_name``) and overall, each planner's mean and largest gap, how many
    instances it matched (prize >= BKS), and its feasible runs and mean time;
    with ``suspect`` instances (BKS values in doubt) that ran, also overall
    without them (set ``"all but suspect"``); with ``proved`` values (an optimum or an upper bound
    proved for an instance, :mod:`models.bench.top_bound`) below the BKS of instances that ran, also
    overall with those instances' gaps taken to the proved value (set ``"all, proved values"``).
    The notes list runs without a BKS (left out of the means), infeasible
    runs, and prizes above the BKS (a newer BKS matched, if feasible).

    Returns
    -------
    markdown : str
        The summary, the per-instance table and the notes.
    rows : list of dict
        ``row="instance"`` rows (set, instance, planner, prize, bks, gap_pct,
        feasible, wall_s) and ``row="summary"`` rows (set, planner, instances,
        mean_gap_pct, max_gap_pct, matched, feasible, time_s; set ``"all"``
        for the overall line, ``"all but suspect"`` for the one without ``suspect``).
    """
    records = list(records)
    planners = _ordered(r.planner for r in records)
    order = {name: i for i, name in enumerate(planners)}
    records.sort(key=lambda r: (_natural(r.instance), order[r.planner]))
    notes: list[str] = []
    runs = []
    for r in records:
        best = float(bks.get(r.instance, math.nan))
        gap = bks_gap(r.prize, best) if math.isfinite(best) else math.nan
        if r.prize > best + TOLERANCE:
            feasible = "feasible" if r.feasible else "INFEASIBLE"
            notes.append(f"{r.instance}: {r.planner} prize {r.prize:g} > BKS {best:g} ({feasible})")
        runs.append(
            {
                "row": "instance",
                "set": r.set_name,
                "instance": r.instance,
                "planner": r.planner,
                "prize": r.prize,
                "bks": best,
                "gap_pct": gap,
                "feasible": bool(r.feasible),
                "wall_s": r.wall_s,
            }
        )
    missing = _ordered(row["instance"] for row in runs if not math.isfinite(row["bks"]))
    if missing:
        notes.append(f"no BKS for {len(missing)} instance(s), left out of the means: {', '.join(missing[:10])}")
    infeasible = [f"{row['instance']} ({row['planner']})" for row in runs if not row["feasible"]]
    if infeasible:
        notes.append(f"{len(infeasible)} infeasible run(s): {', '.join(infeasible[:10])}")
    sets = sorted(_ordered(row["set"] for row in runs), key=_natural)
    groups = {
        (s, p): [row for row in runs if row["planner"] == p and (s == "all" or row["set"] == s)]
        for s in [*sets, "all"]
        for p in planners
    }
    ran = sorted({row["instance"] for row in runs} & set(suspect), key=_natural)  # suspect instances that ran
    if ran:
        for p in planners:
            groups[_SUSPECT_APART, p] = [row for row in groups["all", p] if row["instance"] not in suspect]
    below = {i: v for i, v in (proved or {}).items() if v < bks.get(i, math.inf)}
    corrected = sorted({row["instance"] for row in runs} & set(below), key=_natural)
    if corrected:
        for p in planners:
            groups[_PROVED, p] = [
                {**row, "gap_pct": bks_gap(row["prize"], below[row["instance"]])} if row["instance"] in below else row
                for row in groups["all", p]
            ]
    summary = [_chao_summary(s, p, group) for (s, p), group in groups.items() if group]
    header = ["Set", "Planner", "Instances", "Mean gap %", "Max gap %", "BKS matched", "Feasible", "Time (s)"]
    lines = [
        [
            row["set"],
            row["planner"],
            str(row["instances"]),
            _num(row["mean_gap_pct"]),
            _num(row["max_gap_pct"]),
            str(row["matched"]),
            f"{row['feasible']}/{row['instances']}",
            _num(row["time_s"]),
        ]
        for row in summary
    ]
    blocks = ["### Gap to best known solution, by set\n\n" + markdown_table(header, lines, text_columns=2)]
    by_instance: dict[str, dict] = {}
    for row in runs:
        by_instance.setdefault(row["instance"], {"bks": row["bks"]})[row["planner"]] = row
    header = ["Instance", "BKS", *[f"{p} {col}" for p in planners for col in ("prize", "gap %")]]
    lines = []
    for name, cells in by_instance.items():
        line = [name, _num(cells["bks"], 0)]
        for p in planners:
            run = cells.get(p)
            line += [_num(run["prize"], 0), _num(run["gap_pct"])] if run else ["", ""]
        lines.append(line)
    blocks.append("### Per instance\n\n" + markdown_table(header, lines))
    if ran:
        notes.append(f"{_SUSPECT_APART}: without the {len(ran)} instance(s) whose BKS is in doubt: {', '.join(ran)}")
    if corrected:
        values = ", ".join(f"{i} {below[i]:g}" for i in corrected)
        notes.append(f"{_PROVED}: gaps to the proved value where it is below the BKS: {values}")
    if notes:
        blocks.append("### Notes\n\n" + "\n".join(f"- {note}" for note in notes))
    return "\n\n".join(blocks) + "\n", [*runs, *summary]


# -- TOPTW benchmark ---------------------------------------------------------------
def toptw_table(runs: Iterable, reference: Mapping[tuple[str, int], float]) -> tuple[str, list[dict]]:
    """The TOPTW table: per set (``c1``, ``r1``, ``rc1``, ...), vehicles M and planner, the mean and
    largest gap to the reference prize (the optimum or best known of ``(instance, M)``, when
    ``reference`` has it), the mean prize, the runs :func:`models.bench.toptw_runs.retime` found wrong and
    the mean time, and on how many instances the planner's prize was the best of the run's planners;
    then each instance. Runs need ``record`` (a :class:`models.bench.runs.Record`),
    ``uavs`` and ``retimed`` (:class:`models.bench.toptw_runs.Run`).

    Returns
    -------
    markdown : str
        The summary, the per-instance table and notes (re-timer findings, prizes above a reference).
    rows : list of dict
        ``row="instance"`` rows (set, instance, uavs, planner, prize, reference, gap_pct, retimed,
        feasible, wall_s) and ``row="summary"`` rows (set, uavs, planner, instances, mean_gap_pct,
        max_gap_pct, matched, best_of_run, mean_prize, retimed_bad, feasible, time_s; set ``"all"``
        overall).
    """
    runs = list(runs)
    planners = _ordered(run.record.planner for run in runs)
    order = {name: i for i, name in enumerate(planners)}
    runs.sort(key=lambda run: (run.uavs, _natural(run.record.instance), order[run.record.planner]))
    rows, notes = [], []
    for run in runs:
        r = run.record
        best = float(reference.get((r.instance, run.uavs), math.nan))
        if r.prize > best + TOLERANCE:
            notes.append(f"{r.instance} (M = {run.uavs}): {r.planner} prize {r.prize:g} > reference {best:g}")
        for problem in run.retimed[:2]:
            notes.append(f"{r.instance} (M = {run.uavs}) {r.planner}: {problem}")
        rows.append(
            {
                "row": "instance",
                "set": r.set_name,
                "instance": r.instance,
                "uavs": run.uavs,
                "planner": r.planner,
                "prize": r.prize,
                "reference": best,
                "gap_pct": bks_gap(r.prize, best) if math.isfinite(best) else math.nan,
                "retimed": len(run.retimed),
                "feasible": bool(r.feasible),
                "wall_s": r.wall_s,
            }
        )
    top: dict[tuple[str, int], float] = {}  # the best prize of any planner of this run, per instance
    for row in rows:
        key = (row["instance"], row["uavs"])
        top[key] = max(top.get(key, -math.inf), row["prize"])
    keys = _ordered((row["set"], row["uavs"]) for row in rows)
    keys = sorted(keys, key=lambda key: (key[1], _natural(key[0]))) + [("all", m) for m in _ordered(k[1] for k in keys)]
    summary = []
    for set_name, m in keys:
        for planner in planners:
            group = [
                row
                for row in rows
                if row["planner"] == planner and row["uavs"] == m and set_name in ("all", row["set"])
            ]
            if not group:
                continue
            summary.append(
                {
                    "row": "summary",
                    "set": set_name,
                    "uavs": m,
                    "planner": planner,
                    "instances": len(group),
                    **_gap_summary(group),
                    "best_of_run": sum(row["prize"] >= top[(row["instance"], m)] - TOLERANCE for row in group),
                    "mean_prize": float(np.mean([row["prize"] for row in group])),
                    "retimed_bad": sum(row["retimed"] > 0 for row in group),
                    "feasible": sum(row["feasible"] for row in group),
                    "time_s": float(np.mean([row["wall_s"] for row in group])),
                }
            )
    header = ["Set", "M", "Planner", "Instances", "Mean gap %", "Max gap %", "Matched", "Best of run", "Mean prize",
              "Re-timed violations", "Feasible", "Time (s)"]  # fmt: skip
    lines = [
        [
            row["set"],
            str(row["uavs"]),
            row["planner"],
            str(row["instances"]),
            _num(row["mean_gap_pct"]),
            _num(row["max_gap_pct"]),
            str(row["matched"]) if math.isfinite(row["mean_gap_pct"]) else "–",
            str(row["best_of_run"]),
            _num(row["mean_prize"], 1),
            str(row["retimed_bad"]),
            f"{row['feasible']}/{row['instances']}",
            _num(row["time_s"]),
        ]
        for row in summary
    ]
    blocks = ["### Gap to the reference prize, by set\n\n" + markdown_table(header, lines, text_columns=3)]
    cells: dict[tuple[str, int], dict] = {}
    for row in rows:
        cells.setdefault((row["instance"], row["uavs"]), {"reference": row["reference"]})[row["planner"]] = row
    header = ["Instance", "M", "Reference", *[f"{p} {col}" for p in planners for col in ("prize", "gap %")]]
    lines = []
    for (name, m), found in cells.items():
        line = [name, str(m), _num(found["reference"], 0)]
        for p in planners:
            cell = found.get(p)
            line += [_num(cell["prize"], 0), _num(cell["gap_pct"])] if cell else ["", ""]
        lines.append(line)
    blocks.append("### Per instance\n\n" + markdown_table(header, lines, text_columns=2))
    if notes:
        blocks.append("### Notes\n\n" + "\n".join(f"- {note}" for note in notes))
    return "\n\n".join(blocks) + "\n", [*rows, *summary]

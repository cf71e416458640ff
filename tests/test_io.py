"""File formats (docs/formats.md): round trips, the Chao reader and clear errors for bad files."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from models.io import (
    FormatError,
    instance_from_dict,
    read_chao,
    read_instance,
    read_plan,
    write_instance,
    write_plan,
)
from models.problem import Plan, evaluate

BAD = Path(__file__).parent / "data" / "bad"


def test_instance_json_round_trip(line3, tmp_path):
    """Writing then reading an instance gives back the same numbers."""
    path = tmp_path / "line3.json"
    write_instance(line3, path)
    back = read_instance(path)
    for field in ("depot", "xy", "prize", "demand", "capacity", "range", "start", "end"):
        np.testing.assert_array_equal(getattr(back, field), getattr(line3, field))
    assert (back.alpha, back.beta) == (line3.alpha, line3.beta)


def test_plan_json_objective_equals_evaluate(line3, tmp_path):
    """The plan file's objective and terms are evaluate()'s, and the routes read back unchanged."""
    plan = Plan(((0, 1), (2,)), planner="hand", wall_s=0.5)
    path = tmp_path / "plan.json"
    write_plan(line3, plan, path)
    data = json.loads(path.read_text())
    ev = evaluate(line3, plan)
    assert data["objective"] == ev.objective == pytest.approx(5.93375)
    assert (data["prize"], data["distance"], data["balance"], data["served"]) == (ev.prize, ev.distance, ev.balance, 3)
    assert read_plan(path) == plan


def test_optional_fields_default():
    """start/end default to the depot, alpha/beta to 0.01/0.1, demand to 0 and prize to 1."""
    inst = instance_from_dict({"depot": [1, 2], "targets": [{"xy": [0, 0]}], "fleet": [{"capacity": 3, "range": 4}]})
    np.testing.assert_array_equal(inst.start, [[1, 2]])
    np.testing.assert_array_equal(inst.end, [[1, 2]])
    assert (inst.alpha, inst.beta, inst.prize[0], inst.demand[0]) == (0.01, 0.1, 1.0, 0.0)


def test_null_capacity_is_unbounded(tmp_path):
    """capacity null means unbounded, and round-trips as null."""
    inst = instance_from_dict({"depot": [0, 0], "targets": [], "fleet": [{"capacity": None, "range": 4}]})
    assert math.isinf(inst.capacity[0])
    write_instance(inst, tmp_path / "i.json")
    assert json.loads((tmp_path / "i.json").read_text())["fleet"][0]["capacity"] is None


def test_chao_file_read_as_specified(chao_dir):
    """Chao p4.2.j: 100 points -> 98 targets in file order; start = first, end = last point; range = tmax."""
    inst = read_chao(chao_dir / "instances" / "p4.2.j.txt")
    lines = (chao_dir / "instances" / "p4.2.j.txt").read_text().split("\n")
    first, second = (list(map(float, lines[i].split())) for i in (3, 4))
    assert inst.num_targets == 98 and inst.num_uavs == 2
    np.testing.assert_array_equal(inst.range, [70.0, 70.0])
    np.testing.assert_array_equal(inst.start[0], first[:2])
    np.testing.assert_array_equal(inst.xy[0], second[:2])
    assert inst.prize[0] == second[2]
    assert (inst.alpha, inst.beta) == (0.0, 0.0) and np.isinf(inst.capacity).all() and (inst.demand == 0).all()
    assert not np.array_equal(inst.start[0], inst.end[0])


def test_every_chao_file_reads(chao_dir):
    """All 387 Chao files read without error."""
    paths = sorted((chao_dir / "instances").glob("*.txt"))
    assert len(paths) == 387
    for path in paths:
        read_instance(path)


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("TruncatedJson.json", "not valid JSON"),
        ("DepotMissing.json", "depot: missing required field"),
        ("DepotNotAPoint.json", "depot: expected a point [x, y], got [0]"),
        ("FleetEmpty.json", "fleet: expected a non-empty list of UAVs"),
        ("PrizeNegative.json", "targets[0].prize: must be >= 0, got -1"),
        ("DemandNotANumber.json", 'targets[0].demand: expected a number, got "heavy"'),
        ("RangeMissing.json", "fleet[0].range: missing required field"),
        ("CapacityZero.json", "fleet[0].capacity: must be > 0 (null for unbounded)"),
        ("TargetUnknownField.json", "targets[0]: unknown field(s) weight"),
        ("ChaoTooFewPoints.txt", "header says n 4 points but the file has 3"),
        ("ChaoTmaxNotANumber.txt", "header tmax: 'five' is not a number"),
        ("ChaoHeaderMissingTmax.txt", "header line '0 0 0' should read 'tmax <value>'"),
        ("ChaoPointShort.txt", "point line 2 needs 'x y score', got '1 1'"),
    ],
)
def test_bad_files_rejected_with_a_clear_message(name, message):
    """Each defective file raises FormatError naming the file, the field and the problem, on one line."""
    with pytest.raises(FormatError) as info:
        read_instance(BAD / name)
    text = str(info.value)
    assert message in text and name in text and "\n" not in text


def test_missing_file_is_a_format_error(tmp_path):
    """A path that does not exist gives a one-line error, not a traceback."""
    with pytest.raises(FormatError, match="cannot read"):
        read_instance(tmp_path / "nope.json")

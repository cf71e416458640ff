#!/usr/bin/env bash
# The large-mission tables of docs/bench/large.md, one `uavplan bench large` run after the other
# (about 45 minutes on 2 cores). Run on a quiet machine: the comparison is at equal wall time.
#
#   scripts/bench_large.sh [OUT_DIR]     (default docs/bench)
#
# Environment: UAVPLAN (default .venv/bin/uavplan); UAVPLAN_LOCK=FILE runs each table under
# `flock FILE` (a machine shared with other benchmarks).
set -euo pipefail
cd "$(dirname "$0")/.."
UAVPLAN=${UAVPLAN:-.venv/bin/uavplan}
out=${1:-docs/bench}
run() {  # NAME ARGS...: one table as Markdown + per-run records
    local name=$1
    shift
    ${UAVPLAN_LOCK:+flock "$UAVPLAN_LOCK"} "$UAVPLAN" bench large "$@" \
        --markdown "$out/$name.md" --records "$out/${name}_records.csv"
}
three=pyvrp,decompose,decompose:workers=2
pairs=decompose:pyvrp,decompose:workers=2:pyvrp
run large_n3000_30s --sizes 3000:40 --count 5 --planners $three --time-limit 30 --pairs $pairs
run large_n1000_10s --sizes 1000:20 --count 5 --planners $three --time-limit 10 --pairs $pairs
run large_n1000_30s --sizes 1000:20 --count 5 --planners $three --time-limit 30 --pairs $pairs
run large_threshold_10s --sizes 300:6,500:10 --count 5 --planners pyvrp,decompose --time-limit 10 --pairs decompose:pyvrp
run large_n5000_60s --sizes 5000:50 --count 3 --planners $three --time-limit 60 --pairs $pairs
run large_n10000_60s --sizes 10000:100 --count 2 --planners $three --time-limit 60 --pairs $pairs

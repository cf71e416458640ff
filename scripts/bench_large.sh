#!/usr/bin/env bash
# The large-mission tables of docs/benchmarks.md ("Large missions"), one run at a time under the CPU lock.
# Usage: scripts/bench_large.sh [out-folder]   (default docs/bench; about 45 minutes on 2 cores)
set -euo pipefail
out=${1:-docs/bench}
run() { flock /tmp/uavplan-cpu.lock .venv/bin/python scripts/bench_large.py "$@"; }
three=pyvrp,decompose,decompose:workers=2
pairs=decompose:pyvrp,decompose:workers=2:pyvrp
run --sizes 3000:40 --count 5 --planners $three --time-limit 30 --pairs $pairs --out "$out/large_n3000_30s"
run --sizes 1000:20 --count 5 --planners $three --time-limit 10 --pairs $pairs --out "$out/large_n1000_10s"
run --sizes 1000:20 --count 5 --planners $three --time-limit 30 --pairs $pairs --out "$out/large_n1000_30s"
run --sizes 300:6,500:10 --count 5 --planners pyvrp,decompose --time-limit 10 --pairs decompose:pyvrp \
  --out "$out/large_threshold_10s"
run --sizes 5000:50 --count 3 --planners $three --time-limit 60 --pairs $pairs --out "$out/large_n5000_60s"
run --sizes 10000:100 --count 2 --planners $three --time-limit 60 --pairs $pairs --out "$out/large_n10000_60s"

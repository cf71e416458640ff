#!/usr/bin/env bash
# The learned planners' benchmarks of docs/bench/router.md, docs/bench/learned.md and docs/bench/large.md, one after
# the other (about 75 minutes on 2 cores): the router on K = 1, kmeans+trans with and without multiple starts on
# K = 6, the K = 6 table with the plain (`:polish=0`) forms beside the defaults (and N = 80 / 100 on 20 missions, and
# mcts+trans with sampled final routes), K = 9 zero-shot, the MCTS simulation-count sweep, the N = 300 ablation and
# mcts+trans on N = 1000 / 3000. Run on a quiet machine: the time-limited planners share the cores.
#
#   scripts/bench_learned.sh [STEP...]     (default: all steps; names: k1 starts k6 k6small samples k9 sweep ablation large)
#
# Environment: UAVPLAN (default .venv/bin/uavplan); UAVPLAN_LOCK=FILE runs each table under `flock FILE`.
set -euo pipefail
cd "$(dirname "$0")/.."
UAVPLAN=${UAVPLAN:-.venv/bin/uavplan}
OUT=docs/bench
steps=("$@")
[[ ${#steps[@]} -gt 0 ]] || steps=(k1 starts k6 k6small samples k9 sweep ablation large)
bench() {  # NAME ARGS...: one table as Markdown + CSV (+ per-run records)
    local name=$1
    shift
    ${UAVPLAN_LOCK:+flock "$UAVPLAN_LOCK"} "$UAVPLAN" bench "$@" --seed 2026 --jobs 2 \
        --markdown "$OUT/$name.md" --csv "$OUT/$name.csv" --records "$OUT/${name}_records.csv"
}
for step in "${steps[@]}"; do
    case $step in
    k1) bench router_k1 --planners kmeans+trans,kmeans+trans:starts=1,kmeans+trans-greedy,kmeans+trans-greedy:starts=16,kmeans+trans:samples=4096@2,kmeans+ortools@1,pyvrp@2 \
        --sizes 20,40,60 --uavs 1 --count 20 --time-limit 1 \
        --pairs kmeans+trans:pyvrp,kmeans+trans:kmeans+trans:starts=1,kmeans+trans:samples=4096:pyvrp,kmeans+trans:kmeans+ortools ;;
    starts) bench router_starts_k6 --planners kmeans+trans,kmeans+trans:starts=1,kmeans+trans:samples=4096,kmeans+trans:polish=0.5,kmeans+alns \
        --sizes 80,100,200,300 --uavs 6 --count 10 --time-limit 3 \
        --pairs kmeans+trans:kmeans+alns,kmeans+trans:kmeans+trans:starts=1,kmeans+trans:samples=4096:kmeans+alns ;;
    k6) bench learned_k6 --planners mcts+trans@10,mcts+trans:polish=0@10,pyvrp@10,greedy+trans,greedy+trans:polish=0,insertion+trans,kmeans+trans,kmeans+trans:samples=4096,kmeans+trans:polish=0.5,random+trans,kmeans+alns \
        --sizes 80,100,200,300 --uavs 6 --count 10 --time-limit 3 \
        --pairs mcts+trans:kmeans+trans,mcts+trans:random+trans,mcts+trans:greedy+trans,mcts+trans:insertion+trans,mcts+trans:pyvrp,kmeans+trans:kmeans+alns,kmeans+trans:samples=4096:kmeans+alns,mcts+trans:mcts+trans:polish=0,greedy+trans:greedy+trans:polish=0,greedy+trans:mcts+trans:polish=0 ;;
    k6small) bench learned_k6_small20 --planners mcts+trans@10,kmeans+trans,greedy+trans --sizes 80,100 --uavs 6 \
        --count 20 --time-limit 3 --pairs mcts+trans:kmeans+trans,mcts+trans:greedy+trans ;;
    samples) bench mcts_samples --planners mcts+trans@10,mcts+trans:samples=4096@10,kmeans+trans --sizes 80,100,200,300 \
        --uavs 6 --count 10 --time-limit 3 --pairs mcts+trans:samples=4096:mcts+trans,mcts+trans:samples=4096:kmeans+trans ;;
    k9) bench learned_k9 --planners mcts+trans@10,pyvrp@10,greedy+trans,insertion+trans,kmeans+trans --sizes 80,100,200,300 \
        --uavs 9 --count 10 --time-limit 3 --pairs mcts+trans:kmeans+trans,mcts+trans:pyvrp ;;
    sweep) bench mcts_sweep --planners mcts+trans:simulations=10,mcts+trans:simulations=40,mcts+trans,mcts+trans:simulations=160,mcts+trans:value_pomo=false \
        --sizes 100,300 --uavs 6 --count 4 --time-limit 30 --pairs mcts+trans:mcts+trans:value_pomo=false ;;
    ablation) bench ablation_n300 --planners mcts+trans,mcts+trans-nocurr,mcts+trans-nova,mcts+trans-greedy,mcts+trans:range_slack=false,mcts+trans:capacity_slack=false:range_slack=false,greedy+trans \
        --sizes 300 --uavs 6 --count 10 --time-limit 10 \
        --pairs mcts+trans:mcts+trans-nocurr,mcts+trans:mcts+trans-nova,mcts+trans:mcts+trans-greedy,mcts+trans:mcts+trans:range_slack=false,mcts+trans:mcts+trans:capacity_slack=false:range_slack=false ;;
    large) ${UAVPLAN_LOCK:+flock "$UAVPLAN_LOCK"} "$UAVPLAN" bench large --sizes 1000:20,3000:40 --count 3 \
        --planners kmeans+trans,mcts+trans --time-limit 30 --pairs mcts+trans:kmeans+trans \
        --markdown "$OUT/mcts_large_30s.md" --records "$OUT/mcts_large_30s_records.csv" ;;
    *) echo "unknown step '$step' (k1 k6 k6small samples k9 sweep ablation large)" >&2; exit 2 ;;
    esac
done

"""The ``uavplan`` command line: a thin edge over the planning core.

Every sub-command turns bad input into a one-line ``uavplan: error: ...``
message and exit status 2, never a traceback.

The parser and :func:`main` are here; the sub-commands in :mod:`app.cli.commands`, the
argument types in :mod:`app.cli.args`, the load tester and the service benchmark beside them.
"""

from __future__ import annotations

import argparse
import sys

from app.cli.args import REGIME_HELP, REGIME_NAMES, CliError, int_list, name_list, pair_list, positive_float, size_list
from app.cli.commands import (
    cmd_bench,
    cmd_bench_bound,
    cmd_bench_large,
    cmd_bench_service,
    cmd_bench_throughput,
    cmd_curves,
    cmd_demo,
    cmd_export,
    cmd_generate,
    cmd_loadtest,
    cmd_planners,
    cmd_plot,
    cmd_serve,
    cmd_solve,
    cmd_teacher,
    cmd_train,
    cmd_worker,
)

__all__ = ["main"]


def _bench_kinds(bench: argparse.ArgumentParser) -> None:
    """``uavplan bench KIND``: the benchmarks that are not planners side by side on one set."""
    kinds = bench.add_subparsers(dest="kind", metavar="[KIND]", title="KIND (optional)")
    p = kinds.add_parser(
        "large",
        help="large missions (depot at a random point), one fresh process per run: J, time, peak memory, bound",
    )
    p.add_argument("--sizes", type=size_list, required=True, help="N:K,N:K (targets:UAVs), e.g. 1000:20,3000:40")
    p.add_argument("--count", type=int, default=5, help="missions per size (default 5)")
    p.add_argument(
        "--planners", type=name_list, required=True, help="as for bench: NAME or NAME@SECONDS, comma-separated"
    )
    p.add_argument("--time-limit", type=positive_float, default=10.0, help="seconds per run without @S (default 10)")
    p.add_argument("--seed", type=int, default=2026, help="mission and planner seed (default 2026)")
    p.add_argument("--regime", choices=REGIME_NAMES, default="paper", help=REGIME_HELP)
    p.add_argument("--pairs", type=pair_list, default=[], help="Wilcoxon pairs A:B,C:D")
    p.add_argument("--markdown", help="write the tables as Markdown here")
    p.add_argument("--records", help="write every run as CSV here (rewritten after each run)")
    p.set_defaults(func=cmd_bench_large)

    p = kinds.add_parser(
        "service", help="POST /plan of one large generated mission to a running service; routes checked on WGS84"
    )
    p.add_argument("--url", default="http://127.0.0.1:8000", help="the service (default http://127.0.0.1:8000)")
    p.add_argument("--targets", type=int, default=5000, help="targets (default 5000)")
    p.add_argument("--uavs", type=int, default=50, help="UAVs (default 50)")
    p.add_argument("--budget", type=positive_float, default=60.0, help="time_budget_s (default 60)")
    p.add_argument("--seed", type=int, default=0, help="mission seed (default 0)")
    p.add_argument("--planner", default=None, help="planner to request (default: the service's)")
    p.add_argument("--key", default="", help="client key (Authorization: Bearer), when the service has keys")
    p.set_defaults(func=cmd_bench_service)

    p = kinds.add_parser(
        "bound",
        help="a proven upper bound on the prize of Chao files (column generation, CP-SAT pricing) against bks.csv",
    )
    p.add_argument("--chao", required=True, help="as for bench: folder, files, set names or file names (p1.3.o)")
    p.add_argument("--time-limit", type=positive_float, default=60.0, help="seconds per file (default 60)")
    p.add_argument("--workers", type=int, default=2, help="CP-SAT search workers of the pricing (default 2)")
    p.add_argument(
        "--warm-start",
        default="auto@3",
        help="NAME@SECONDS: a planner whose plan joins the routes, so the best plan found is at least its "
        "(default auto@3; none: no plan)",
    )
    p.add_argument("--bks", help="reference values (default benchmarks/top_chao/bks.csv)")
    p.add_argument("--markdown", help="write the table as Markdown here")
    p.set_defaults(func=cmd_bench_bound)

    p = kinds.add_parser("throughput", help="batched inference rate of the learned router (greedy and POMO-8), CPU")
    p.add_argument("--targets", type=int, default=40, help="targets per single-UAV sub-problem (default 40)")
    p.add_argument("--count", type=int, default=512, help="sub-problems per batched call (default 512)")
    p.add_argument("--repeats", type=int, default=5, help="timed calls per decoding (default 5)")
    p.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    p.add_argument("--weights", default=None, help="router weights (default weights/router.pt)")
    p.set_defaults(func=cmd_bench_throughput)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="uavplan", description="Mission planner for heterogeneous UAV fleets.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("solve", help="plan one instance (instance JSON, a Chao TOP or a TOPTW file)")
    p.add_argument("instance", help="instance JSON (.json), Chao TOP or TOPTW file (.txt; told apart by content)")
    p.add_argument(
        "--uavs", type=int, default=None, help="fleet size of a TOPTW file (default 1) or a Chao file (default its m)"
    )
    p.add_argument(
        "--planner",
        default="auto",
        help="planner name (see `uavplan planners`; default auto: insertion then pyvrp for small missions, "
        "decompose or pyvrp for large ones); NAME:key=value:... sets its options",
    )
    p.add_argument("--time-limit", type=positive_float, default=10.0, help="seconds (default 10)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("-o", "--output", help="write the plan JSON here")
    p.set_defaults(func=cmd_solve)

    p = sub.add_parser("generate", help="generate instances by the paper's Section 5.1 (or a regime: --regime)")
    p.add_argument("--targets", type=int, default=100, help="N targets (default 100)")
    p.add_argument("--uavs", type=int, default=6, help="K UAVs (default 6)")
    p.add_argument("--count", type=int, default=100, help="instances (default 100, the paper's protocol)")
    p.add_argument("--seed", type=int, default=2026, help="seed (default 2026, the paper's)")
    p.add_argument("--distribution", choices=("uniform", "clustered"), default="uniform")
    p.add_argument("--regime", choices=REGIME_NAMES, default="paper", help=REGIME_HELP)
    p.add_argument("-o", "--output", required=True, help="folder for the instance JSON files")
    p.set_defaults(func=cmd_generate)

    p = sub.add_parser(
        "bench",
        help="compare planners (the paper's Tables 2-3, or Chao gaps); "
        "bench large | service | throughput | bound: the others",
        description="Without KIND: planners on generated sets or Chao files. "
        "With KIND (large, service, throughput, bound): that benchmark; "
        "`uavplan bench KIND --help` lists its options.",
    )
    p.add_argument(
        "--planners",
        type=name_list,
        help="(required without KIND) comma-separated planner names, each NAME or NAME@SECONDS; "
        "NAME:key=value:... sets options",
    )
    p.add_argument("--sizes", type=int_list, default=[80, 100, 200, 300], help="N values (default 80,100,200,300)")
    p.add_argument("--uavs", type=int, default=None, help="K (default 6); with --toptw: M vehicles (default 1)")
    p.add_argument("--count", type=int, default=100, help="instances per size (default 100)")
    p.add_argument("--seed", type=int, default=2026, help="instance and planner seed (default 2026)")
    p.add_argument("--distribution", choices=("uniform", "clustered"), default="uniform")
    p.add_argument(
        "--chao",
        help="Chao files instead: folder, files, set names (p4,p7) or file names (p4.2.d) of benchmarks/top_chao",
    )
    p.add_argument(
        "--toptw",
        nargs="?",
        const="c1,r1,rc1",
        help="TOPTW files instead (windows, Tmax): folder, files, set names (c1,r1,rc1: the default) or file "
        "names (c101) of benchmarks/toptw; every plan re-timed from the file alone",
    )
    p.add_argument(
        "--bks",
        help="reference values for --chao (default benchmarks/top_chao/bks.csv; a suspect.csv beside it lists "
        "the rows in doubt, summarised apart as well, and their proved values, summarised against them) or for "
        "--toptw (instance,uavs,prize; default "
        "benchmarks/toptw/opt_m1.csv)",
    )
    p.add_argument(
        "--time-limit", type=positive_float, default=3.0, help="seconds per run of planners without @S (default 3)"
    )
    p.add_argument("--jobs", type=int, default=1, help="parallel processes (default 1)")
    p.add_argument("--pairs", type=pair_list, default=[], help="Wilcoxon pairs A:B,C:D")
    p.add_argument("--markdown", help="write the table as Markdown here")
    p.add_argument("--csv", help="write the table as CSV here")
    p.add_argument("--records", help="write every run as CSV here")
    p.set_defaults(func=cmd_bench)
    _bench_kinds(p)

    p = sub.add_parser("plot", help="draw a plan's routes as PNG")
    p.add_argument("plan", help="plan JSON")
    p.add_argument("--instance", required=True, help="the instance the plan is for")
    p.add_argument("-o", "--output", default="routes.png", help="PNG path (default routes.png)")
    p.set_defaults(func=cmd_plot)

    p = sub.add_parser("curves", help="plot validation curves of training runs as PNG (the paper's Figure 9)")
    p.add_argument("runs", nargs="+", help="run folders (or their log.csv)")
    p.add_argument("--labels", help="comma-separated legend labels, one per run (default: folder names)")
    p.add_argument("-o", "--output", default="curves.png", help="PNG path (default curves.png)")
    p.set_defaults(func=cmd_curves)

    p = sub.add_parser(
        "train", help="train a learned model (router: Transformer routing policy, POMO; cact: allocator, C-ACT)"
    )
    p.add_argument("model", choices=("router", "cact"), help="which model to train")
    p.add_argument(
        "--config", default=None, help="training config JSON, may extend another (default configs/<model>.json)"
    )
    p.add_argument("--out", default=None, help="run folder: checkpoints, log.csv (default out/<model>_run)")
    p.add_argument("--no-resume", action="store_true", help="start afresh even if the run folder has a checkpoint")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser(
        "teacher", help="teacher tours for supervised router training: sub-problems solved by PyVRP (.npz shards)"
    )
    p.add_argument("--out", required=True, help="data set folder: shard-*.npz and manifest.json (resumed if present)")
    p.add_argument("--size", type=int, required=True, help="sub-problems in the set")
    p.add_argument("--config", default="configs/router.json", help="router config whose 'data' is the generator")
    p.add_argument("--targets", type=int_list, default=[10, 80], help="LOW,HIGH target count (default 10,80)")
    p.add_argument("--seed", type=int, default=1, help="sub-problem i draws from seed [SEED, i] (default 1)")
    p.add_argument("--iterations", type=int, default=500, help="PyVRP iterations per sub-problem (default 500)")
    p.add_argument("--time-cap", type=positive_float, default=30.0, help="seconds cap per sub-problem (default 30)")
    p.add_argument("--shard-size", type=int, default=1000, help="sub-problems per shard (default 1000)")
    p.add_argument("--workers", type=int, default=1, help="solver processes (default 1)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_teacher)

    p = sub.add_parser(
        "export",
        help="write a training run's checkpoint as shipped weights + manifest (router | cact), or a mission's "
        "flight files (MISSION --format plan|waypoints|kml|gpx)",
    )
    p.add_argument(
        "model",
        metavar="router|cact|MISSION",
        help="router, or cact (the allocator of a C-ACT run); with --format: a mission JSON as GET "
        "/missions/{id} answers it (request and summary)",
    )
    p.add_argument(
        "--format",
        choices=("plan", "waypoints", "kml", "gpx"),
        help="write the mission's flight files: plan / waypoints one per UAV that flies, kml / gpx one file",
    )
    p.add_argument("-o", "--output", default=".", help="with --format: folder for the files (default .)")
    p.add_argument("--uav", help="with --format plan|waypoints: only this UAV")
    p.add_argument("--run", help="run folder (default out/<model>_run)")
    p.add_argument("--weights", help="weights file (default weights/router.pt or weights/allocator.pt)")
    p.add_argument("--router-weights", help="cact only: also write the run's Phase III router here")
    p.add_argument("--latest", action="store_true", help="the latest checkpoint instead of the best one")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("planners", help="list planner names")
    p.set_defaults(func=cmd_planners)

    p = sub.add_parser("demo", help="generate an instance, plan it, write the plan and a plot")
    p.add_argument("--planner", default="kmeans+ortools")
    p.add_argument("--time-limit", type=positive_float, default=5.0)
    p.add_argument("-o", "--output", default="demo", help="output folder (default demo/)")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("serve", help="serve the web API (uvicorn), with an embedded planning worker")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8000, help="port (default 8000)")
    p.add_argument("--no-worker", action="store_true", help="no embedded worker: run `uavplan worker` processes")
    p.add_argument("--log-level", default="info", help="uvicorn log level (default info)")
    p.set_defaults(func=cmd_serve)

    p = sub.add_parser("worker", help="run planning workers against $DATABASE_URL (here or on other machines)")
    p.add_argument("--processes", type=int, default=1, help="worker processes (default 1)")
    p.set_defaults(func=cmd_worker)

    p = sub.add_parser(
        "loadtest",
        help="send a burst of concurrent POST /plan (20 targets, 3 UAVs) to a running service and report",
    )
    p.add_argument("--url", default="http://127.0.0.1:8000", help="the service (default http://127.0.0.1:8000)")
    p.add_argument("--count", type=int, default=500, help="concurrent requests (default 500)")
    p.add_argument("--budget", type=positive_float, default=1.0, help="time_budget_s of each mission (default 1)")
    p.add_argument("--wait-share", type=float, default=0.5, help="share of requests with wait=true (default 0.5)")
    p.add_argument("--key", default="", help="client key (Authorization: Bearer), when the service has keys")
    p.add_argument("--json", default="", help="also write the figures to this JSON file")
    p.set_defaults(func=cmd_loadtest)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status."""
    parser = _parser()
    args = parser.parse_args(argv)
    args.command_line = " ".join(sys.argv[1:] if argv is None else argv)  # for the header of bench tables
    from models.io import FormatError

    try:
        args.func(args)
    except (CliError, FormatError, ValueError, OSError) as exc:
        message = exc.args[0] if isinstance(exc, CliError | FormatError | ValueError) and exc.args else str(exc)
        print(f"uavplan: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("uavplan: interrupted", file=sys.stderr)
        return 130
    return 0

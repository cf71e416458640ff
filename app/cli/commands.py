"""The sub-commands of ``uavplan``: one ``cmd_NAME(args)`` each, heavy imports inside."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.cli.args import CHAO_DIR, TOPTW_DIR, CliError, name_list, positive_float

__all__ = [
    "cmd_bench",
    "cmd_bench_large",
    "cmd_bench_service",
    "cmd_bench_throughput",
    "cmd_bench_toptw",
    "cmd_curves",
    "cmd_demo",
    "cmd_export",
    "cmd_generate",
    "cmd_loadtest",
    "cmd_planners",
    "cmd_plot",
    "cmd_serve",
    "cmd_solve",
    "cmd_teacher",
    "cmd_train",
    "cmd_worker",
]


# -- sub-commands ----------------------------------------------------------------
def cmd_solve(args) -> None:
    from models.io import read_instance, write_plan
    from models.planners import get_planner
    from models.problem import evaluate, violations

    instance = read_instance(args.instance, args.uavs)
    planner = _planner(get_planner, args.planner)
    plan = planner.solve(instance, args.time_limit, args.seed)
    problems = violations(instance, plan)
    if problems:  # a planner bug: say so loudly rather than write a bad plan
        raise CliError(f"planner {args.planner} returned an infeasible plan: {problems[0]}")
    ev = evaluate(instance, plan)
    if args.output:
        write_plan(instance, plan, args.output)
    print(
        f"{instance.name or args.instance}: {args.planner} objective {ev.objective:.4f} prize {ev.prize:.4f} "
        f"distance {ev.distance:.4f} balance {ev.balance:.5f} served {ev.served}/{instance.num_targets} "
        f"in {plan.wall_s:.2f} s" + (f" -> {args.output}" if args.output else "")
    )


def _planner(get_planner, name):
    try:
        return get_planner(name)
    except (KeyError, ValueError) as exc:
        raise CliError(exc.args[0]) from None


def cmd_generate(args) -> None:
    from models.generate import REGIMES, generate_set, regime_config
    from models.io import write_instance

    config = regime_config(args.regime, num_targets=args.targets, num_uavs=args.uavs, distribution=args.distribution)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    label = "" if set(REGIMES[args.regime]) <= {"distribution"} else args.regime
    if label and config.distribution == "clustered":
        label += "-clustered"  # e.g. light demands on clustered targets
    for instance in generate_set(config, args.count, args.seed, label):
        write_instance(instance, out / f"{instance.name}.json")
    print(f"wrote {args.count} instances to {out}/")


def _benchmark_paths(spec: str, find, flag: str, what: str) -> list[Path]:
    """Benchmark files from a comma list of folders, files or names that ``find(name)`` resolves in the
    repository's benchmark folder; a name it does not know is a CliError naming ``flag``."""
    paths: list[Path] = []
    for item in name_list(spec):
        path = Path(item)
        if path.is_dir():
            paths += sorted(path.glob("*.txt"))
        elif path.is_file():
            paths.append(path)
        elif found := find(item):
            paths += found
        else:
            raise CliError(f"{flag}: '{item}' is neither a file, a folder nor {what}")
    return paths


def _chao_paths(spec: str) -> list[Path]:
    """Chao files from a folder, a file, set names (p4,p7) or file names (p4.2.d) of benchmarks/top_chao."""

    def find(item: str) -> list[Path]:
        folder = CHAO_DIR / "instances"
        return sorted(folder.glob(f"{item}.*.txt")) or sorted(folder.glob(f"{item}.txt"))

    return _benchmark_paths(spec, find, "--chao", "a Chao set (p1..p7) or file name (p4.2.d)")


def _toptw_paths(spec: str) -> list[Path]:
    """TOPTW files from a folder, a file, set names (c1, r1, rc1) or file names (c101) of benchmarks/toptw."""

    def find(item: str) -> list[Path]:
        folder = TOPTW_DIR / "instances"
        return sorted(folder.glob(f"{item}.txt")) or sorted(folder.glob(f"{item}[0-9][0-9].txt"))

    return _benchmark_paths(spec, find, "--toptw", "a TOPTW set (c1, r1, rc1) or a file name")


def cmd_bench_toptw(args, limits: dict[str, float]) -> None:
    from models.bench import toptw_runs
    from models.bench.runs import write_csv
    from models.bench.tables import toptw_table
    from models.toptw import read_reference

    uavs = 1 if args.uavs is None else args.uavs
    if uavs < 1:
        raise CliError("--uavs must be at least 1")
    if args.jobs != 1:
        raise CliError("--toptw runs in this process, one run at a time: leave out --jobs")
    reference = read_reference(Path(args.bks) if args.bks else TOPTW_DIR / "opt_m1.csv")
    runs = toptw_runs.run(limits, _toptw_paths(args.toptw), uavs, args.seed)
    markdown, rows = toptw_table(runs, reference)
    print(markdown)
    if args.markdown:
        Path(args.markdown).write_text(f"Command: `uavplan {args.command_line}`\n\n" + markdown + "\n")
    if args.csv:
        write_csv(rows, args.csv)
    if args.records:
        write_csv(
            [{**run.record.__dict__, "uavs": run.uavs, "retimed": len(run.retimed)} for run in runs], args.records
        )


def _planner_limits(items: list[str], default: float, flag: str = "--planners") -> dict[str, float]:
    """Planner name -> its own time limit (``NAME@SECONDS``), else ``default``; unknown names are errors."""
    from models.planners import get_planner

    limits = {}
    for item in items:
        name, _, seconds = item.partition("@")
        try:
            limits[name] = positive_float(seconds) if seconds else default
        except argparse.ArgumentTypeError as exc:
            raise CliError(f"{flag}: {item}: time limit {exc}") from None
        _planner(get_planner, name)
    return limits


def cmd_bench(args) -> None:
    from models.bench import runs, tables
    from models.generate import GeneratorConfig, generate_set
    from models.io import read_instance

    if not args.planners:
        raise CliError(
            "bench: --planners is required (or name a benchmark: uavplan bench {large,service,throughput,bound})"
        )
    limits = _planner_limits(args.planners, args.time_limit)
    if args.toptw:
        if args.chao:
            raise CliError("bench: give --chao or --toptw, not both")
        cmd_bench_toptw(args, limits)
        return
    if args.uavs is None:
        args.uavs = 6
    instances, set_of = [], {}
    if args.chao:
        for path in _chao_paths(args.chao):
            instance = read_instance(path)
            instances.append(instance)
            set_of[instance.name] = instance.name.split(".")[0]
    else:
        for n in args.sizes:
            config = GeneratorConfig(num_targets=n, num_uavs=args.uavs, distribution=args.distribution)
            for instance in generate_set(config, args.count, args.seed):
                instances.append(instance)
                set_of[instance.name] = f"{args.distribution}-n{n}-k{args.uavs}"
    records = []
    for limit in dict.fromkeys(limits.values()):  # one run per distinct time limit, in order
        names = [name for name, own in limits.items() if own == limit]
        records += runs.run(names, instances, set_of, limit, args.seed, jobs=args.jobs)
    if args.chao:
        bks_path = Path(args.bks) if args.bks else CHAO_DIR / "bks.csv"
        # The rows in doubt beside the BKS table (benchmarks/top_chao/suspect.csv), if there are any.
        suspect = runs.read_suspect(bks_path.parent / "suspect.csv")
        proved = runs.read_proved(bks_path.parent / "suspect.csv")  # optima proved by `bench bound`
        markdown, rows = tables.chao_table(records, runs.read_bks(bks_path), suspect, proved)
    else:
        markdown, rows = tables.factorial_table(records, args.pairs)
    header = f"Command: `uavplan {args.command_line}`\n\n"
    print(markdown)
    if args.markdown:
        Path(args.markdown).write_text(header + markdown + "\n")
    if args.csv:
        runs.write_csv(rows, args.csv)
    if args.records:
        runs.write_csv([r.__dict__ for r in records], args.records)


def cmd_bench_bound(args) -> None:
    from models.bench.runs import read_bks
    from models.bench.top_bound import prize_upper_bound
    from models.io import read_instance

    if args.workers < 1:
        raise CliError("--workers must be at least 1")
    bks_path = Path(args.bks) if args.bks else CHAO_DIR / "bks.csv"
    bks = read_bks(bks_path) if bks_path.is_file() else {}
    head = "| instance | reference | upper bound | best plan found | status | seconds | verdict |"
    lines = [head, "|" + " --- |" * 7]
    planner, warm_s = None, 0.0
    if args.warm_start != "none":
        from models.planners import get_planner

        ((name, warm_s),) = _planner_limits([args.warm_start], 3.0, "--warm-start").items()  # NAME@SECONDS, checked
        planner = get_planner(name)
    for path in _chao_paths(args.chao):
        instance = read_instance(path)
        routes = planner.solve(instance, warm_s, 0).routes if planner is not None else ()
        try:
            result = prize_upper_bound(instance, args.time_limit, args.workers, routes)
        except ValueError as exc:
            raise CliError(f"{path}: {exc}") from None
        print(result.line(), flush=True)
        reference = bks.get(instance.name)
        if reference is None:
            verdict = "no reference"
        elif reference > result.bound + 1e-9:
            verdict = "reference above the bound: no plan reaches it"
        elif result.proved_optimal and reference == result.bound:
            verdict = "reference is the optimum"
        else:
            verdict = "reference within the bound"
        shown = "–" if reference is None else f"{reference:g}"
        lines.append(
            f"| {instance.name} | {shown} | {result.bound:g} | {result.best:g} | {result.status} | "
            f"{result.wall_s:.1f} | {verdict} |"
        )
    markdown = "\n".join(lines)
    print(markdown)
    if args.markdown:
        Path(args.markdown).write_text(f"Command: `uavplan {args.command_line}`\n\n" + markdown + "\n")


def cmd_bench_large(args) -> None:
    from models.bench import large, runs

    limits = _planner_limits(args.planners, args.time_limit)
    records = []

    def progress(run: large.Measured) -> None:
        r = run.record
        print(
            f"{r.instance} {r.planner}: J = {r.objective:.2f} in {r.wall_s:.2f} s, feasible {r.feasible}, "
            f"peak {run.peak_mib:.0f} MiB (+ worker {run.worker_peak_mib:.0f} MiB)",
            flush=True,
        )
        records.append(r)
        if args.records:  # written after every run: a long benchmark keeps what it measured
            runs.write_csv(records, args.records)

    measured, bounds = large.run(limits, args.sizes, args.count, args.seed, on_run=progress, regime=args.regime)
    markdown = large.report(measured, bounds, args.pairs)
    print(markdown)
    if args.markdown:
        Path(args.markdown).write_text(f"Command: `uavplan {args.command_line}`\n\n" + markdown)


def cmd_bench_service(args) -> None:
    import httpx

    from app.cli.bench_service import generated_mission, plan_and_check

    body = generated_mission(args.targets, args.uavs, args.budget, args.seed, args.planner)
    headers = {"Authorization": f"Bearer {args.key}"} if args.key else None
    with httpx.Client(base_url=args.url, headers=headers, timeout=args.budget + 60) as client:
        try:
            found = plan_and_check(client, body)
        except httpx.HTTPError as exc:
            raise CliError(f"{args.url}: {exc}") from None
    print("\n".join(found.lines()))
    if found.status != "done":
        raise CliError(f"the mission ended {found.status!r} (HTTP {found.http_status})")


def cmd_bench_throughput(args) -> None:
    from models.bench.throughput import router_throughput

    for result in router_throughput(args.targets, args.count, args.repeats, args.threads, args.weights):
        print(result.line())


def cmd_plot(args) -> None:
    from models.bench.plot import plot_plan
    from models.io import read_instance, read_plan
    from models.problem import evaluate

    instance = read_instance(args.instance)
    plan = read_plan(args.plan)
    evaluate(instance, plan)  # raises a clear error when the plan does not fit the instance
    plot_plan(instance, plan, args.output)
    print(f"wrote {args.output}")


def cmd_curves(args) -> None:
    from models.bench.plot import plot_training_curves

    labels = name_list(args.labels) if args.labels else [Path(run).name for run in args.runs]
    if len(labels) != len(args.runs):
        raise CliError(f"--labels names {len(labels)} runs, but {len(args.runs)} are given.")
    for run in args.runs:
        log = Path(run) if Path(run).suffix == ".csv" else Path(run) / "log.csv"
        if not log.is_file():
            raise CliError(f"{log}: no such training log.")
    plot_training_curves(dict(zip(labels, args.runs, strict=True)), args.output)
    print(f"wrote {args.output}")


def cmd_train(args) -> None:
    config = args.config or f"configs/{args.model}.json"
    out = args.out or f"out/{args.model}_run"
    command = f"uavplan train {args.model} --config {config} --out {out}"  # kept for the manifest
    from models.neural.training.loop import RunResult

    result: RunResult
    if args.model == "cact":
        from models.neural.training.cact import train_cact
        from models.neural.training.cact_config import load_cact_config

        result = train_cact(load_cact_config(config), out, resume=not args.no_resume, command=command)
    else:
        from models.neural.config import load_config
        from models.neural.training.router import train_router

        result = train_router(load_config(config), out, resume=not args.no_resume, command=command)
    print(f"{out}: step {result.step}, best validation reward {result.best_val:.4f}, {result.wall_s:.0f} s")


def cmd_teacher(args) -> None:
    from dataclasses import replace

    from models.neural.config import load_config
    from models.neural.training.teacher import TeacherBudget, generate_teacher_set

    if len(args.targets) != 2:
        raise CliError("--targets needs two integers LOW,HIGH")
    data = replace(load_config(args.config).data, num_targets=tuple(args.targets))
    budget = TeacherBudget(max_iterations=args.iterations, time_cap_s=args.time_cap)
    manifest = generate_teacher_set(
        args.out, data, args.size, args.seed, budget, args.shard_size, args.workers, progress=not args.no_progress
    )
    print(
        f"{args.out}: {manifest['count']}/{manifest['size']} teacher tours in {len(manifest['shards'])} shard(s), "
        f"{manifest['wall_s']:.0f} s, sha256 {manifest['sha256']}"
    )


def cmd_export(args) -> None:
    if args.format is not None:
        from app.export.files import export_mission

        for path in export_mission(args.model, args.format, args.output, args.uav):
            print(f"wrote {path}")
        return
    if args.model not in ("router", "cact"):
        raise CliError(f"export: '{args.model}' is neither router nor cact; a mission file needs --format")
    which = "latest" if args.latest else "best"
    run = args.run or f"out/{args.model}_run"
    if args.model == "router":
        from models.neural.training.router import export_weights

        weights = args.weights or "weights/router.pt"
        manifest = export_weights(run, weights, which)
    else:
        from models.neural.training.cact import export_cact

        weights = args.weights or "weights/allocator.pt"
        manifest = export_cact(run, weights, args.router_weights, which)
    print(f"wrote {weights} and {manifest}")


def cmd_planners(args) -> None:
    from models.planners import planner_names

    print("\n".join(planner_names()))


def cmd_demo(args) -> None:
    from models.bench.plot import plot_plan
    from models.generate import GeneratorConfig, generate_set
    from models.io import write_instance, write_plan
    from models.planners import get_planner
    from models.problem import evaluate

    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    instance = generate_set(GeneratorConfig(num_targets=100, num_uavs=6), 1)[0]
    plan = get_planner(args.planner).solve(instance, args.time_limit, 0)
    write_instance(instance, out / "instance.json")
    write_plan(instance, plan, out / "plan.json")
    plot_plan(instance, plan, out / "routes.png")
    ev = evaluate(instance, plan)
    print(
        f"demo: {args.planner} on {instance.name}: objective {ev.objective:.3f}, served {ev.served}/100 "
        f"-> {out}/instance.json, plan.json, routes.png"
    )


def cmd_serve(args) -> None:
    import uvicorn

    from app.core.config import get_settings
    from app.main import create_app

    settings = get_settings()
    if args.no_worker:
        settings = settings.model_copy(update={"embedded_worker": False})
    uvicorn.run(create_app(settings), host=args.host, port=args.port, log_level=args.log_level)


def cmd_worker(args) -> None:
    import multiprocessing

    from app.service.worker import serve_workers

    if args.processes < 1:
        raise CliError("--processes must be at least 1")
    if args.processes == 1:
        serve_workers()
        return
    context = multiprocessing.get_context("spawn")
    procs = [context.Process(target=serve_workers, name=f"uavplan-worker-{i}") for i in range(args.processes)]
    for proc in procs:
        proc.start()
    for proc in procs:
        proc.join()


def cmd_loadtest(args) -> None:
    import asyncio
    import json

    from app.cli.loadtest import burst

    if args.count < 1:
        raise CliError("--count must be at least 1")
    if not 0 <= args.wait_share <= 1:
        raise CliError("--wait-share must be between 0 and 1")
    headers = {"Authorization": f"Bearer {args.key}"} if args.key else None
    report = asyncio.run(burst(args.url, args.count, budget_s=args.budget, wait_share=args.wait_share, headers=headers))
    for line in report.lines():
        print(line)
    if args.json:
        figures = {
            "requests": report.requests,
            "answers": {str(k): v for k, v in report.answers.items()},
            "accepted": report.accepted,
            "done": report.done,
            "failed": report.failed,
            "unfinished": report.unfinished,
            "missions_per_s": report.missions_per_s,
            "p50_s": report.percentile(50),
            "p99_s": report.percentile(99),
            "wall_s": report.wall_s,
        }
        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n")

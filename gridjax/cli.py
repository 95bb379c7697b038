"""The ``gridjax`` command line. The only module that reads argv or prints for a person.

    gridjax sweep CONFIG [--out DIR] [--trials N] [--episodes N] [--seed S] [--workers N]
                  [--executor local|ray] [--address ADDR] [--gpus-per-task G]
                  [--cache-dir DIR] [--quiet]
    gridjax show DIR          the summary as a table, beside the thesis's where it has one
    gridjax plot DIR          (re)draw the plots
    gridjax validate CONFIG   check a config without running it
    gridjax reproduce [--out DIR] [--trials N] [--only NAME...]   every thesis result
    gridjax report [DIR] [--output FILE]   REPRODUCTION.md from the results alone
    gridjax map ...           draw a random map
    gridjax transfer [--out DIR] [--pairs N] ...   the knowledge-transfer experiment (§5.3)
    gridjax hq-study [--out DIR] [--trials N] [--confirm]   which reading of HQ does what
                              the thesis reports; --confirm: the closest, at 100 trials
    gridjax beyond [--out DIR] [--trials N]   what the thesis proposes and never builds,
                              measured (sweeps/beyond_*.toml), into REPRODUCTION.md
    gridjax train-detector [--feature-size F] [--out FILE] ...   train the MLP feature
                              detector (§4.2), print its accuracy on held-out maps
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import signal
import sys
import time
from pathlib import Path

import gridjax

__all__ = ["CACHE_DIR", "LOG_EVERY_S", "build_parser", "main"]

CACHE_DIR = Path(os.environ.get("GRIDJAX_CACHE", Path.home() / ".cache" / "gridjax" / "xla"))
LOG_EVERY_S = 5.0


def _map(args) -> int:
    import jax

    from gridjax import maps

    grid = maps.random_map(jax.random.key(args.seed), args.height, args.width, args.density,
                           generator=args.generator)
    print(maps.to_text(grid))
    print(f"optimal distance: {int(maps.optimal_distance(grid))} moves")
    return 0


def _load(args):
    from gridjax import config

    cfg = config.load(args.config)
    return cfg.replace(trials=args.trials, episodes=args.episodes, seed=args.seed)


def _validate(args) -> int:
    cfg = _load(args)
    points = cfg.points()
    programs = len({p.signature for p in points})
    print(f"{args.config}: valid. {len(points)} points x {cfg.trials} trials x "
          f"{cfg.episodes} episodes, {len(cfg.groups)} group(s), {programs} kind(s) of "
          f"compiled program")
    return 0


class _Progress:
    """Trials finished of all, agent-steps per second and an ETA: a tqdm bar on a
    terminal, a log line every few seconds otherwise, nothing with --quiet."""

    def __init__(self, quiet: bool, stream=sys.stderr, unit: str = "trial"):
        self.quiet, self.stream, self.unit = quiet, stream, unit
        self.bar, self.started, self.logged = None, time.monotonic(), 0.0

    def __call__(self, done: int, total: int, steps: int) -> None:
        if self.quiet:
            return
        elapsed = max(time.monotonic() - self.started, 1e-9)
        if self.stream.isatty():
            from tqdm import tqdm

            if self.bar is None:
                self.bar = tqdm(total=total, unit=self.unit, file=self.stream, smoothing=0.1)
            self.bar.update(done - self.bar.n)
            self.bar.set_postfix_str(f"{steps / elapsed / 1e6:.2f} M steps/s", refresh=True)
        elif time.monotonic() - self.logged >= LOG_EVERY_S or done == total:
            self.logged = time.monotonic()
            eta = (total - done) * elapsed / done if done else float("nan")
            print(f"{done}/{total} {self.unit}s, {steps} agent-steps, "
                  f"{steps / elapsed / 1e6:.2f} M steps/s, ETA {eta:.0f} s",
                  file=self.stream, flush=True)

    def close(self):
        if self.bar is not None:
            self.bar.close()


class _Stages:
    """A command's runs one after another, each named as it starts and shown by a
    :class:`_Progress` of its own."""

    def __init__(self, quiet: bool):
        self.quiet, self.shown = quiet, None

    def __call__(self, name: str) -> _Progress:
        self.close()
        if not self.quiet:
            print(f"{name}: running", flush=True)
        self.shown = _Progress(self.quiet)
        return self.shown

    def close(self):
        if self.shown is not None:
            self.shown.close()


def _keep_compiled(cache_dir=None) -> None:
    """Keep compiled programs across runs, in ``cache_dir`` where given."""
    import jax

    if cache_dir is not None or not jax.config.jax_compilation_cache_dir:
        jax.config.update("jax_compilation_cache_dir", str(cache_dir or CACHE_DIR))
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.2)


def _workers_argument(parser) -> None:
    """``--workers``: how many worker processes a command's sweeps run in."""
    parser.add_argument("--workers", type=int, help="worker processes, one core each "
                                                    "(default: one per core; 0: run in this "
                                                    "process)")


def _executor_arguments(parser) -> None:
    """Where a command's sweep chunks run: ``--executor``, ``--address``,
    ``--gpus-per-task``, ``--cache-dir``."""
    parser.add_argument("--executor", choices=("local", "ray"), default="local",
                        help="where chunks run: local worker processes (default) or the "
                             "tasks of a Ray cluster (pip install 'gridjax[ray]')")
    parser.add_argument("--address", help="with --executor ray: the cluster's head, "
                                          "host:port (default: RAY_ADDRESS, a cluster `ray "
                                          "start` made on this machine, else a new local one)")
    parser.add_argument("--gpus-per-task", type=float,
                        help="with --executor ray: the GPUs each chunk's task asks for "
                             "(default: 1 where the cluster has GPUs, else 0)")
    parser.add_argument("--cache-dir", help="JAX's compilation cache, for this process and "
                                            "its workers (a directory every node shares, on "
                                            "a cluster; default $GRIDJAX_CACHE or "
                                            "~/.cache/gridjax/xla)")


def _executor(args):
    """Where the chunks run: ``None`` (local workers) or a Ray executor."""
    if args.executor == "local":
        if args.gpus_per_task is not None:
            raise ValueError("--gpus-per-task: the GPUs of a Ray cluster's tasks; give it "
                             "with --executor ray")
        return None
    from gridjax import ray_executor

    return ray_executor.RayExecutor(args.address, cache_dir=args.cache_dir,
                                    gpus=args.gpus_per_task)


def _sweep(args) -> int:
    from gridjax import sweep

    if args.executor == "local" and args.address is not None:
        raise ValueError("--address: a Ray cluster's address; give it with --executor ray")
    _keep_compiled(args.cache_dir)
    cfgs = [_load(argparse.Namespace(**dict(vars(args), config=path)))
            for path in args.config]
    if args.out and len(cfgs) > 1:
        raise ValueError("--out: give one config with --out, or let each go to "
                         "results/<name>")
    executor = _executor(args)
    try:
        for cfg in cfgs:
            progress = _Progress(args.quiet)
            try:
                out = sweep.run(cfg, args.out, on_progress=progress, lanes=args.lanes,
                                workers=args.workers, executor=executor)
            finally:
                progress.close()
            manifest = json.loads((out / "manifest.json").read_text())
            print(f"{cfg.name}: {manifest['points']} points in {manifest['wall_s']:.1f} s "
                  f"({manifest['compile_s']:.1f} s compiling), "
                  f"{(manifest['useful_steps_per_s'] or 0) / 1e6:.2f} M agent-steps/s; "
                  f"results in {out}")
    finally:
        if executor is not None:
            executor.close()
    return 0


def _reproduce(args) -> int:
    from gridjax.thesis import report, reproduce

    _keep_compiled(args.cache_dir)
    configs, transfer = reproduce.select(reproduce.thesis_configs(args.sweeps), args.only)
    start = _Stages(args.quiet)
    try:
        reproduce.run(configs, args.out, trials=args.trials, transfer=transfer,
                      on_start=start, lanes=args.lanes, workers=args.workers,
                      executor=_executor(args))
    finally:
        start.close()
    print(f"report in {report.write(args.out, args.report)}")
    return 0


def _hq_study(args) -> int:
    from gridjax.thesis import hq_study

    _keep_compiled()
    started = time.perf_counter()
    out = Path(args.out) / ("confirm" if args.confirm else "")
    if args.confirm:
        summary = hq_study.confirm(out=out, trials=args.trials or 100, workers=args.workers)
    else:
        step = lambda index, factor, best: print(f"step {index}: {factor}, from {best}",
                                                 flush=True)
        summary = hq_study.run(out, trials=args.trials or 20, workers=args.workers,
                               on_step=None if args.quiet else step)
    print(f"best reading: {summary['best']}; {time.perf_counter() - started:.0f} s; "
          f"table in {out / 'summary.md'}")
    return 0


def _beyond(args) -> int:
    from gridjax.thesis import beyond, report

    _keep_compiled()
    started, start = time.perf_counter(), _Stages(args.quiet)
    try:
        beyond.run(args.out, trials=args.trials, workers=args.workers, on_start=start)
    finally:
        start.close()
    print(f"{time.perf_counter() - started:.0f} s; tables in "
          f"{Path(args.out) / 'summary.md'}; report in {report.write()}")
    return 0


def _report(args) -> int:
    from gridjax.thesis import report

    print(report.write(args.directory, args.output))
    return 0


def _show(args) -> int:
    from gridjax import results
    from gridjax.thesis import claims, published

    res = results.load(args.directory)
    swept = list(dict.fromkeys(path for p in res.points for path in p["values"]))
    table = res.config["config"].get("thesis")
    beside = [None] * len(res.points)
    if table in published.TABLES:
        beside = claims.beside(table, res.points)
    header = ["point", "agent"] + [p.split(".", 1)[1] for p in swept] + [
        "avg time [95% CI]", "best (opt)", "eps to best", "capped"]
    if table in published.TABLES:
        header += [f"{table}: avg", "best (opt)", "eps"]
    rows = []
    for row, point, theirs in zip(res.summary, res.points, beside):
        cells = [row["point"], row["label"]] + [row.get(p, "") for p in swept] + [
            f"{float(row['average_time']):.1f} [{float(row['average_time_ci_low']):.1f}, "
            f"{float(row['average_time_ci_high']):.1f}]",
            f"{float(row['best_performance']):.1f} ({float(row['optimal_distance']):.1f})",
            row["episodes_to_best"], f"{100 * float(row['capped_share']):.1f}%"]
        if table in published.TABLES:
            cells += ([f"{theirs['average_time']}", f"{theirs['best_performance']} "
                       f"({theirs['optimal_distance']})", f"{theirs['episodes_to_best']}"]
                      if theirs else ["", "", ""])
        rows.append([str(c) for c in cells])
    widths = [max(len(r[i]) for r in rows + [header]) for i in range(len(header))]
    m = res.manifest
    print(f"{m['name']}: {m['trials']} trials x {m['episodes']} episodes per point, seed "
          f"{m['seed']}" + (f"; beside {table} of the thesis" if table in published.TABLES
                            else ""))
    for r in [header] + rows:
        print("  ".join(c.rjust(w) for c, w in zip(r, widths)))
    return 0


def _plot(args) -> int:
    from gridjax import plots, results

    res = results.load(args.directory)
    for path in plots.write_all(res.directory, res.points, res.steps, res.summary):
        print(path)
    return 0


def _transfer(args) -> int:
    from gridjax.thesis import transfer

    given = {key: getattr(args, key) for key in (
        "pairs", "train_episodes", "eval_episodes", "size", "density", "variant",
        "termination", "greedy", "learn", "seed", "max_steps") if getattr(args, key) is not None}
    if given.get("pairs") is None:
        kind = (given.get("variant", transfer.Settings.variant),
                given.get("termination", transfer.Settings.termination))
        given["pairs"] = transfer.DEFAULT_PAIRS.get(kind, transfer.Settings.pairs)
    settings = transfer.Settings(**given)
    _keep_compiled()
    out = Path(args.out) / settings.name
    stages: dict = {}

    def on_progress(stage, done, total, steps):
        if stage not in stages:
            for bar in stages.values():
                bar.close()
            stages[stage] = _Progress(args.quiet, unit="trial" if stage == "training"
                                      else "episode")
            print(f"{settings.name}: {stage}", file=sys.stderr, flush=True)
            stages[stage].offset = steps  # rates count from the first report, after compiling
            return
        stages[stage](done, total, steps - stages[stage].offset)

    try:
        transfer.run(settings, out, on_progress=None if args.quiet else on_progress)
    finally:
        for bar in stages.values():
            bar.close()
    manifest = json.loads((out / "manifest.json").read_text())
    summary = json.loads((out / "summary.json").read_text())
    for name in transfer.CONDITIONS:
        c = summary["conditions"][name]
        print(f"{name:>14}: {c['mean']:8.1f} steps/episode, 95% CI [{c['ci'][0]:.1f}, "
              f"{c['ci'][1]:.1f}], capped {100 * c['capped_share']:.1f}%")
    d = summary["differences"]["swapped-own"]
    print(f"swapped - own: {d['mean']:.1f} [{d['ci'][0]:.1f}, {d['ci'][1]:.1f}] over "
          f"{summary['n_pairs']} pairs; verdict: {summary['verdict']['label']}")
    print(f"{settings.name}: {manifest['wall_s']:.1f} s; results in {out}")
    return 0


def _train_detector(args) -> int:
    import jax

    from gridjax import detectors

    hidden = tuple(int(width) for width in args.hidden.split(",") if width.strip())
    given = {key: getattr(args, key) for key in ("steps", "maps")
             if getattr(args, key) is not None}
    config = detectors.TrainConfig(feature_size=args.feature_size, hidden=hidden, **given)
    key = jax.random.key(args.seed)
    start = time.perf_counter()
    weights, history = jax.block_until_ready(detectors.train(key, config))
    seconds = time.perf_counter() - start
    loss = history["loss"]
    print(f"trained {config.feature_size}x{config.feature_size} -> {hidden} -> "
          f"{len(detectors.CLASSES)} classes, {config.steps} steps in {seconds:.1f} s "
          f"(compiling included); loss {float(loss[0]):.3f} -> {float(loss[-1]):.5f}")
    held_out = jax.random.fold_in(key, 1)
    for densities in ((0.2, 0.2), (0.1, 0.4)):
        scores = detectors.evaluate(weights, held_out, n_maps=args.eval_maps,
                                    densities=densities)
        worst = min((a, name) for name, a in scores["per_class"].items() if a is not None)
        print(f"held-out maps ({args.eval_maps} of 32x32, density {densities[0]:g}"
              f"{'' if densities[0] == densities[1] else f'-{densities[1]:g}'}): accuracy "
              f"{scores['accuracy']:.5f} over {sum(scores['counts'].values())} patches; "
              f"worst class {worst[1]!r} {worst[0]:.4f}")
    out = detectors.save(args.out or f"detector_f{config.feature_size}.npz", weights)
    print(f"weights in {out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from gridjax.thesis import report

    parser = argparse.ArgumentParser(
        prog="gridjax", description="Tabular reinforcement learning on gridworlds, in JAX.")
    parser.add_argument("--version", action="version", version=f"gridjax {gridjax.__version__}")
    commands = parser.add_subparsers(dest="command", required=True)

    run = commands.add_parser(
        "sweep", help="run sweep configs into results directories",
        description="Run each CONFIG (TOML) into results/<name>/ (or --out). A sweep "
                    "stopped at any point continues where it stopped when run again.")
    run.add_argument("config", nargs="+", help="sweep config files (TOML)")
    run.add_argument("--out", help="results directory (default results/<name>)")
    run.add_argument("--lanes", type=int, help="lanes per batch (default 128 on the CPU, "
                                                 "8192 on a GPU)")
    _workers_argument(run)
    _executor_arguments(run)
    check = commands.add_parser("validate", help="check a sweep config without running it",
                                description="Check a sweep config: keys, types, ranges.")
    check.add_argument("config")
    for sub in (run, check):
        sub.add_argument("--trials", type=int, help="trials per point (overrides config)")
        sub.add_argument("--episodes", type=int, help="episodes per trial (overrides config)")
        sub.add_argument("--seed", type=int, help="seed (overrides config)")
    run.add_argument("--quiet", action="store_true", help="no progress output")
    run.set_defaults(run=_sweep)
    check.set_defaults(run=_validate)

    show = commands.add_parser("show", help="print a results directory's summary",
                               description="Print the summary of a results directory as a "
                                           "table, beside the thesis's numbers when its "
                                           "config names a thesis table.")
    show.add_argument("directory")
    show.set_defaults(run=_show)
    plot = commands.add_parser("plot", help="draw a results directory's plots",
                               description="Draw the plots of a results directory into "
                                           "its plots/ folder.")
    plot.add_argument("directory")
    plot.set_defaults(run=_plot)

    again = commands.add_parser(
        "reproduce", help="run every thesis result, then write REPRODUCTION.md",
        description="Run every config of --sweeps that names a thesis result into "
                    "--out/<name>/ (keeping finished results, continuing unfinished ones), "
                    "the knowledge-transfer experiment where gridjax has one, then the "
                    "report.")
    again.add_argument("--out", default=str(report.RESULTS_DIR),
                       help="results root (default reproduction/results)")
    again.add_argument("--trials", type=int,
                       help="trials per point (default: each config's, the thesis's 100)")
    again.add_argument("--only", nargs="+", metavar="NAME",
                       help="run only these configs (names in sweeps/, or 'transfer')")
    again.add_argument("--sweeps", default="sweeps", help="config directory (default sweeps)")
    again.add_argument("--report", default=str(report.OUTPUT),
                       help="report file (default REPRODUCTION.md)")
    again.add_argument("--lanes", type=int, help="lanes per batch (default 128 on the CPU, "
                                                 "8192 on a GPU)")
    _workers_argument(again)
    _executor_arguments(again)
    again.add_argument("--quiet", action="store_true", help="no progress output")
    again.set_defaults(run=_reproduce)
    write = commands.add_parser(
        "report", help="write REPRODUCTION.md from the results directories",
        description="Write the reproduction report from the results directories under "
                    "DIRECTORY alone; a missing result is reported as not run.")
    write.add_argument("directory", nargs="?", default=str(report.RESULTS_DIR),
                       help="results root (default reproduction/results)")
    write.add_argument("--output", default=str(report.OUTPUT),
                       help="report file (default REPRODUCTION.md)")
    write.set_defaults(run=_report)

    draw = commands.add_parser("map", help="draw a random map and print it",
                               description="Draw a random map (thesis A.2.2) and print it "
                                           "with its optimal start-to-goal distance.")
    draw.add_argument("--height", type=int, default=16)
    draw.add_argument("--width", type=int, default=16)
    draw.add_argument("--density", type=float, default=0.2)
    draw.add_argument("--generator", choices=gridjax.maps.GENERATORS, default="blob")
    draw.add_argument("--seed", type=int, default=0)
    draw.set_defaults(run=_map)

    move = commands.add_parser(
        "transfer", help="the knowledge-transfer experiment (thesis §5.3)",
        description="Train a hierarchical agent on each map of random pairs, exchange the "
                    "pair's low-level value functions and evaluate at once without "
                    "learning (own, swapped, untrained low level, untrained), into "
                    "DIR/<variant>-<termination>[-greedy][-learn]/. A finished experiment "
                    "is not run again; a stopped one resumes after its training.")
    move.add_argument("--out", default="reproduction/results/transfer",
                      help="results root (default reproduction/results/transfer)")
    move.add_argument("--pairs", type=int,
                      help="pairs of maps (default: 32 for the described and the reported "
                           "variants ending at the goal block, 16 for them at the goal cell "
                           "and for the thesis variant at the block, 8 for that at the cell)")
    move.add_argument("--train-episodes", type=int, help="training episodes (default 300)")
    move.add_argument("--eval-episodes", type=int,
                      help="evaluation episodes per agent and condition (default 20)")
    move.add_argument("--size", type=int, help="map side (default 32)")
    move.add_argument("--density", type=float, help="obstacle density in [0, 1) (default 0.2)")
    move.add_argument("--variant", help="thesis, described or reported (default described)")
    move.add_argument("--termination", help="goal_block or goal_cell (default goal_block)")
    move.add_argument("--max-steps", type=int, help="steps per episode cap (default 5000)")
    move.add_argument("--greedy", action="store_const", const=True,
                      help="evaluate with epsilon 0 (default: epsilon as in training)")
    move.add_argument("--learn", action="store_const", const=True,
                      help="evaluation episodes learn as in training, each from the "
                           "exchanged tables (default: alpha 0)")
    move.add_argument("--seed", type=int, help="seed (default 0)")
    move.add_argument("--quiet", action="store_true", help="no progress output")
    move.set_defaults(run=_transfer)

    study = commands.add_parser(
        "hq-study", help="which reading of the hierarchical agent does what the thesis reports",
        description="Run the readings of the hierarchical agent (its options) one factor at "
                    "a time from the best so far, on Table 6.3's row and Figure 6.10's sizes "
                    "beside Q(lambda), into DIR (resuming what is there), and tabulate each "
                    "reading's distance to the thesis in DIR/summary.md.")
    study.add_argument("--out", default="reproduction/results/hq_study",
                       help="results directory (default reproduction/results/hq_study)")
    study.add_argument("--trials", type=int,
                       help="trials per reading and size (default 20, 100 with --confirm)")
    study.add_argument("--confirm", action="store_true",
                       help="run the closest readings again into DIR/confirm, with the "
                            "goal's verdicts")
    _workers_argument(study)
    study.add_argument("--quiet", action="store_true", help="no progress output")
    study.set_defaults(run=_hq_study)

    further = commands.add_parser(
        "beyond", help="what the thesis proposes and never builds, measured",
        description="Run the experiments of sweeps/beyond_*.toml (the MLP feature detector, "
                    "deeper hierarchies, trace-based forgetting) into DIR (resuming what is "
                    "there), tabulate each question's paired comparisons in DIR/summary.md "
                    "and rewrite REPRODUCTION.md.")
    further.add_argument("--out", default="reproduction/results/beyond",
                         help="results directory (default reproduction/results/beyond)")
    further.add_argument("--trials", type=int, help="trials per point (default: each "
                                                    "config's)")
    _workers_argument(further)
    further.add_argument("--quiet", action="store_true", help="no progress output")
    further.set_defaults(run=_beyond)

    detect = commands.add_parser(
        "train-detector", help="train the MLP feature detector (thesis §4.2) into a .npz",
        description="Train the MLP that classifies an FxF obstacle patch by which neighbours "
                    "of its centre are blocked (gridjax.detectors: 16 classes), on patches "
                    "of random maps of the thesis's generator, each class drawn equally "
                    "often; print its accuracy on the patches of held-out maps and write "
                    "its weights (for agents.make(..., detector='mlp', "
                    "detector_weights=FILE)).")
    detect.add_argument("--feature-size", type=int, default=3, help="F, 3 or 5 (default 3)")
    detect.add_argument("--hidden", default="32",
                        help="hidden layer widths, comma-separated (default 32)")
    detect.add_argument("--steps", type=int, help="Adam steps (default 1500)")
    detect.add_argument("--maps", type=int, help="training maps of 16x16 (default 64)")
    detect.add_argument("--eval-maps", type=int, default=64,
                        help="held-out maps of 32x32 (default 64)")
    detect.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    detect.add_argument("--out", help="weights file (default detector_fF.npz)")
    detect.set_defaults(run=_train_detector)
    return parser


class _Terminated(KeyboardInterrupt):
    """SIGTERM (what ``kill``, a batch system's preemption or a container's stop sends),
    which stops a command as Ctrl-C does."""


def _terminate(signum, frame):
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # a second one ends the process at once
    raise _Terminated


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    again = shlex.join(["gridjax", *argv])
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        return args.run(args)
    except ValueError as error:
        print(f"gridjax: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as error:  # a sweep's says what it saved
        terminated = isinstance(error, _Terminated) or isinstance(error.__cause__, _Terminated)
        print(f"gridjax: {'terminated' if terminated else 'interrupted'}"
              f"{f'; {error}' if str(error) else ''}; to continue, run: {again}",
              file=sys.stderr)
        return 143 if terminated else 130
    except Exception as error:
        from gridjax import sweep

        if not isinstance(error, sweep.Stopped):
            raise
        print(f"gridjax: error: {error}: {again}", file=sys.stderr)
        return 1
    finally:
        signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())

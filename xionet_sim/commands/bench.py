"""``xionet-sim bench SUITE``, ``xionet-sim demo`` (= ``bench quick``) and ``xionet-sim report DIR``."""

from __future__ import annotations

import argparse
from pathlib import Path

THREADS_HELP = ("torch intra-op threads for the whole run (default: the suite's 'threads', else 2); pinned "
                "because the thread count changes floating-point sums and so the numbers")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="run a benchmark suite (quick, standard, sim2real, full, paper or a TOML file)",
                       description="Generate/read datasets, train the classifier, experts and baselines, score the "
                                   "EKF pipeline and write results.md, results.json and plots. Stages are cached "
                                   "by content under OUT/cache, so a re-run only redoes what changed.")
    p.add_argument("suite", help="suite name in benchmarks/suites (quick, standard, sim2real, full, paper) or a path to a .toml file")
    p.add_argument("--out", default=None, help="output directory (default runs/<suite>)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--threads", type=int, default=None, help=THREADS_HELP)
    p.add_argument("--seeds", type=int, default=None,
                   help="train every model with N training seeds (suite seed, +1, ...) and report the spread "
                        "across seeds (default: the suite's 'seeds', 1 for quick, 3 for standard)")
    p.set_defaults(func=_bench)

    d = sub.add_parser("demo", help="the quick suite: the README's main job",
                       description="Same as 'xionet-sim bench quick': runs from nothing on 2 CPU cores.")
    d.add_argument("--out", default="runs/demo", help="output directory (default runs/demo)")
    d.add_argument("--no-progress", action="store_true", help="no progress bars")
    d.add_argument("--threads", type=int, default=None, help=THREADS_HELP)
    d.set_defaults(func=_demo)

    r = sub.add_parser("report", help="re-render results.md and plots from a results directory",
                       description="Rebuild the report from RESULTS_DIR/results.json without re-running anything.")
    r.add_argument("results_dir")
    r.set_defaults(func=_report)


def _run(suite_name: str, out: str | None, progress: bool, threads: int | None = None, seeds: int | None = None) -> int:
    from ..eval.benchmark import run_suite
    from ..eval.report import RESULTS_MD
    from ..eval.suite import load_suite

    suite = load_suite(suite_name)
    out_dir = Path(out or f"runs/{suite.name}")
    run_suite(suite, out_dir, progress=progress, threads=threads, seeds=suite.seeds if seeds is None else seeds)
    text = (out_dir / RESULTS_MD).read_text()
    print()
    print(text)
    print(f"report written to {out_dir}/")
    return 0


def _bench(args) -> int:
    return _run(args.suite, args.out, not args.no_progress, args.threads, args.seeds)


def _demo(args) -> int:
    return _run("quick", args.out, not args.no_progress, args.threads)


def _report(args) -> int:
    from ..eval.report import rerender

    for path in rerender(args.results_dir):
        print(path)
    return 0

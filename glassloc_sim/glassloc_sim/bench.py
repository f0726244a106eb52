"""``glassloc-bench NAME [--quick] --out FILE.json``: run one benchmark, write JSON, print a markdown table.

Every benchmark lives in ``glassloc_sim/benchmarks/<name>.py`` with
``run(*, quick: bool, out_dir: Path, progress: Callable[[str], None]) -> {"params": {...}, "metrics": {...}}``.
``run`` may add ``"markdown"``: text appended to the table. A benchmark with options of its own also
defines ``add_arguments(parser)``; ``run`` then gets the parsed ``options`` (an argparse.Namespace) as a
keyword too.
The JSON written is ``{"benchmark": NAME, "machine": {...}, "params": {...}, "metrics": {KEY: number}}``;
pictures go next to it in ``<FILE>_files/``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import importlib
import json
import math
import os
import pkgutil
import platform
import resource
import sys
import time
from pathlib import Path

import glassloc_sim.benchmarks as benchmarks_pkg
from glassloc_ros.launcher import stop_on_signals


def available() -> list[str]:
    return sorted(m.name for m in pkgutil.iter_modules(benchmarks_pkg.__path__) if not m.name.startswith("_"))


def machine_info() -> dict:
    """What a reader needs to compare numbers: CPU, cores, memory, library versions, date."""
    info = {
        "date": dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "hostname": platform.node(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "cpu_count": os.cpu_count(),
        "cpu_model": "",
        "memory_gb": round(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30, 1),
    }
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                info["cpu_model"] = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    for mod in ("numpy", "scipy", "torch", "mitsuba", "pinocchio", "pybullet"):
        try:
            info[f"{mod}_version"] = str(getattr(importlib.import_module(mod), "__version__", "?"))
        except ImportError:
            info[f"{mod}_version"] = "not installed"
    return info


def markdown_table(result: dict) -> str:
    lines = [
        f"### {result['benchmark']} ({result['machine']['date']}, {result['machine']['cpu_count']} cores, "
        f"{result['machine']['cpu_model'] or result['machine']['platform']})",
        "",
        "| metric | value |",
        "|---|---|",
    ]
    for key, value in result["metrics"].items():
        text = f"{value:.4g}" if isinstance(value, float) and math.isfinite(value) else str(value)
        lines.append(f"| {key} | {text} |")
    return "\n".join(lines)


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="glassloc-bench", description=__doc__.split("\n\n")[0])
    parser.add_argument("name", choices=available(), help="which benchmark")
    parser.add_argument("--quick", action="store_true", help="CI-sized run (minutes, not hours)")
    parser.add_argument("--out", required=True, type=Path, help="JSON file to write")
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("name", nargs="?")
    first, _ = pre.parse_known_args(argv)
    own_options = False
    if first.name in available():  # its own options join the parser (and --help) before parsing
        module = importlib.import_module(f"glassloc_sim.benchmarks.{first.name}")
        own_options = hasattr(module, "add_arguments")
        if own_options:
            module.add_arguments(parser.add_argument_group(f"{first.name} options"))
    args = parser.parse_args(argv)
    module = importlib.import_module(f"glassloc_sim.benchmarks.{args.name}")
    out_dir = args.out.with_name(args.out.stem + "_files")
    out_dir.mkdir(parents=True, exist_ok=True)
    start = time.monotonic()

    def progress(message: str) -> None:
        print(f"[{time.monotonic() - start:7.1f} s] {args.name}: {message}", file=sys.stderr, flush=True)

    kwargs = {"options": args} if own_options else {}
    stop_on_signals()  # SIGTERM too: a benchmark that runs a node graph stops it on the way out
    try:
        result = module.run(quick=args.quick, out_dir=out_dir, progress=progress, **kwargs)
    except KeyboardInterrupt as err:
        progress(f"stopped ({err or 'interrupted'}); nothing written to {args.out} (finished runs keep their records)")
        return 130
    metrics = result["metrics"]
    bad = {k: v for k, v in metrics.items() if not isinstance(v, int | float) or isinstance(v, bool)}
    if bad:
        raise TypeError(f"benchmark {args.name} returned non-numeric metrics: {bad}")
    record = {
        "benchmark": args.name,
        "machine": machine_info(),
        "params": {"quick": args.quick, **result.get("params", {})},
        "metrics": metrics,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(record, indent=2, sort_keys=False) + "\n")
    table = markdown_table(record)
    if result.get("markdown"):  # a benchmark's own tables (e.g. shaped like a paper's) follow the metrics
        table += "\n\n" + result["markdown"].strip()
    args.out.with_suffix(".md").write_text(table + "\n")
    print(table)
    progress(f"done; wrote {args.out} and {args.out.with_suffix('.md')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

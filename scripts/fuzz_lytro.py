#!/usr/bin/env python3
"""Longer fuzzing run of the Lytro .lfp and protocol parsers (the suite runs a short hypothesis version).

Usage: scripts/fuzz_lytro.py [--cases 200000] [--seed 1234]. Exits 1 if any input crashed a parser with an
untyped exception or took longer than --slow seconds.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "glassloc_ros"))

from glassloc_ros.lytro.fuzz import run_fuzz


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=200_000)
    ap.add_argument("--seed", type=int, default=1234)
    ap.add_argument("--slow", type=float, default=1.0, help="seconds after which a case counts as a hang")
    args = ap.parse_args()
    t = time.perf_counter()
    rep = run_fuzz(args.cases, seed=args.seed, slow_s=args.slow, progress=print)
    print(
        f"{rep.cases} cases in {time.perf_counter() - t:.1f} s: {rep.crashes} crashes, {rep.slow_cases} slow "
        f"(max {rep.max_case_s * 1000:.1f} ms per case)"
    )
    for ex in rep.examples:
        print(ex)
    return 1 if rep.crashes or rep.slow_cases else 0


if __name__ == "__main__":
    raise SystemExit(main())

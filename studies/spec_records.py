"""What the per-scene-spec studies share: their command line (``SPEC.yaml ... [--out DIR] [--cache DIR]``) and
their cache of one JSON record per spec, so that a rerun only adds the specs it has not seen."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def parser(doc: str, name: str) -> argparse.ArgumentParser:
    """The study's arguments: the specs, ``--out`` (default docs/studies/results), ``--cache`` (out/``name``)."""
    ap = argparse.ArgumentParser(description=doc.split("\n")[0])
    ap.add_argument("specs", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "studies" / "results")
    ap.add_argument("--cache", type=Path, default=ROOT / "out" / name)
    return ap


def cached(path: Path, make: Callable[[], dict], message: str) -> dict:
    """The record in ``path``; made with ``make`` and written there first (``message`` on stderr) if absent."""
    if not path.exists():
        print(message, file=sys.stderr, flush=True)
        path.write_text(json.dumps(make()))
    return json.loads(path.read_text())

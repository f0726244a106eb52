#!/usr/bin/env python3
"""Rewrite the README's status table from the benchmark JSON files.

Reads every ``docs/benchmarks/*.json`` in glassloc-bench form (``{"benchmark", "machine", "params", "metrics"}``,
see ``glassloc_sim/glassloc_sim/bench.py``) and replaces the lines between ``<!-- status:begin -->`` and
``<!-- status:end -->`` in README.md with one row per capability: its latest figures, the date of the run (from
``machine.date``) and a link to the benchmark's table. A benchmark without a file gets no row; a benchmark this
script has no row spec for gets a generic row of its first metrics. The test count is given, never typed into the
README: ``--tests N`` (for example from ``scripts/test``'s summary) or ``--junit FILE`` (pytest's
``--junitxml``); without either the table has no test row.

Usage: ``python scripts/status_table.py [--readme README.md] [--benchmarks docs/benchmarks] [--tests N | --junit
FILE] [--check]`` (``--check``: change nothing, exit 1 when the README's table is not what the files give).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import sys
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BEGIN = "<!-- status:begin -->"
END = "<!-- status:end -->"
MAX_CELL = 300  # characters; the README keeps its table cells short
MAX_README_BYTES = 10 * 1024


def pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def num(x: float) -> str:
    return f"{x:.3g}"


@dataclass(frozen=True)
class Figure:
    """One figure of a row: a metric key (or a dotted path into ``params``) and how to print it."""

    key: str
    text: Callable[[float], str]

    def value(self, record: dict) -> float | None:
        if self.key.startswith("params."):
            node: object = record.get("params", {})
            for part in self.key.removeprefix("params.").split("."):
                node = node.get(part) if isinstance(node, dict) else None
        else:
            node = record.get("metrics", {}).get(self.key)
        return node if isinstance(node, int | float) and not isinstance(node, bool) else None


@dataclass(frozen=True)
class Row:
    capability: str
    benchmark: str  # file stem under docs/benchmarks/
    figures: tuple[Figure, ...]
    note: str = ""  # fixed words after the figures (options the figures were measured with)
    # One row per mode: files <benchmark>_<mode>.json, params.mode, params.modes {mode: {metric: v}}, or metrics
    # named <metric>_<mode>.
    per_mode: bool = False


F = Figure
ROWS = (
    Row(
        "simulator (renders, ground truth)",
        "simulator",
        (
            F("disparity_error_px", lambda v: f"disparity error {v:.3f} px"),
            F("seconds_per_lightfield_full", lambda v: f"7x7 of 320² at spp 32: {v:.0f} s"),
            F("noise_glass", lambda v: f"noise on glass pixels {v:.3f}"),
        ),
    ),
    Row(
        "Lytro driver + emulator",
        "lytro",
        (
            F("decode_seconds_per_view", lambda v: f"decode {v:.2f} s per capture"),
            F("psnr_db_median", lambda v: f"PSNR median {v:.1f} dB"),
            F("decoded_disparity_error_px", lambda v: f"disparity error {v:.3f} px"),
            F("fuzz_crashes", lambda v: f"{v:.0f} fuzz crashes"),
        ),
    ),
    Row(
        "DLV, node defaults (eq. 3, no cost window, whole ray range)",
        "dlv",
        (
            F("params.plane_simulator.eq3_window_1_ray_range_viewpoint.single_textured", lambda v: f"plane {pct(v)}"),
            F("params.plane_simulator.eq3_window_1_ray_range_viewpoint.fused_textured", lambda v: f"fused {pct(v)}"),
            F("params.glass_eq3_two_viewpoints.voxel_auc", lambda v: f"glass voxel AUC {v:.2f}"),
        ),
    ),
    Row(
        "DLV, best options (`ray_distribution`, 3 px window, workspace ray range)",
        "dlv",
        (
            F("plane_within_resolution_fraction", lambda v: f"plane {pct(v)}"),
            F("plane_within_resolution_fraction_fused", lambda v: f"fused {pct(v)}"),
            F("voxel_auc", lambda v: f"glass voxel AUC {v:.2f}"),
            F("seconds_per_viewpoint", lambda v: f"{v:.2f} s per 320² viewpoint"),
        ),
    ),
    Row(
        "DLV glass cue (`fusion: nofit`, the graph's three views)",
        "dlv_deployed",
        (
            F("deployed_voxel_auc", lambda v: f"glass voxel AUC {v:.2f}"),
            F("deployed_voxel_auc_chosen_six_ring_96px", lambda v: f"six ring views {v:.2f}"),
            F("deployed_voxel_auc_node_default", lambda v: f"node default from left/right {v:.2f}"),
        ),
    ),
    Row(
        "grasp detection",
        "grasp",
        (
            F("detect_s_protocol", lambda v: f"detection {num(v)} s"),
            F("detect_s_paper", lambda v: f"100x100 search {num(v)} s"),
            F("geometric_success_protocol", lambda v: f"geometric success {pct(v)}"),
            F("features_grasps_per_s_fast", lambda v: f"features {v:.0f} grasps/s"),
            F("search_s_per_volume_fast_1thread", lambda v: f"100x100 search {v:.0f} s (1 thread)"),
        ),
    ),
    Row(
        "Fetch arm",
        "arm",
        (
            F("ik_success_rate", lambda v: f"IK {pct(v)}"),
            F("ik_median_ms", lambda v: f"median {v:.2f} ms"),
            F("trajectory_limit_violations", lambda v: f"{v:.0f} limit violations"),
            F("sim_pick_success", lambda v: f"picks with ground-truth grasps {pct(v)}"),
            F("sim_clutter_pick_success", lambda v: f"clutter scene E {pct(v)}"),
        ),
    ),
    Row(
        "pick protocol",
        "protocol",
        (
            F("success_rate", lambda v: f"grasp success {pct(v)} (paper 81 %)"),
            F("declutter_rate", lambda v: f"declutter {pct(v)}"),
            F("trials", lambda v: f"{v:.0f} trials"),
            F("runs", lambda v: f"{v:.0f} runs"),
            F("median_perception_s", lambda v: f"perception {v:.1f} s"),
            F("deployed_voxel_auc", lambda v: f"received volumes' glass AUC {v:.2f}"),
        ),
        per_mode=True,
    ),
)
GENERIC_FIGURES = 4  # metrics shown for a benchmark without a row spec


def load_records(folder: Path) -> dict[str, dict]:
    """glassloc-bench records by file stem; files of another form are left out."""
    records = {}
    for path in sorted(folder.glob("*.json")):
        try:
            record = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise SystemExit(f"status_table: cannot read {path}: {exc}") from None
        if isinstance(record, dict) and isinstance(record.get("metrics"), dict) and "machine" in record:
            records[path.stem] = record
    return records


def run_date(record: dict) -> str:
    return str(record.get("machine", {}).get("date", ""))[:10] or "?"


def link(folder: Path, stem: str, readme: Path) -> str:
    target = folder / f"{stem}.md"
    if not target.is_file():
        target = folder / f"{stem}.json"
    rel = Path(_relpath(target, readme.parent))
    return f"[{target.name}]({rel.as_posix()})"


def _relpath(target: Path, start: Path) -> str:
    import os

    return os.path.relpath(target.resolve(), start.resolve())


def _stems(records: dict[str, dict], row: Row) -> list[str]:
    return [s for s in records if s == row.benchmark or (row.per_mode and s.startswith(row.benchmark + "_"))]


def _mode_records(stem: str, record: dict, row: Row) -> list[tuple[str, dict]]:
    """(capability, record) pairs: per mode for a ``per_mode`` row, else the record itself."""
    if not row.per_mode:
        return [(row.capability, record)]
    params = record.get("params", {})
    modes = params.get("modes")
    if isinstance(modes, dict) and modes and all(isinstance(m, dict) for m in modes.values()):
        return [(f"{row.capability} ({mode})", {**record, "metrics": m}) for mode, m in modes.items()]
    if isinstance(modes, list) and modes and all(isinstance(m, str) for m in modes):
        # glassloc-bench protocol: metrics per mode as prefixes, <mode>_<key> with "-" written "_"
        oracles = set(params.get("oracle_modes", []))
        out = []
        for mode in modes:
            prefix = mode.replace("-", "_") + "_"
            m = {k.removeprefix(prefix): v for k, v in record.get("metrics", {}).items() if k.startswith(prefix)}
            label = f"{mode}, oracle" if mode in oracles else ("the system" if mode == "dlv" else mode)
            if suffix := stem.removeprefix(row.benchmark).lstrip("_"):  # protocol_unseen: other scenes
                label += f", {suffix} scenes"
            out.append((f"{row.capability} ({label})", {**record, "metrics": m}))
        return out
    mode = params.get("mode") or stem.removeprefix(row.benchmark).lstrip("_")
    metrics = record.get("metrics", {})
    keys = [f.key for f in row.figures if not f.key.startswith("params.")]
    if not mode and not any(k in metrics for k in keys):  # metrics per mode as suffixes: success_rate_<mode>
        suffixed: dict[str, dict] = {}
        for name, value in metrics.items():
            for key in keys:
                if name.startswith(key + "_"):
                    suffixed.setdefault(name.removeprefix(key + "_"), {})[key] = value
        if suffixed:
            return [(f"{row.capability} ({m})", {**record, "metrics": v}) for m, v in suffixed.items()]
    return [(f"{row.capability} ({mode})" if mode else row.capability, record)]


def table_rows(records: dict[str, dict], folder: Path, readme: Path) -> list[list[str]]:
    rows: list[list[str]] = []
    claimed: set[str] = set()
    for row in ROWS:
        for stem in _stems(records, row):
            claimed.add(stem)
            for capability, record in _mode_records(stem, records[stem], row):
                figures = [f.text(v) for f in row.figures if (v := f.value(record)) is not None]
                if not figures:
                    continue
                text = ", ".join(figures) + (f" {row.note}" if row.note else "")
                if record.get("params", {}).get("quick"):
                    text += " (quick run)"
                rows.append([capability, text, run_date(record), link(folder, stem, readme)])
    for stem, record in records.items():
        if stem in claimed:
            continue
        metrics = [(k, v) for k, v in record["metrics"].items() if isinstance(v, int | float)][:GENERIC_FIGURES]
        text = ", ".join(f"{k} {num(v)}" for k, v in metrics)
        rows.append([stem, text, run_date(record), link(folder, stem, readme)])
    return rows


def tests_row(tests: int | None, junit: Path | None, readme: Path) -> list[str] | None:
    where = f"[scripts/test]({Path(_relpath(ROOT / 'scripts' / 'test', readme.parent)).as_posix()})"
    if junit is not None:
        try:
            root = ET.parse(junit).getroot()
        except (OSError, ET.ParseError) as exc:
            raise SystemExit(f"status_table: cannot read the junit file {junit}: {exc}") from None
        suites = [root] if root.tag == "testsuite" else list(root.iter("testsuite"))
        total = sum(int(s.get("tests", 0)) for s in suites)
        failed = sum(int(s.get("failures", 0)) + int(s.get("errors", 0)) for s in suites)
        skipped = sum(int(s.get("skipped", 0)) for s in suites)
        stamp = next((s.get("timestamp") for s in suites if s.get("timestamp")), None)
        date = (stamp or dt.datetime.now(dt.UTC).isoformat())[:10]
        text = f"{total - failed - skipped} passed, {failed} failed, {skipped} skipped or xfail (pytest, not e2e)"
        return ["tests (`scripts/test`)", text, date, where]
    if tests is not None:
        date = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d")
        return ["tests (`scripts/test`)", f"{tests} tests (pytest, not e2e)", date, where]
    return None


def existing_tests_row(text: str) -> list[str] | None:
    if BEGIN not in text or END not in text:
        return None
    for line in text.split(BEGIN, 1)[1].split(END, 1)[0].splitlines():
        cells = [c.strip().replace("\\|", "|") for c in line.strip().strip("|").split(" | ")]
        if len(cells) == 4 and cells[0].startswith("tests ("):
            return cells
    return None


def render(rows: list[list[str]]) -> str:
    for cells in rows:
        for cell in cells:
            if len(cell) > MAX_CELL:
                raise SystemExit(f"status_table: a cell is {len(cell)} characters (limit {MAX_CELL}): {cell[:80]}...")
    lines = ["| capability | latest figures | date | benchmark |", "|---|---|---|---|"]
    lines += ["| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |" for cells in rows]
    return "\n".join(lines)


def rewrite(text: str, table: str) -> str:
    if text.count(BEGIN) != 1 or text.count(END) != 1 or text.index(BEGIN) > text.index(END):
        raise SystemExit(f"status_table: the README needs one {BEGIN} line before one {END} line")
    head, rest = text.split(BEGIN)
    _, tail = rest.split(END)
    return f"{head}{BEGIN}\n{table}\n{END}{tail}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--readme", type=Path, default=ROOT / "README.md")
    ap.add_argument("--benchmarks", type=Path, default=ROOT / "docs" / "benchmarks")
    count = ap.add_mutually_exclusive_group()
    count.add_argument("--tests", type=int, help="number of tests to report (e.g. from scripts/test)")
    count.add_argument("--junit", type=Path, help="pytest --junitxml file to count tests from")
    ap.add_argument("--check", action="store_true", help="exit 1 if the README's table differs; write nothing")
    args = ap.parse_args(argv)
    rows = table_rows(load_records(args.benchmarks), args.benchmarks, args.readme)
    if (tests := tests_row(args.tests, args.junit, args.readme)) is not None:
        rows.insert(0, tests)
    text = args.readme.read_text()
    if args.check and tests is None and (kept := existing_tests_row(text)) is not None:
        rows.insert(0, kept)  # --check compares the benchmark rows; a count is only ever given, never derived
    new = rewrite(text, render(rows))
    if args.check:
        if new != text:
            print(f"status_table: {args.readme} is out of date; run scripts/status_table.py", file=sys.stderr)
            return 1
        return 0
    if len(new.encode()) > MAX_README_BYTES:
        print(
            f"status_table: warning: {args.readme} is {len(new.encode())} bytes (> {MAX_README_BYTES})", file=sys.stderr
        )
    args.readme.write_text(new)
    print(f"status_table: wrote {len(rows)} rows into {args.readme}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

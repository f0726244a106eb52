"""scripts/status_table.py regenerates the README's status table from the benchmark JSON files, within the limits."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "status_table.py"
BEGIN, END = "<!-- status:begin -->", "<!-- status:end -->"


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, timeout=60)


def table_cells(text: str) -> list[list[str]]:
    body = text.split(BEGIN)[1].split(END)[0]
    return [[c.strip() for c in line.strip().strip("|").split(" | ")] for line in body.strip().splitlines()[2:]]


@pytest.fixture
def copy(tmp_path):
    """README.md and docs/benchmarks/*.json copied, the table between the markers replaced by a stale one."""
    bench = tmp_path / "docs" / "benchmarks"
    bench.mkdir(parents=True)
    for f in (ROOT / "docs" / "benchmarks").glob("*.json"):
        shutil.copy(f, bench)
        if f.with_suffix(".md").is_file():
            shutil.copy(f.with_suffix(".md"), bench)
    text = (ROOT / "README.md").read_text()
    head, rest = text.split(BEGIN)
    stale = f"{head}{BEGIN}\n| capability | latest figures | date | benchmark |\n|---|---|---|---|\n"
    stale += "| old | 1 | x | y |\n"
    readme = tmp_path / "README.md"
    readme.write_text(stale + END + rest.split(END)[1])
    return readme, bench


def test_the_committed_readme_is_within_the_limits_and_its_table_is_current():
    text = (ROOT / "README.md").read_text()
    assert len(text.encode()) <= 10 * 1024
    cells = [
        c.strip() for line in text.splitlines() if line.startswith("|") for c in line.strip().strip("|").split(" | ")
    ]
    assert max(len(c) for c in cells) <= 300
    assert run("--check").returncode == 0, "README's status table is stale: run scripts/status_table.py"


def test_the_table_is_regenerated_from_the_json_files(copy):
    readme, bench = copy
    result = run("--readme", str(readme), "--benchmarks", str(bench), "--tests", "123")
    assert result.returncode == 0, result.stderr
    text = readme.read_text()
    rows = table_cells(text)
    assert "old" not in [r[0] for r in rows]
    assert rows[0][:2] == ["tests (`scripts/test`)", "123 tests (pytest, not e2e)"]
    by_name = {r[0]: r for r in rows}
    dlv = json.loads((bench / "dlv.json").read_text())
    best = next(r for name, r in by_name.items() if name.startswith("DLV, best options"))
    default = next(r for name, r in by_name.items() if name.startswith("DLV, node defaults"))
    assert f"{100 * dlv['metrics']['plane_within_resolution_fraction']:.1f} %" in best[1]
    assert f"{dlv['params']['glass_eq3_two_viewpoints']['voxel_auc']:.2f}" in default[1]
    assert best[2] == dlv["machine"]["date"][:10] and best[3] == "[dlv.md](docs/benchmarks/dlv.md)"
    assert len(text.encode()) <= 10 * 1024 and max(len(c) for r in rows for c in r) <= 300
    assert run("--readme", str(readme), "--benchmarks", str(bench), "--tests", "123", "--check").returncode == 0


def test_a_changed_figure_changes_the_row_and_check_says_so(copy):
    readme, bench = copy
    assert run("--readme", str(readme), "--benchmarks", str(bench)).returncode == 0
    record = json.loads((bench / "arm.json").read_text())
    record["metrics"]["ik_success_rate"] = 0.5
    record["machine"]["date"] = "2030-01-02T00:00:00Z"
    (bench / "arm.json").write_text(json.dumps(record))
    assert run("--readme", str(readme), "--benchmarks", str(bench), "--check").returncode == 1
    assert run("--readme", str(readme), "--benchmarks", str(bench)).returncode == 0
    arm = next(r for r in table_cells(readme.read_text()) if r[0].startswith("Fetch arm"))
    assert "IK 50.0 %" in arm[1] and arm[2] == "2030-01-02"


def test_missing_files_give_no_row_and_unknown_benchmarks_a_generic_one(copy):
    readme, bench = copy
    (bench / "lytro.json").unlink()
    machine = {"date": "2030-03-04T00:00:00Z"}
    (bench / "protocol_services.json").write_text(
        json.dumps({"benchmark": "protocol", "machine": machine, "params": {"mode": "services"},
                    "metrics": {"success_rate": 0.25, "trials": 40}})
    )  # fmt: skip
    (bench / "reliability.json").write_text(
        json.dumps({"benchmark": "reliability", "machine": machine, "params": {}, "metrics": {"faults_survived": 9}})
    )
    (bench / "notes.json").write_text(json.dumps({"rows": []}))  # not glassloc-bench form: ignored
    assert run("--readme", str(readme), "--benchmarks", str(bench)).returncode == 0
    by_name = {r[0]: r for r in table_cells(readme.read_text())}
    assert not any(name.startswith("Lytro") for name in by_name)
    assert by_name["pick protocol (services)"][1] == "grasp success 25.0 % (paper 81 %), 40 trials"
    assert by_name["reliability"][1] == "faults_survived 9" and "notes" not in by_name
    assert not any(name.startswith("tests") for name in by_name)


def test_protocol_modes_from_params_or_metric_prefixes(copy):
    readme, bench = copy
    machine = {"date": "2030-03-04T00:00:00Z"}
    (bench / "protocol.json").write_text(
        json.dumps({"benchmark": "protocol", "machine": machine,
                    "params": {"modes": ["dlv", "gt-grasps"], "oracle_modes": ["gt-grasps"]},
                    "metrics": {"success_rate": 0.5, "dlv_success_rate": 0.5, "dlv_trials": 20,
                                "dlv_median_perception_s": 4.25, "gt_grasps_success_rate": 1.0}})
    )  # fmt: skip
    assert run("--readme", str(readme), "--benchmarks", str(bench)).returncode == 0
    by_name = {r[0]: r for r in table_cells(readme.read_text())}
    assert by_name["pick protocol (the system)"][1] == "grasp success 50.0 % (paper 81 %), 20 trials, perception 4.2 s"
    assert by_name["pick protocol (gt-grasps, oracle)"][1] == "grasp success 100.0 % (paper 81 %)"
    (bench / "protocol.json").write_text(
        json.dumps({"benchmark": "protocol", "machine": machine,
                    "params": {"modes": {"oracle": {"success_rate": 1.0}, "system": {"success_rate": 0.1}}},
                    "metrics": {"success_rate": 0.1}})
    )  # fmt: skip
    assert run("--readme", str(readme), "--benchmarks", str(bench)).returncode == 0
    by_name = {r[0]: r for r in table_cells(readme.read_text())}
    assert by_name["pick protocol (oracle)"][1] == "grasp success 100.0 % (paper 81 %)"
    assert by_name["pick protocol (system)"][1] == "grasp success 10.0 % (paper 81 %)"


def test_the_test_count_comes_from_a_junit_file(copy, tmp_path):
    readme, bench = copy
    junit = tmp_path / "junit.xml"
    junit.write_text(
        '<testsuites><testsuite name="pytest" tests="12" failures="1" errors="0" skipped="2" '
        'timestamp="2030-05-06T07:08:09"></testsuite></testsuites>'
    )
    assert run("--readme", str(readme), "--benchmarks", str(bench), "--junit", str(junit)).returncode == 0
    tests = table_cells(readme.read_text())[0]
    assert tests[1].startswith("9 passed, 1 failed, 2 skipped") and tests[2] == "2030-05-06"


def test_a_readme_without_markers_is_refused(tmp_path):
    (tmp_path / "README.md").write_text("no table here\n")
    result = run("--readme", str(tmp_path / "README.md"))
    assert result.returncode != 0 and "status:begin" in result.stderr

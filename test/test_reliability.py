"""Graph test: the CI-sized part of ``glassloc-bench reliability`` (docs/reliability.md) on the light graph.

fetch_bridge + lightfield_player + dlv_builder + grasp_detector (untrained tiny LeNet) + arm_executor as processes
on a private loopback domain, driven by the benchmark's own code: every listed bad request (services, the pick
action, parameter sets) and a few generated ones must be refused with a reason while the nodes stay up and answer
good requests correctly (the detector alternating no-grasp and grasp answers among them); a second goal is
rejected, a cancel at each stage ends CANCELED with the arm stopped and ``~/state`` not ERROR, a ``~/stop`` during a
viewpoint move ends it ABORTED with the arm at rest and no joint above its velocity limit, two clients at once both
get answers; the detector killed mid-detection fails the goal at once with a reason and a restart of it alone
brings the next goal through; silent joint states stop a motion with a reason.
"""

from __future__ import annotations

import pytest

from glassloc_msgs.action import Pick
from glassloc_sim.benchmarks import reliability as rel

pytestmark = [pytest.mark.graph, pytest.mark.timeout(900)]


def test_bad_requests_concurrency_and_faults(graph, tmp_path):
    g = rel.Graph(graph)
    pick = rel.start_light_graph(g, tmp_path)
    refs = rel.make_refs(g)
    cases = rel.listed_cases(refs) + rel.param_cases(rel.PARAM_FAULTS) + rel.generated_cases(refs, 40)
    cases.sort(key=lambda c: c.target)
    hostile = rel.HostileRunner(g, pick, refs, print)
    hostile.run(cases, stop_after=1)  # a bug that came back fails the test at once, not after every case
    mishandled = [r for r in hostile.records if not r["handled"]]
    assert not mishandled, mishandled
    assert {r["target"] for r in hostile.records} >= {rel.MOVE, rel.GRASP, rel.BUILD, rel.DETECT, rel.PICK}
    failed_good = [c for c in hostile.good_checks if not c["ok"]]
    assert not failed_good, failed_good
    assert not g.crashes, g.crashes

    checks = rel.run_concurrency(g, pick, refs, print)
    assert all(c["ok"] for c in checks), [c for c in checks if not c["ok"]]
    tested = [c["check"] for c in checks if c.get("cancel_tested")]
    assert {"cancel while moving_to_viewpoint", "cancel while capturing"} <= set(tested), checks

    goal = Pick.Goal(viewpoint_names=["left", "right"], max_attempts=1)
    for scenario in (
        rel.fault_kill_mid_stage(g, pick, "grasp_detector", "detecting", Pick.Result.NO_GRASP,
                                 ("went away", "not available"), goal, 240.0),
        rel.fault_joint_states_stop(g, pick),
    ):  # fmt: skip
        assert scenario.survived, scenario
    assert not g.crashes, g.crashes

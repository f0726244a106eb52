#!/usr/bin/env python3
"""Study: how many of a scene's objects the tray takes, by planning alone (no physics, no perception).

For each scene spec and each spacing of the tray's release positions (``place_step_m`` of
``arm.pick_place.plan_tray_pick``; 0.04 m is the shipped one): start with every object resting where the spec
puts it (settled in pybullet), the arm at the last capture viewpoint of a ``dlv`` pick (``ring_p60``), the
executor's table, tray, release order (``pack``) and drop. Then, pick after pick, try the ground-truth grasps of
the objects still on the table (``protocol.grasps.ground_truth_grasps``, the ``gt-grasps`` oracle's, in its
order, at most MAX_TRIES per pick) against the true shapes of the other objects and of those already released,
as ``plan_tray_pick`` plans them. The first grasp that plans moves its object: its shape goes where the plan
releases it; the next pick starts from the same viewpoint, as a pick that perceives again does. The scene ends
when no grasp plans. Counted per spec and spacing: objects released, and why the last pick was refused (every
release pose collided with a released object, or with the tray or out of reach, or the grasp itself did not
plan).

This isolates the executor's share of the declutter rate: a pick that no release pose admits ends the protocol's
run early in every mode. It ignores what physics does on the tray (a glass knocked over by a later release).

Records go to ``CACHE/<spec>.json`` (a rerun skips specs already there), the summary to
``OUT/arm_tray_capacity.json`` and ``.md``, the tray seen from above to ``OUT/arm_tray_capacity.png``.
``.venv/bin/python studies/arm_tray_capacity.py SPEC.yaml ... [--out docs/studies/results] [--cache
out/arm_tray_capacity]``.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "glassloc_ros"), str(ROOT / "glassloc_sim")]

import numpy as np  # noqa: E402
import spec_records  # noqa: E402  (studies/spec_records.py: the shared command line and cache)

STEPS_M = (0.04, 0.03, 0.02)  # the first is the shipped PLACE_STEP_M
MAX_TRIES = 20  # grasps tried per pick: the pick action's max_attempts
START_VIEWPOINT = "ring_p60"


def _setup():
    import yaml

    from glassloc_ros.arm.description import config_dir
    from glassloc_ros.arm.grasp_plan import GraspPlanConfig, GraspPlanner
    from glassloc_ros.arm.kinematics import FetchKinematics
    from glassloc_ros.arm.pick_place import fixed_scene
    from glassloc_ros.arm.trajectory import TrajectoryLimits
    from glassloc_ros.arm.viewpoints import load_viewpoints
    from glassloc_ros.world import load_world

    p = yaml.safe_load((config_dir() / "arm_executor.yaml").read_text())["arm_executor"]["ros__parameters"]
    world = load_world()
    table, tray, top = fixed_scene({**world.executor_scene(), **p})
    kin = FetchKinematics()
    limits = TrajectoryLimits.fetch(velocity_scale=float(p["velocity_scale"]), acceleration=p["acceleration_limits"],
                                    jerk=p["jerk_limits"])  # fmt: skip
    planner = GraspPlanner(kin, limits, GraspPlanConfig(gripper_force_n=float(p["gripper_force_n"])))
    kin.set_obstacles([table, *tray.boxes()])
    ik = kin.solve_ik(load_viewpoints()[START_VIEWPOINT], frame="lf_camera_optical", q_seed=np.zeros(8), restarts=30)
    kin.set_obstacles([])
    if not ik.success:
        raise RuntimeError(f"{START_VIEWPOINT} not reachable: {ik.reason}")
    return world, planner, table, tray, top, ik.q, p


def _footprint(obstacles) -> list[list[float]]:
    """Top-down outline (base_link x, y in mm, convex hull) of a released object's shape; [] if none."""
    import cv2

    from glassloc_ros.arm.pick_place import shape_points

    if not obstacles:
        return []
    xy = np.concatenate([shape_points(o)[:, :2] for o in obstacles]) * 1000.0
    return np.round(cv2.convexHull(xy.astype(np.float32))[:, 0], 1).tolist()


def picture(records: dict, tray, path: Path) -> None:
    """Top-down tray panels, one row per spec whose count changes with the spacing, one column per spacing:
    the tray's inner outline and the released objects' outlines (labelled in release order)."""
    import cv2

    from glassloc_ros.grasp.pictures import write_png

    steps = [f"{s:.2f}" for s in STEPS_M]
    specs = [k for k, r in sorted(records.items()) if len({r[s]["released"] for s in steps}) > 1][:4]
    if not specs:
        return
    px = 1.4  # pixels per mm
    sx, sy = (float(v) * 1000.0 for v in tray.size[:2])
    cx, cy = (float(v) * 1000.0 for v in tray.T_base_tray[:2, 3])
    w, h, pad = int(sy * px) + 20, int(sx * px) + 20, 10
    img = np.full((len(specs) * (h + 22) + 4, len(steps) * (w + 6) + 4, 3), 255, np.uint8)

    def to_px(x, y, ox, oy):  # base_link mm -> panel pixels: robot at the bottom, +y (left of the robot) left
        return int(ox + pad + (cy + sy / 2 - y) * px), int(oy + pad + (cx + sx / 2 - x) * px)

    colours = [(60, 180, 60), (200, 120, 40), (40, 120, 220), (160, 60, 160), (40, 180, 200)]
    for i, spec in enumerate(specs):
        for j, step in enumerate(steps):
            ox, oy = 4 + j * (w + 6), 22 + i * (h + 22)
            r = records[spec][step]
            cv2.putText(img, f"{spec} {step} m: {r['released']}/{r['objects']}", (ox, oy - 6),
                        cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1)  # fmt: skip
            cv2.rectangle(img, to_px(cx + sx / 2, cy + sy / 2, ox, oy), to_px(cx - sx / 2, cy - sy / 2, ox, oy),
                          (0, 0, 0), 1)  # fmt: skip
            for k, pk in enumerate(p for p in r["picks"] if p.get("footprint")):
                poly = np.array([to_px(x, y, ox, oy) for x, y in pk["footprint"]], np.int32)
                cv2.polylines(img, [poly], True, colours[k % len(colours)], 2)
                c = poly.mean(axis=0).astype(int)
                cv2.putText(img, f"{k + 1}{pk['object'][:2]}", (int(c[0]) - 8, int(c[1]) + 4),
                            cv2.FONT_HERSHEY_SIMPLEX, 0.35, colours[k % len(colours)], 1)  # fmt: skip
    write_png(path, img)


def _reason(pp) -> str:
    r = pp.plan.reason
    if "overlap an object already there" in r or ("place poses failed" in r and "obstacle:placed" in r):
        return "release: a released object"
    if "place poses failed" in r:
        return "release: reach or tray"
    return f"grasp: {pp.plan.failed_stage or 'planning'}"


def spec_record(spec, setup, progress=print) -> dict:
    from glassloc_ros.arm.pick_place import PickScene, PlaceOrder, plan_tray_pick
    from glassloc_sim.bridge.pick import object_obstacle
    from glassloc_sim.protocol.grasps import ground_truth_grasps
    from glassloc_sim.protocol.table import table_state
    from glassloc_sim.scenes.generate import settle

    world, planner, table, tray, top, q0, p = setup
    spec, _ = settle(spec)  # resting poses, as the protocol's runs start (without its perturbation)
    T_bw = np.linalg.inv(world.T_world_base)
    poses = {f"{o.name}_{o.id}": o.pose.matrix() for o in spec.objects}
    out = {}
    for step in STEPS_M:
        on_table, placed, picks = dict(poses), [], []  # every pick starts at the last viewpoint, q0
        t0 = time.process_time()
        while on_table:
            state = table_state(on_table, spec)
            objects = {k: object_obstacle(s.name, T_bw @ on_table[k], key=k) for k, s in state.items()}
            objects.update({o.name: o for o in placed})
            scene = PickScene([table], tray, top, objects)
            reasons, texts, done = [], [], None
            for g in ground_truth_grasps(on_table, state, world)[:MAX_TRIES]:
                G = T_bw @ g.T_world_grasp
                pp = plan_tray_pick(planner, q0, G, g.width_m, scene, target_key=g.key, place_step_m=step,
                                    order=PlaceOrder(p["place_order"]), drop_m=float(p["place_drop_m"]))  # fmt: skip
                if pp.success:
                    done = (g.key, G, pp)
                    break
                reasons.append(_reason(pp))
                texts.append(pp.plan.reason)
            if done is None:
                why = max(set(reasons), key=reasons.count)
                picks.append({"object": None, "refused": len(reasons), "why": why,
                              "example": texts[reasons.index(why)][:400]})  # fmt: skip
                break
            key, G, pp = done
            new = pp.released(planner.kin, G, f"placed_{len(placed)}")
            placed += new
            picks.append({"object": key, "refused": len(reasons), "footprint": _footprint(new)})
            del on_table[key]
        n = sum(1 for k in picks if k["object"])
        out[f"{step:.2f}"] = {"released": n, "objects": len(poses), "picks": picks,
                              "cpu_s": round(time.process_time() - t0, 1)}  # fmt: skip
        progress(f"  step {step:.2f} m: {n}/{len(poses)} released ({out[f'{step:.2f}']['cpu_s']} s CPU)")
    return out


def summarise(records: dict) -> dict:
    total = {}
    for step in (f"{s:.2f}" for s in STEPS_M):
        rel = sum(r[step]["released"] for r in records.values())
        objs = sum(r[step]["objects"] for r in records.values())
        why = {}
        for r in records.values():
            for pk in r[step]["picks"]:
                if pk["object"] is None:
                    why[pk["why"]] = why.get(pk["why"], 0) + 1
        total[step] = {"released": rel, "objects": objs, "rate": round(rel / max(objs, 1), 3), "ended_by": why,
                       "per_spec": {s: r[step]["released"] for s, r in records.items()}}  # fmt: skip
    return total


def markdown(summary: dict, records: dict) -> str:
    specs = sorted(records)
    lines = ["| place_step_m | released / objects | ended by | " + " | ".join(specs) + " |",
             "|---|---|---|" + "---|" * len(specs)]  # fmt: skip
    for step, t in summary.items():
        why = ", ".join(f"{k} {v}" for k, v in sorted(t["ended_by"].items())) or "-"
        per = " | ".join(f"{t['per_spec'][s]}/{records[s][step]['objects']}" for s in specs)
        lines.append(f"| {step} | {t['released']}/{t['objects']} ({t['rate']:.2f}) | {why} | {per} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    from glassloc_sim.scenes.spec import load_scene

    args = spec_records.parser(__doc__, "arm_tray_capacity").parse_args(argv)
    args.cache.mkdir(parents=True, exist_ok=True)
    setup = _setup()
    records = {}
    for path in args.specs:
        make = lambda path=path: spec_record(load_scene(path), setup, progress=lambda m: print(m, flush=True))  # noqa: E731
        records[path.stem] = spec_records.cached(args.cache / f"{path.stem}.json", make, f"{path.stem}:")
    summary = summarise(records)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "arm_tray_capacity.json").write_text(json.dumps({"summary": summary, "specs": records}, indent=1))
    (args.out / "arm_tray_capacity.md").write_text(markdown(summary, records))
    picture(records, setup[3], args.out / "arm_tray_capacity.png")
    print(markdown(summary, records))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

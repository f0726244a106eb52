"""``glassloc-bench arm``: IK success and time, trajectory planning time and limit checks, simulated pick cycles.

- IK: random collision-free configurations' grasp_link poses as targets (reachable by construction), solved
  from a fixed seed (the zero configuration) with restarts; success = within 0.1 mm / 1 mrad, in limits,
  collision-free.
- Trajectories: Ruckig segments between random start/goal pairs, every one validated (position, velocity,
  acceleration, jerk); planning time includes sampling at 100 Hz.
- Sim picks: each of the paper's five objects alone on the table, ground-truth grasp, pick and place on the
  tray in the pybullet Fetch; success = at rest inside the tray, on its floor; cycle = simulated seconds of motion.
- Clutter (extra keys ``sim_clutter_*``): the paper's fixed scene E (3 objects) cleared object by object, release
  positions filling the tray far and lateral first (``PlaceOrder.PACK``); the full run also repeats it with the
  nearest-the-centre order for comparison (``params.clutter_centre_order_success``). ``clutter_tray.png``: the
  tray seen from above after the PACK run, with the objects' bounding shapes.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from glassloc_ros.arm import FetchKinematics
from glassloc_ros.arm.trajectory import TrajectoryLimits, plan_segment, validate_trajectory
from glassloc_ros.arm.viewpoints import load_viewpoints
from glassloc_sim.glassware import OBJECT_NAMES, make_object


def run(*, quick: bool, out_dir: Path, progress: Callable[[str], None]) -> dict:
    from glassloc_sim.bridge import FetchSim
    from glassloc_sim.bridge.pick import run_pick

    rng = np.random.default_rng(1234)
    kin = FetchKinematics()
    n_ik = 100 if quick else 1000
    n_traj = 200 if quick else 1000
    ik_ok, ik_ms = 0, []
    done = 0
    while done < n_ik:
        q = kin.random_configuration(rng)
        if kin.in_collision(q):
            continue
        done += 1
        r = kin.solve_ik(kin.frame_pose(q), q_seed=np.zeros(8), rng=rng)
        ik_ms.append(r.solve_s * 1e3)
        ik_ok += r.success
        if done % 100 == 0:
            progress(f"IK {done}/{n_ik}: {ik_ok} solved")
    limits = TrajectoryLimits.fetch()
    violations, plan_ms, dur_err = 0, [], 0.0
    for i in range(n_traj):
        a, b = kin.random_configuration(rng), kin.random_configuration(rng)
        t0 = time.perf_counter()
        r = plan_segment(a, b, limits)
        plan_ms.append((time.perf_counter() - t0) * 1e3)
        violations += len(validate_trajectory(r.trajectory, limits, max_violations=10**6).violations)
        dur_err = max(dur_err, abs(r.trajectory.duration - r.ruckig_duration_s))
        if (i + 1) % 200 == 0:
            progress(f"trajectories {i + 1}/{n_traj}: {violations} violations")
    q_view = kin.solve_ik(load_viewpoints()["left"], frame="lf_camera_optical", q_seed=np.zeros(8)).q
    picks, cycles, per_object = 0, [], {}
    objects = OBJECT_NAMES
    for name in objects:
        obj = make_object(name)
        with FetchSim() as sim:
            sim.set_arm_positions(q_view)
            T = np.eye(4)
            T[:3, 3] = [0.03, 0.02, 0.0005 - obj.vertices[:, 2].min()]
            sim.add_object(name, name, T)
            sim.step(120)
            out = run_pick(sim, name, kin=kin)
        picks += out.success
        per_object[name] = out.success
        if out.success:
            cycles.append(out.cycle_s)
        progress(f"pick {name}: {'ok' if out.success else 'FAILED: ' + out.reason[:160]}")
    # Clutter: the paper's fixed scene E (wine cup, tall cup, spoon) cleared object by object.
    from glassloc_sim.bridge.pick import run_scene_picks
    from glassloc_sim.scenes import load_scene

    scene_file = _scene_file("scene_e.yaml")
    from glassloc_ros.arm.pick_place import PlaceOrder
    from glassloc_sim.bridge.pick import pick_scene

    centre_rate = None
    for order in (PlaceOrder.PACK,) if quick else (PlaceOrder.PACK, PlaceOrder.CENTRE):
        with FetchSim(load_scene(scene_file)) as sim:
            sim.set_arm_positions(q_view)
            sim.step(240)
            n_clutter = len(sim.objects)
            res = run_scene_picks(sim, kin=kin, progress=progress, order=order)
            if order is PlaceOrder.PACK:
                clutter = res
                _plot_tray(out_dir, pick_scene(sim))
            else:
                centre_rate = sum(v.success for v in res.values()) / n_clutter
                progress(f"clutter with the centre-first order: {centre_rate:.2f}")
    clutter_ok = {k: bool(v.success) for k, v in clutter.items()}
    clutter_cycles = [v.cycle_s for v in clutter.values() if v.success]
    for k, v in clutter.items():
        if not v.success:
            progress(f"clutter {k}: FAILED: {v.reason[:200]}")
    _plot(out_dir, ik_ms, plan_ms, {**per_object, **{f"E:{k}": v for k, v in clutter_ok.items()}})
    return {
        "params": {
            "ik_targets": n_ik,
            "trajectory_pairs": n_traj,
            "objects": list(objects),
            "velocity_scale": 0.5,
            "ruckig_duration_max_abs_diff_s": dur_err,
            "per_object_pick_success": per_object,
            "clutter_scene": "config/scenes/scene_e.yaml",
            "clutter_per_object_success": clutter_ok,
            "clutter_place_order": "pack",
            "clutter_centre_order_success": centre_rate,
        },
        "metrics": {
            "ik_success_rate": ik_ok / n_ik,
            "ik_median_ms": float(np.median(ik_ms)),
            "trajectory_limit_violations": int(violations),
            "trajectory_plan_median_ms": float(np.median(plan_ms)),
            "sim_pick_success": picks / len(objects),
            "sim_pick_cycle_s": float(np.median(cycles)) if cycles else float("nan"),
            "sim_clutter_pick_success": sum(clutter_ok.values()) / n_clutter,
            "sim_clutter_pick_cycle_s": float(np.median(clutter_cycles)) if clutter_cycles else float("nan"),
        },
    }


def _scene_file(name: str) -> Path:
    """config/scenes/<name> from $GLASSLOC_ROOT, the working directory or the source tree (installed copies of
    this module live elsewhere)."""
    import os

    roots = [os.environ.get("GLASSLOC_ROOT", ""), os.getcwd(), str(Path(__file__).resolve().parents[3])]
    for root in filter(None, roots):
        f = Path(root) / "config" / "scenes" / name
        if f.is_file():
            return f
    raise FileNotFoundError(f"config/scenes/{name} not found under $GLASSLOC_ROOT, the cwd or the source tree")


def _plot(out_dir: Path, ik_ms, plan_ms, per_object) -> None:
    import cv2

    out_dir.mkdir(parents=True, exist_ok=True)
    H, W = 240, 640
    img = np.full((H, W, 3), 255, np.uint8)
    for k, (data, label) in enumerate(((ik_ms, "IK solve ms"), (plan_ms, "trajectory plan ms"))):
        x0 = 20 + k * 320
        hist, edges = np.histogram(data, bins=30)
        hmax = max(hist.max(), 1)
        for i, h in enumerate(hist):
            x = x0 + i * 9
            cv2.rectangle(img, (x, H - 30), (x + 7, H - 30 - int(170 * h / hmax)), (180, 90, 30), -1)
        cv2.putText(img, f"{label}: {edges[0]:.2f}..{edges[-1]:.2f}", (x0, H - 10), 0, 0.4, (0, 0, 0), 1)
    txt = "  ".join(f"{n}:{'ok' if v else 'x'}" for n, v in per_object.items())
    cv2.putText(img, txt, (20, 20), 0, 0.4, (0, 0, 0), 1)
    cv2.imwrite(str(out_dir / "arm_benchmark.png"), img)


def _plot_tray(out_dir: Path, scene) -> None:
    """Top view of the tray (base_link x up the image, 2 px/mm) with every object's bounding-shape footprint."""
    import cv2

    from glassloc_ros.arm.pick_place import shape_points

    out_dir.mkdir(parents=True, exist_ok=True)
    tray = scene.tray
    s, H, W = 2000.0, 600, 800
    c = tray.T_base_tray[:3, 3]

    def px(p):  # base xy -> image (x forward = up, y left = left)
        return int(W / 2 - (p[1] - c[1]) * s), int(H / 2 - (p[0] - c[0]) * s)

    img = np.full((H, W, 3), 255, np.uint8)
    for b in tray.boxes()[1:]:
        pts = shape_points(b)
        cv2.rectangle(img, px(pts.min(axis=0)), px(pts.max(axis=0)), (60, 60, 60), -1)
    for key, ob in scene.objects.items():
        pts = shape_points(ob)[:, :2]
        hull = cv2.convexHull(np.array([px(p) for p in pts], np.int32))
        inside = tray.contains(ob.T_base_obj[:3, 3], above_floor_m=0.2)
        cv2.polylines(img, [hull], True, (40, 160, 40) if inside else (40, 40, 200), 2)
        cv2.putText(img, key, tuple(int(v) for v in hull[:, 0].mean(axis=0)), 0, 0.45, (0, 0, 0), 1)
    cv2.putText(img, "robot this way (down)", (10, H - 10), 0, 0.45, (0, 0, 0), 1)
    cv2.imwrite(str(out_dir / "clutter_tray.png"), img)

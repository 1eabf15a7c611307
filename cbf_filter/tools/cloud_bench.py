"""``cbf-filter cloud-bench``: the depth-cloud path measured on the simulated camera.

Prints, for a ``--width`` × ``--height`` frame of a scene and the Gen3 (the
mock camera's ray caster, noise and dropouts on):

1. preprocessing per cloud (parse of the packed PointCloud2 buffer, crops,
   voxels, self-filter; median and p99 over ``--repeats``), with the
   ``np.unique`` voxel count beside the ``np.bincount`` one as the reference;
2. the self-filter against the ray caster's ground truth (arm points
   removed; obstacle points farther than ``padding`` removed, must be 0);
3. the distance query per tick for each representation (KD-tree, distance
   field; build per cloud, one configuration, a batch of ``--samples``),
   coal's OcTree per body query, and the scene's primitive pairs
   (``DistanceModel``) per configuration as the reference, with the
   bounds' gap to the exact distance.

Figures depend on the machine's load: say which machine when quoting them.
"""
from __future__ import annotations

import argparse
import json
import time
from typing import Callable, Sequence

import numpy as np
from tqdm import tqdm

from cbf_filter.core.obstacles.cloud import preprocess as prep
from cbf_filter.core.obstacles.cloud.arm import ArmBodies
from cbf_filter.core.obstacles.cloud.camera import DepthCamera, arm_targets, look_at, scene_targets
from cbf_filter.core.distance.cloud_clearance import REPRESENTATIONS, exact_body_distances
from cbf_filter.core.obstacles.cloud.groundtruth import measure_self_filter
from cbf_filter.core.obstacles.cloud.pipeline import CloudPipeline
from cbf_filter.core.obstacles.cloud.pointcloud import XYZ_FIELDS, pack_xyz, parse_xyz
from cbf_filter.core.obstacles.cloud.preprocess import CloudConfig
from cbf_filter.core.obstacles.cloud.selffilter import SelfFilter
from cbf_filter.tools.robot_args import RobotFiles, add_robot_args

#: Camera placements (eye, target) of the benchmark: beside the arm, and high behind it.
VIEWS = {"side": ([0.4, -1.4, 0.8], [0.35, 0.0, 0.35]),
         "back": ([-0.9, 0.9, 1.2], [0.35, 0.0, 0.35])}


#: cap of the pruned batch (m): clearances above it are not resolved.
PRUNE_CAP = 0.05


def _stats(times: Sequence[float]) -> dict:
    a = np.asarray(times) * 1e3
    return {"median_ms": float(np.median(a)), "p99_ms": float(np.percentile(a, 99))}


def _timed(f: Callable, repeats: int, cpu: list | None = None) -> tuple[list[float], object]:
    """Wall-clock times of ``repeats`` calls (and their CPU times into ``cpu``:
    on a loaded machine the process waits for a core, which the wall clock
    counts and the CPU time does not)."""
    out, ts = None, []
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        out = f()
        ts.append(time.perf_counter() - t0)
        if cpu is not None:
            cpu.append(time.process_time() - c0)
    return ts, out


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="cbf-filter cloud-bench", description=__doc__.split("\n")[0])
    p.add_argument("--scene", default="window", help="scene name or YAML (default window)")
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=480)
    p.add_argument("--repeats", type=int, default=15, help="timed runs per figure (default 15)")
    p.add_argument("--samples", type=int, default=368,
                   help="configurations per tick for the batch query (default 368)")
    p.add_argument("--voxel", type=float, default=0.02)
    p.add_argument("--padding", type=float, default=0.05)
    p.add_argument("--shadow-depth", type=float, default=0.0,
                   help="unseen space behind each kept cell counted as occupied (m; default 0: "
                        "off; the closed-loop bench uses 0.4)")
    p.add_argument("--json", default=None, metavar="FILE", help="write the figures here")
    p.add_argument("--offload", type=float, default=0.0, metavar="SECONDS",
                   help="also compare preprocessing in a thread and in a process beside a "
                        "stand-in tick, SECONDS each (default 0: skip)")
    add_robot_args(p)
    return p.parse_args(argv)


def _frames(arm: ArmBodies, scene, width: int, height: int):
    """(view, waypoint index, camera, frame, q) for each view at two waypoints
    (the views of :data:`VIEWS`, and ``bench``: the closed-loop bench's camera
    of the scene where it has one, ``tools/bench/cloud.py``)."""
    from cbf_filter.tools.bench.cloud import CAMERAS

    qs = [(i, np.asarray(scene.waypoints[i])) for i in (0, 2) if i < len(scene.waypoints)] \
        or [(0, np.zeros(arm.robot.n))]
    out = []
    views = dict(VIEWS, **({"bench": CAMERAS[scene.name]} if scene.name in CAMERAS else {}))
    for view, (eye, target) in views.items():
        R, t = look_at(eye, target)
        cam = DepthCamera(width, height, 70.0, R, t, noise_std=0.002, dropout=0.01)
        for i, q in qs:
            out.append((view, i, cam, cam.render(arm_targets(arm, q) + scene_targets(scene),
                                                 np.random.default_rng(i)), q))
    return out


def bench_preprocessing(frames, cfg: CloudConfig, sf: SelfFilter, repeats: int) -> list[dict]:
    rows = []
    for view, i, cam, frame, q in tqdm(frames, desc="preprocessing", leave=False):
        h, w = frame.label.shape
        data, ps, rs = pack_xyz(frame.xyz)
        pipe = CloudPipeline(cfg, cam.R, cam.t, sf)

        def whole():
            pts = parse_xyz(XYZ_FIELDS, ps, rs, w, h, False, data)
            return pts, pipe.run(pts.xyz, q)

        cpu: list[float] = []
        ts, (pts, res) = _timed(whole, repeats, cpu)
        t_parse, _ = _timed(lambda: parse_xyz(XYZ_FIELDS, ps, rs, w, h, False, data), repeats)
        saved = prep.DENSE_CELLS, prep.DENSE_RATIO
        try:
            prep.DENSE_RATIO = 1 << 40  # always np.bincount, same run
            dense, _ = _timed(lambda: pipe.run(pts.xyz, q), repeats)
            prep.DENSE_CELLS = 0  # always np.unique
            uniq, _ = _timed(lambda: pipe.run(pts.xyz, q), repeats)
        finally:
            prep.DENSE_CELLS, prep.DENSE_RATIO = saved
        rows.append({"view": view, "waypoint": i, "finite_points": len(pts.xyz),
                     "voxels_kept": len(res.cloud.keys), "arm_voxels": res.arm_cells,
                     "total": _stats(ts), "total_cpu": _stats(cpu), "parse": _stats(t_parse),
                     "pipeline_bincount": _stats(dense), "pipeline_unique": _stats(uniq),
                     "stages_last_ms": res.times_ms})
    return rows


def bench_self_filter(frames, cfg: CloudConfig, sf: SelfFilter) -> list[dict]:
    rows = []
    for view, i, cam, frame, q in frames:
        st = measure_self_filter(frame, len(sf.bodies), CloudPipeline(cfg, cam.R, cam.t, sf), q)
        rows.append({"view": view, "waypoint": i, **st.__dict__})
    return rows


def _octree_query(arm: ArmBodies, cloud, q, repeats: int) -> dict:
    import coal

    ts, tree = _timed(lambda: coal.makeOctree(np.ascontiguousarray(cloud.centres),
                                              cloud.grid.voxel), 3)
    R, t = arm.placements(q)
    req = coal.DistanceRequest()
    ident = coal.Transform3s()
    per = []
    for b in arm.moving:
        g = arm.robot.bodies[b].geometry
        tf = coal.Transform3s(R[b], t[b])
        tq, _ = _timed(lambda: coal.distance(g, tf, tree, ident, req, coal.DistanceResult()),
                       repeats)
        per += tq
    return {"build": _stats(ts), "per_body_query": _stats(per)}


def bench_distance(arm: ArmBodies, scene, frames, cfg, sf, samples: int, repeats: int) -> dict:
    from cbf_filter.core.distance.model import DistanceModel, ObstacleGeometry

    view, i, cam, frame, q = frames[1] if len(frames) > 1 else frames[0]
    pts = frame.xyz.reshape(-1, 3)
    cloud = CloudPipeline(cfg, cam.R, cam.t, sf).run(pts[np.isfinite(pts).all(axis=1)], q).cloud
    rng = np.random.default_rng(1)
    Q = q + rng.normal(0.0, 0.1, (samples, len(q)))
    out = {"view": view, "waypoint": i, "voxels": len(cloud.keys), "samples": samples}
    exact = np.array([np.maximum(exact_body_distances(arm, qq, cloud.centres), 0.0)
                      for qq in Q[:40]]) - cloud.half_diagonal
    for name, cls in tqdm(REPRESENTATIONS.items(), desc="distance", leave=False):
        c = cls(arm)
        tb, _ = _timed(lambda: c.set_cloud(cloud), 5)
        t1, _ = _timed(lambda: c.body_distances(q), repeats)
        tn, B = _timed(lambda: c.batch(Q), max(3, repeats // 3))
        if hasattr(c, "exact_distances"):
            te, _ = _timed(lambda: c.exact_distances(q, 0.1), repeats)
            out["kdtree_exact_one_config"] = _stats(te)
        d0 = c.body_distances(q)
        cap = np.full(samples, PRUNE_CAP)
        tpr, _ = _timed(lambda: c.batch_pruned(Q, q, d0, cap), max(3, repeats // 3))
        gap = exact - B[:40]
        near = (exact > -cloud.half_diagonal + 1e-9) & (exact < 0.2)
        out[name] = {"build": _stats(tb), "one_config": _stats(t1), "batch": _stats(tn),
                     "per_sample_us": float(np.median(tn)) / samples * 1e6,
                     "pruned_per_sample_us": float(np.median(tpr)) / samples * 1e6,
                     "spheres": len(c.cover_radius),
                     "gap_near_mean_mm": float(gap[near].mean() * 1e3) if near.any() else None,
                     "gap_near_max_mm": float(gap[near].max() * 1e3) if near.any() else None,
                     "never_above_exact": bool(np.all(gap >= -1e-9))}
    out["coal_octree"] = _octree_query(arm, cloud, q, repeats)
    obs = [ObstacleGeometry(o.name, o.geometry(), o.pose.to_se3()) for o in scene.obstacles]
    dm = DistanceModel(arm.robot, obs)
    tp, _ = _timed(lambda: dm.batch(Q[:50]), 3)
    out["primitives_reference"] = {"pairs": len(dm.pairs),
                                   "per_sample_us": float(np.median(tp)) / 50 * 1e6}
    return out


def _print(res: dict) -> None:
    print(f"cloud-bench: {res['width']}x{res['height']}, scene {res['scene']}, robot "
          f"{res['robot']}, voxel "
          f"{res['voxel']} m, padding {res['padding']} m, shadow depth {res['shadow_depth']} m")
    print("\npreprocessing per cloud (parse + crops + voxels + self-filter + shadows), ms:")
    print("  view  wp  points  voxels  arm  total med/p99   cpu med  parse med  pipeline bincount"
          "  unique  shadow (last)")
    for r in res["preprocessing"]:
        print(f"  {r['view']:<5} {r['waypoint']:>2} {r['finite_points']:>7} {r['voxels_kept']:>7} "
              f"{r['arm_voxels']:>4}  {r['total']['median_ms']:6.1f}/{r['total']['p99_ms']:6.1f}"
              f"  {r['total_cpu']['median_ms']:7.1f}   {r['parse']['median_ms']:6.2f}"
              f"   {r['pipeline_bincount']['median_ms']:10.1f}"
              f"  {r['pipeline_unique']['median_ms']:9.1f}"
              f"  {r['stages_last_ms'].get('shadow', 0.0):8.1f}")
    print("\nself-filter against the ray caster's ground truth:")
    print("  view  wp  arm points  removed %  obstacle points  removed by self  farther than "
          "padding  max dist mm")
    for r in res["self_filter"]:
        md = r["obstacle_removed_max_distance"]
        print(f"  {r['view']:<5} {r['waypoint']:>2} {r['arm_points']:>11} {100 * r['arm_removed']:>9.2f}"
              f" {r['obstacle_points']:>16} {r['obstacle_removed']:>16} "
              f"{r['obstacle_far_removed']:>21} {md * 1e3 if md == md else float('nan'):>11.1f}")
    d = res["distance"]
    print(f"\ndistance to the cloud ({d['voxels']} voxels; batch of {d['samples']} configurations):")
    print("  representation  spheres  build ms  one config ms  batch ms  per sample us  pruned us"
          "  gap near mean/max mm  never above exact")
    for name in REPRESENTATIONS:
        r = d[name]
        gm = "-" if r["gap_near_mean_mm"] is None else \
            f"{r['gap_near_mean_mm']:.1f}/{r['gap_near_max_mm']:.1f}"
        print(f"  {name:<14} {r['spheres']:>3} {r['build']['median_ms']:9.1f} "
              f"{r['one_config']['median_ms']:14.3f} "
              f"{r['batch']['median_ms']:9.1f} {r['per_sample_us']:14.1f} "
              f"{r['pruned_per_sample_us']:10.1f} {gm:>21}  "
              f"{r['never_above_exact']}")
    if "kdtree_exact_one_config" in d:
        print(f"  kdtree exact_distances (one configuration, bodies within 0.1 m): "
              f"{d['kdtree_exact_one_config']['median_ms']:.2f} ms")
    o = d["coal_octree"]
    print(f"  coal OcTree     build {o['build']['median_ms']:.1f} ms, per body query median "
          f"{o['per_body_query']['median_ms'] * 1e3:.0f} us (p99 {o['per_body_query']['p99_ms'] * 1e3:.0f})")
    print(f"  (pruned: batch_pruned with cap {PRUNE_CAP} m from the centre configuration's "
          "bounds)")
    p = d["primitives_reference"]
    print(f"  reference: the scene as primitives ({p['pairs']} pairs, DistanceModel.batch) "
          f"{p['per_sample_us']:.1f} us per sample")


def main(argv: Sequence[str] | None = None) -> int:
    from cbf_filter.core.paths import scene_path
    from cbf_filter.core.obstacles.scene import load_scene

    a = parse_args(argv)
    scene = load_scene(scene_path(a.scene))
    robot = RobotFiles.from_args(a).load(scene)
    arm = ArmBodies(robot)
    cfg = CloudConfig(voxel=a.voxel, shadow_depth=a.shadow_depth)
    sf = SelfFilter(arm, padding=a.padding)
    t0 = time.perf_counter()
    frames = _frames(arm, scene, a.width, a.height)
    res = {"scene": scene.name, "robot": robot.name, "width": a.width, "height": a.height, "voxel": a.voxel,
           "padding": a.padding, "shadow_depth": a.shadow_depth,
           "render_ms_per_frame": (time.perf_counter() - t0) * 1e3 / len(frames),
           "preprocessing": bench_preprocessing(frames, cfg, sf, a.repeats),
           "self_filter": bench_self_filter(frames, cfg, sf),
           "distance": bench_distance(arm, scene, frames, cfg, sf, a.samples, a.repeats)}
    if a.offload > 0:
        from cbf_filter.tools.cloud_offload import offload_bench

        view, i, cam, frame, q = frames[1] if len(frames) > 1 else frames[0]
        res["offload"] = offload_bench(arm, scene, frame, cam, q, a.offload)
    _print(res)
    if "offload" in res:
        from cbf_filter.tools.cloud_offload import print_offload

        print_offload(res["offload"])
    print(f"\n(ray casting took {res['render_ms_per_frame']:.0f} ms per frame; not a goal)")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(res, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

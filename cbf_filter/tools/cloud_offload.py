"""Where cloud preprocessing should run: beside the tick in a thread, or in its own process.

``cbf-filter cloud-bench --offload SECONDS`` runs a stand-in for the filter's
tick (the scene's primitive distances at 20 configurations, the sampling
part of a tick, every 10 ms) for ``SECONDS`` three times:

* ``alone``: nothing else in the process;
* ``thread``: a thread preprocesses a 640×480 cloud (parse, crops, voxels,
  self-filter, KD-tree build) at 30 Hz in the same process;
* ``process``: the same work in a separate process (``multiprocessing``,
  spawn), which would send only the kept voxel centres.

and prints the tick's duration (median, p99) and how late it started, per
setting. numpy releases the GIL inside its large array operations, but the
Python between them holds it; the question is how much of that reaches the
tick on this machine.
"""
from __future__ import annotations

import multiprocessing as mp
import threading
import time
from dataclasses import dataclass

import numpy as np


#: Configurations per stand-in tick (about a third of the 10 ms period here).
TICK_CONFIGURATIONS = 20


@dataclass(frozen=True)
class _Preprocessing:
    """What the preprocessing worker gets (picklable, for a spawned process):
    the packed frame and its image shape, the camera pose, the robot's URDF and
    joints, the arm's configuration and the cloud rate (Hz)."""

    frame_bytes: bytes
    shape: tuple
    R: np.ndarray
    t: np.ndarray
    urdf: str
    joints: list
    q: np.ndarray
    rate: float


def _preprocess_loop(stop, job: _Preprocessing, counter, ready) -> None:
    """30 Hz: parse the packed frame, run the pipeline, build the KD-tree (what the
    first cloud would import is imported before ``ready``)."""
    frame_bytes, R, t, q, rate = job.frame_bytes, job.R, job.t, job.q, job.rate
    from cbf_filter.core.obstacles.cloud.preprocess import import_preprocessing
    from cbf_filter.core.obstacles.cloud.arm import ArmBodies
    from cbf_filter.core.distance.cloud_clearance import KDTreeClearance
    from cbf_filter.core.obstacles.cloud.pipeline import CloudPipeline
    from cbf_filter.core.obstacles.cloud.pointcloud import XYZ_FIELDS, XYZ_POINT_STEP, parse_xyz
    from cbf_filter.core.obstacles.cloud.preprocess import CloudConfig
    from cbf_filter.core.obstacles.cloud.selffilter import SelfFilter
    from cbf_filter.core.robot.model import Robot

    arm = ArmBodies(Robot.from_file(job.urdf, joints=job.joints))
    pipe = CloudPipeline(CloudConfig(), R, t, SelfFilter(arm))
    clearance = KDTreeClearance(arm)
    h, w = job.shape
    import_preprocessing()
    ready.set()
    period, nxt = 1.0 / rate, time.perf_counter()
    while not stop.is_set():
        pts = parse_xyz(XYZ_FIELDS, XYZ_POINT_STEP, XYZ_POINT_STEP * w, w, h, False, frame_bytes)
        clearance.set_cloud(pipe.run(pts.xyz, q).cloud)
        with counter.get_lock():
            counter.value += 1
        nxt += period
        time.sleep(max(0.0, nxt - time.perf_counter()))


def _ticks(dm, Q, seconds: float, period: float = 0.01) -> dict:
    dur, late = [], []
    t_end = time.perf_counter() + seconds
    nxt = time.perf_counter()
    while time.perf_counter() < t_end:
        start = time.perf_counter()
        late.append(start - nxt)
        dm.batch(Q)
        dur.append(time.perf_counter() - start)
        # a tick that starts a whole period late drops the missed ones
        nxt = max(nxt + period, start)
        time.sleep(max(0.0, nxt - time.perf_counter()))
    d, lt = np.asarray(dur) * 1e3, np.asarray(late) * 1e3
    return {"ticks": len(d), "median_ms": float(np.median(d)), "p99_ms": float(np.percentile(d, 99)),
            "late_p99_ms": float(np.percentile(lt, 99))}


def offload_bench(arm, scene, frame, cam, q, seconds: float) -> dict:
    """The three settings of the module docstring; returns their tick figures
    and the clouds preprocessed per second."""
    from cbf_filter.core.obstacles.cloud.pointcloud import pack_xyz
    from cbf_filter.core.distance.model import DistanceModel, ObstacleGeometry

    robot = arm.robot
    dm = DistanceModel(robot, [ObstacleGeometry(o.name, o.geometry(), o.pose.to_se3())
                               for o in scene.obstacles])
    Q = q + np.random.default_rng(2).normal(0.0, 0.1, (TICK_CONFIGURATIONS, len(q)))
    data, _, _ = pack_xyz(frame.xyz)
    job = _Preprocessing(data, frame.label.shape, cam.R, cam.t, robot.source, robot.joint_names,
                         q, 30.0)
    out = {"alone": _ticks(dm, Q, seconds)}
    for name in ("thread", "process"):
        ctx = mp.get_context("spawn")
        stop, ready = (threading.Event(), threading.Event()) if name == "thread" else \
            (ctx.Event(), ctx.Event())
        counter = ctx.Value("i", 0)
        target = _preprocess_loop
        worker = threading.Thread(target=target, args=(stop, job, counter, ready), daemon=True) \
            if name == "thread" else ctx.Process(target=target, args=(stop, job, counter, ready),
                                                 daemon=True)
        worker.start()
        ready.wait(60.0)
        c0 = counter.value
        res = _ticks(dm, Q, seconds)
        res["clouds_per_s"] = (counter.value - c0) / seconds
        stop.set()
        worker.join(10.0)
        out[name] = res
    return out


def print_offload(res: dict) -> None:
    print(f"\npreprocessing beside the tick (tick = primitive distances at {TICK_CONFIGURATIONS} "
          "configurations every 10 ms; 640x480 clouds at 30 Hz):")
    print("  setting   ticks  tick median ms  tick p99 ms  start late p99 ms  clouds/s")
    for name in ("alone", "thread", "process"):
        r = res[name]
        cps = f"{r['clouds_per_s']:8.1f}" if "clouds_per_s" in r else "       -"
        print(f"  {name:<8} {r['ticks']:>6} {r['median_ms']:15.2f} {r['p99_ms']:12.2f} "
              f"{r['late_p99_ms']:18.2f} {cps}")

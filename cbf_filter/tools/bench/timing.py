"""``cbf-filter bench --timing``: the paper's Table II / Fig. 3 on this machine.

Construction time of SCSOS-CBF (eq. 17) with this package's
:class:`BarrierBuilder` against the same program written in CVXPY and solved
by the same solver (Clarabel) — the formulation a user writes first: the
problem object is built from the samples and solved on every call. Both get
the same real SDF samples: the window scene, at the configuration with the
wrist in the window (its third waypoint), the reachable ball of a 100 Hz tick.
The structures are compared like for like: ``full`` (dense symmetric ``H``,
one PSD cone of size n+1) and ``aligned`` (the default: ``H = V D Vᵀ`` with
the builder's per-tick basis ``V``; in CVXPY a diagonal ``D`` in rotated
coordinates with the same LMI written as a PSD constraint).

Then the per-stage tick breakdown (sampling, construction, QP, total) of the
window closed loop, from the filter's own stage timers.
"""

from __future__ import annotations

import math
import time

import numpy as np

from cbf_filter.core.methods.basis import aligned_basis
from cbf_filter.core.methods.construction import BallFrame, BarrierBuilder, ConstructionConfig, Samples
from cbf_filter.core.distance.model import DistanceModel
from cbf_filter.core.methods.sampled_cbf import SampledCBF
from cbf_filter.core.paths import scene_path
from cbf_filter.core.filter.safety_filter import FilterConfig, obstacle_geometries
from cbf_filter.core.methods.sampling import BallSampler, reachable_radius
from cbf_filter.core.obstacles.scene import load_scene
from .runner import TrialOptions, load_robot_for, run_trial, scene_joint_order
from .scene_defaults import SCENE_FILTER_DEFAULTS

SAMPLES = (138, 177, 240, 368, 750, 1513)
RISKS = (0.5, 0.4, 0.3, 0.2, 0.1, 0.05)
TOLERANCES = (1e-1, 1e-5, 1e-9)
#: Paper Table II (ms; Intel i9-9980XE, MATLAB + SOSTOOLS/SeDuMi): another machine.
PAPER_MS = {138: (10.5, 10.6, 10.9), 177: (13.1, 13.6, 13.8), 240: (16.2, 16.3, 17.0),
            368: (22.1, 22.3, 25.8), 750: (45.1, 46.4, 46.8), 1513: (94.1, 94.4, 94.9)}


def window_samples(N: int, seed: int = 0, scene_name: str = "window", waypoint: int = 2,
                   rate_hz: float = 100.0, margin: float = 0.003):
    """Real samples: ``(Y, h_hat, h_center_hat, q, r, ell)`` as the filter builds them."""
    scene = load_scene(scene_path(scene_name))
    robot = load_robot_for(scene)
    dm = DistanceModel(robot, obstacle_geometries(scene, 0.0))
    q = scene_joint_order(robot, scene, scene.waypoints[min(waypoint, len(scene.waypoints) - 1)])
    r = reachable_radius(robot.velocity, 1.0 / rate_hz)
    d_c = dm.pair_distances(q)
    Y = BallSampler(robot.n, seed).unit(N).copy()
    h = dm.batch(q + r * Y, dm.candidate_pairs(d_c, r))
    ell = SampledCBF(dm, N, 0.05, 100.0, seed, ConstructionConfig()).scale_for(r)
    return Y, (h - margin) / ell, (float(d_c.min()) - margin) / ell, q, r, ell


def cvxpy_construct(Y: np.ndarray, h_hat: np.ndarray, h_c: float, structure: str, tol: float,
                    epsilon: float = 1e-4, style: str = "per_scenario"):
    """SCSOS-CBF in CVXPY (built and solved per call, Clarabel). Returns
    (d, ms, status). ``style``: ``per_scenario`` writes (17b) as it reads,
    one constraint ``b(y_i) ≤ ĥ_i`` per sample (what a user writes first);
    ``vectorised`` writes all scenario rows as one matrix expression."""
    import cvxpy as cp

    t0 = time.perf_counter()
    n = Y.shape[1]
    g = cp.Variable(n)
    d = cp.Variable()
    sigma = cp.Variable()
    if structure == "full":
        H = cp.Variable((n, n), symmetric=True)
        # yᵀHy for every sample, linear in H: <H, y yᵀ>
        quad = cp.sum(cp.multiply(Y @ H, Y), axis=1)
        Hm = H
    else:
        if structure == "aligned":
            V = aligned_basis(Y, h_hat)
            Y = Y @ V
        D = cp.Variable(n)
        quad = (Y ** 2) @ D
        Hm = cp.diag(D)
    if style == "per_scenario":
        Hq = Hm if structure == "full" else None
        rows = [(Y[i] @ Hq @ Y[i] if Hq is not None else (Y[i] ** 2) @ D) + Y[i] @ g + d
                <= h_hat[i] for i in range(len(Y))]
    else:
        rows = [quad + Y @ g + d <= h_hat]
    M = cp.bmat([[-Hm - sigma * np.eye(n), -cp.reshape(g, (n, 1), order="F") / 2],
                 [-cp.reshape(g, (1, n), order="F") / 2, cp.reshape(sigma - d, (1, 1), order="F")]])
    cons = rows + [d <= h_c, (M + M.T) / 2 >> 0, sigma >= epsilon, cp.norm(Hm, "fro") <= 1]
    prob = cp.Problem(cp.Maximize(d), cons)
    prob.solve(solver=cp.CLARABEL, tol_gap_abs=tol, tol_gap_rel=tol, tol_feas=tol,
               tol_ktratio=max(1e-6, min(1e-2, tol)), max_iter=100)
    ms = (time.perf_counter() - t0) * 1e3
    return (float(d.value) if d.value is not None else math.nan), ms, prob.status


def time_builder(Y, h_hat, h_c, structure: str, tol: float, repeats: int):
    b = BarrierBuilder(Y.shape[1], ConstructionConfig(structure=structure, tolerance=tol))
    samples, unit = Samples(Y, h_hat, h_c), BallFrame(np.zeros(Y.shape[1]), 1.0, 1.0)
    res = b.build(samples, unit)  # warm-up (slot growth)
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = b.build(samples, unit)
        ts.append((time.perf_counter() - t0) * 1e3)
    return np.array(ts), res


def tick_breakdown(samples: int, seed: int = 0, structure: str = "aligned",
                   reference: bool = True) -> dict:
    """Per-stage tick times of one unperturbed window closed-loop trial
    (the benchmark's window configuration: margin 1.5 mm).

    ``reference``: the same trial again in the same process with the
    sampler's per-sample bound reduced to the joint-space one (``Σ_j ρ_pj
    |Δq_j|``, no batched kinematics: what this package did before the motion
    bounds), reported as ``reference_*`` with the ratios. Both compute the
    same exact samples; only the number of coal calls differs."""
    scene = load_scene(scene_path("window"))
    robot = load_robot_for(scene)

    # the same configuration as `bench --scene window`
    cfg = FilterConfig(**{**SCENE_FILTER_DEFAULTS.get("window", {}), "samples": samples,
                          "structure": structure})
    stages: dict[str, list] = {}
    from cbf_filter.core.filter.safety_filter import SafetyFilter
    orig = SafetyFilter.step

    def step(self, q, u, t=0.0, *args, **kwargs):
        r = orig(self, q, u, t, *args, **kwargs)
        if r.path == "constructed":  # the stage medians are over constructed ticks
            for k, v in r.times.items():
                stages.setdefault(k, []).append(v)
        stages.setdefault("constructed", []).append(r.path == "constructed")
        return r

    SafetyFilter.step = step
    try:
        res, ticks = run_trial(robot, scene, cfg, seed,
                               options=TrialOptions(0.0, 0.0, keep_trace=False))
    finally:
        SafetyFilter.step = orig
    built = np.array(stages.pop("constructed"))
    out = _tick_stats(samples, structure, res, ticks, built, stages)
    if reference:
        keep = DistanceModel.displacement_min_rows
        DistanceModel.displacement_min_rows = 1 << 62  # joint-space bound only
        try:
            ref = tick_breakdown(samples, seed, structure, reference=False)
        finally:
            DistanceModel.displacement_min_rows = keep
        for k in ("sampling", "total_constructed_median", "total_constructed_p99", "total", "total_p99"):
            out["reference_" + k] = ref[k]
            out["ratio_" + k] = ref[k] / out[k] if out[k] > 0 else math.nan
    return out


def _tick_stats(samples, structure, res, ticks, built, stages) -> dict:
    """Medians and p99 of the stage timers (over constructed ticks) and of the whole tick."""
    out = {"samples": samples, "structure": structure, "ticks": len(ticks),
           "constructed_ticks": int(built.sum()), "success": res.success}
    for k in ("sampling", "construction", "qp", "verify"):
        v = np.array(stages.get(k, []))
        out[k] = float(np.median(v)) if v.size else math.nan
        out[k + "_p99"] = float(np.percentile(v, 99)) if v.size else math.nan
    tot = np.array(ticks)
    out["total"] = float(np.median(tot))
    out["total_p99"] = float(np.percentile(tot, 99))
    tc = tot[built] if built.size == tot.size else tot
    out["total_constructed_median"] = float(np.median(tc)) if tc.size else math.nan
    out["total_constructed_p99"] = float(np.percentile(tc, 99)) if tc.size else math.nan
    return out


def run_timing(repeats: int = 20, cvxpy_repeats: int = 3, structures=("aligned", "full"),
               samples=SAMPLES, tolerances=TOLERANCES, tick_samples=(368, 1513),
               progress: bool = True) -> dict:
    rows = []
    jobs = [(s, N, tol) for s in structures for N in samples for tol in tolerances]
    it = jobs
    if progress:
        from tqdm import tqdm
        it = tqdm(jobs, desc="timing", unit="cell", leave=False)
    cache = {}
    for structure, N, tol in it:
        if N not in cache:
            cache[N] = window_samples(N)
        Y, hh, hc, _, _, _ = cache[N]
        ts, res = time_builder(Y, hh, hc, structure, tol, repeats)
        cv = [cvxpy_construct(Y, hh, hc, structure, tol) for _ in range(cvxpy_repeats)]
        cms = np.array([c[1] for c in cv])
        cvv = [cvxpy_construct(Y, hh, hc, structure, tol, style="vectorised")
               for _ in range(cvxpy_repeats)]
        vms = np.array([c[1] for c in cvv])
        d_b = res.barrier.d if res.ok else math.nan
        risk = RISKS[SAMPLES.index(N)] if N in SAMPLES else None
        rows.append({"samples": N, "risk": risk, "tolerance": tol, "structure": structure,
                     "construction_ms_median": float(np.median(ts)),
                     "construction_ms_min": float(ts.min()), "construction_ms_max": float(ts.max()),
                     "construction_ms_p99": float(np.percentile(ts, 99)),
                     "cvxpy_ms_median": float(np.median(cms)), "cvxpy_ms_min": float(cms.min()),
                     "cvxpy_ms_max": float(cms.max()),
                     "ratio": float(np.median(cms) / np.median(ts)),
                     "cvxpy_vectorised_ms_median": float(np.median(vms)),
                     "ratio_vectorised": float(np.median(vms) / np.median(ts)),
                     "d_cvxpy_vectorised": cvv[0][0],
                     "d_builder": d_b, "d_cvxpy": cv[0][0], "cvxpy_status": cv[0][2],
                     "builder_status": res.status, "support": res.support,
                     "paper_ms": (PAPER_MS[N][TOLERANCES.index(tol)]
                                  if N in PAPER_MS and tol in TOLERANCES else None)})
    ticks = {}
    for N in tick_samples:
        ticks[str(N)] = tick_breakdown(N)
    main_key = str(tick_samples[0]) if tick_samples else None
    tick_ms = dict(ticks[main_key]) if main_key else {}
    tick_ms["by_samples"] = ticks
    return {"rows": rows, "tick_ms": tick_ms, "repeats": repeats, "cvxpy_repeats": cvxpy_repeats,
            "note": "2-core machine shared with other jobs: times are noisy"}


def format_table(result: dict) -> str:
    lines = [f"{'structure':9} {'N':>5} {'risk':>5} {'tol':>6} {'median':>8} {'p99':>8} {'min':>7} "
             f"{'max':>7} {'cvxpy':>8} {'ratio':>6} {'vect.':>7} {'ratio':>6} {'paper':>6}  (ms)"]
    for r in result["rows"]:
        lines.append(f"{r['structure']:9} {r['samples']:5d} {r['risk'] or 0:5.2f} {r['tolerance']:6.0e} "
                     f"{r['construction_ms_median']:8.2f} {r['construction_ms_p99']:8.2f} "
                     f"{r['construction_ms_min']:7.2f} {r['construction_ms_max']:7.2f} "
                     f"{r['cvxpy_ms_median']:8.1f} {r['ratio']:6.1f} "
                     f"{r['cvxpy_vectorised_ms_median']:7.1f} {r['ratio_vectorised']:6.1f} "
                     f"{r['paper_ms'] or math.nan:6.1f}")
    return "\n".join(lines + tick_lines(result))


def tick_lines(result: dict) -> list[str]:
    """The whole window tick per ``N`` (its stages, and the reference run's
    ratios where one ran), one line each."""
    lines = []
    for N, t in result["tick_ms"].get("by_samples", {}).items():
        lines.append(f"window tick, N={N}: sampling {t['sampling']:.2f} / construction "
                     f"{t['construction']:.2f} / QP {t['qp']:.2f} ms (medians over constructed ticks); "
                     f"whole tick median {t['total']:.2f}, p99 {t['total_p99']:.2f} ms over {t['ticks']} "
                     f"ticks ({t['constructed_ticks']} constructed: "
                     f"median {t['total_constructed_median']:.2f}, "
                     f"p99 {t['total_constructed_p99']:.2f})")
        if "reference_total_p99" in t:
            lines.append(f"  same trial, joint-space sample bound only (reference, same process): sampling "
                         f"{t['reference_sampling']:.2f} ({t['ratio_sampling']:.2f}x), constructed tick "
                         f"median {t['reference_total_constructed_median']:.2f} "
                         f"({t['ratio_total_constructed_median']:.2f}x), whole tick p99 "
                         f"{t['reference_total_p99']:.2f} ({t['ratio_total_p99']:.2f}x)")
    return lines


def markdown(result: dict, tolerance: float = 1e-5) -> str:
    """The rows at ``tolerance`` as docs/benchmarks.md's table (``bench
    --timing --write``): the builder's median against CVXPY's per-scenario
    and vectorised programs, and the paper's Table II; then the whole
    window tick per ``N`` (:func:`tick_lines`), one bullet each."""
    from .doc_block import markdown_table
    header = ["H", "N", "risk", "tolerance", "builder median (ms)", "CVXPY per scenario (ms)",
              "ratio", "CVXPY vectorised (ms)", "ratio", "paper (ms)"]
    rows = [[r["structure"], str(r["samples"]), f"{r['risk'] or 0:g}", f"{r['tolerance']:g}",
             f"{r['construction_ms_median']:.2f}", f"{r['cvxpy_ms_median']:.1f}",
             f"{r['ratio']:.1f}", f"{r['cvxpy_vectorised_ms_median']:.1f}",
             f"{r['ratio_vectorised']:.1f}",
             f"{r['paper_ms']:.1f}" if r["paper_ms"] else "–"]
            for r in result["rows"] if math.isclose(r["tolerance"], tolerance)]
    ticks = "".join(f"\n- {line.strip()}" for line in tick_lines(result))
    return markdown_table(header, rows) + (f"\n{ticks}" if ticks else "")


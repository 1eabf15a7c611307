"""The paper's numerical example (section IV-A), rebuilt with this core.

System (21): ``ẋ = −x + u`` in R², input set ``‖u‖² ≤ 22``, and a non-convex
six-vertex polygon obstacle ``v1..v6`` (taken in the order given; it is a
simple polygon of area 1, checked by :func:`is_simple_polygon`). The paper
reports the barrier of its form (14), ``b(x) = xᵀHx + d`` with
``H = [[-0.9964, 0.0182], [0.0182, -0.9016]]``, ``d = 2.6893``.

What the paper leaves open, and what is chosen here:

* ``x^k`` and the ball. Form (14) is centred at the origin, and Algorithm 1
  centres the ball ``C`` at the current state, so ``x^k = 0`` (also the
  equilibrium of ``ẋ = −x``). Eq. (13) at ``x = 0`` with no tick period given
  (``dt = 1``) is ``r = max ‖u‖ = √22 ≈ 4.69`` (the paper's square is read as
  a length, docs/method.md "The reachable-ball radius"; the literal square
  would give 22).
* ``h``: the exact signed distance to the polygon (negative inside),
  :func:`signed_distance`.
* Scale: the builder works in ``y = x/r`` and ``ĥ = h/ℓ``; with ``ℓ = r²``
  the normalised ``‖H‖_F ≤ 1`` is exactly the paper's ``‖H_b‖_F ≤ 1`` in
  absolute coordinates, and ``b(x) = xᵀHx + gᵀx + d`` with
  ``g = r·g_local``, ``d = ℓ·d_local``.

Three barriers are computed from the same samples (plus the centre):

1. ``core``: this package's :class:`~cbf_filter.core.methods.construction.BarrierBuilder`
   (full ``H``, the general form with a linear term ``g``, docs/method.md
   "Local coordinates and a linear term");
2. ``paper form``: form (14) itself (``g = 0``), same program otherwise, solved
   with cvxpy/Clarabel here (the builder has no option to fix ``g``);
3. ``paper form, ‖H‖₂ ≤ 1``: the same with the spectral norm the paper's
   program (SCSOS-CBF) states before switching to the Frobenius norm.

The printed comparison explains why none of them can be the paper's numbers:
the paper's ``{b ≥ 0}`` is a disc of radius ≈ 1.65 that contains the whole
obstacle, so ``b ≤ h`` fails at every point inside the polygon, and its
``‖H‖_F = 1.344`` breaks the program's own ``‖H‖_F ≤ 1``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

#: v1..v6 of the paper, in the paper's order (a simple polygon).
VERTICES = np.array([[-0.5, -1.0], [1.5, -0.5], [1.0, 0.5], [0.5, 0.5], [-0.5, 1.0], [1.0, -0.5]])
U_NORM_SQ = 22.0
PAPER_H = np.array([[-0.9964, 0.0182], [0.0182, -0.9016]])
PAPER_D = 2.6893


# ----------------------------------------------------------------- geometry
def _orient(a, b, c) -> float:
    return float(np.sign((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])))


def _segments_intersect(p1, p2, p3, p4) -> bool:
    """Closed segments p1p2 and p3p4 share a point (collinear cases included)."""
    d1, d2 = _orient(p3, p4, p1), _orient(p3, p4, p2)
    d3, d4 = _orient(p1, p2, p3), _orient(p1, p2, p4)
    if d1 * d2 < 0 and d3 * d4 < 0:
        return True

    def on(a, b, c):  # c on segment ab, given collinear
        return (min(a[0], b[0]) <= c[0] <= max(a[0], b[0])
                and min(a[1], b[1]) <= c[1] <= max(a[1], b[1]))

    return ((d1 == 0 and on(p3, p4, p1)) or (d2 == 0 and on(p3, p4, p2))
            or (d3 == 0 and on(p1, p2, p3)) or (d4 == 0 and on(p1, p2, p4)))


def is_simple_polygon(V: np.ndarray) -> bool:
    """No two non-adjacent edges meet (and adjacent ones only at their vertex)."""
    V = np.asarray(V, float)
    m = len(V)
    if m < 3 or len({tuple(v) for v in V}) != m:
        return False
    for i in range(m):
        for j in range(i + 1, m):
            if j == i + 1 or (i == 0 and j == m - 1):
                continue  # adjacent edges share a vertex
            if _segments_intersect(V[i], V[(i + 1) % m], V[j], V[(j + 1) % m]):
                return False
    return True


def polygon_area(V: np.ndarray) -> float:
    """Signed area (shoelace; > 0 counter-clockwise)."""
    x, y = V[:, 0], V[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def signed_distance(P: np.ndarray, V: np.ndarray = VERTICES) -> np.ndarray:
    """Exact signed distance of points ``P`` (..., 2) to the polygon ``V``:
    distance to the nearest edge, negative inside (even-odd ray casting)."""
    P = np.asarray(P, float)
    shape = P.shape[:-1]
    P = P.reshape(-1, 2)
    A = np.asarray(V, float)
    B = np.roll(A, -1, axis=0)
    AB = B - A  # (m, 2)
    AP = P[:, None, :] - A[None, :, :]  # (N, m, 2)
    t = np.clip((AP * AB).sum(-1) / (AB * AB).sum(-1), 0.0, 1.0)
    dist = np.linalg.norm(AP - t[..., None] * AB, axis=-1).min(axis=1)
    x, y = P[:, 0:1], P[:, 1:2]
    ay, by = A[None, :, 1], B[None, :, 1]
    straddle = (ay > y) != (by > y)  # never true for a horizontal edge
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = A[None, :, 0] + (y - ay) * (B[None, :, 0] - A[None, :, 0]) / (by - ay)
    inside = (np.count_nonzero(straddle & (x < xc), axis=1) % 2) == 1
    return np.where(inside, -dist, dist).reshape(shape)


# ----------------------------------------------------------------- barriers
@dataclass
class Barrier2D:
    """``b(x) = xᵀHx + gᵀx + d`` in absolute coordinates."""

    name: str
    H: np.ndarray
    g: np.ndarray
    d: float
    status: str = "solved"
    solve_ms: float = math.nan
    support: int = 0
    violation: float = math.nan  # Monte Carlo V(z) in the ball
    unsafe: float = math.nan  # fraction of the ball in {b >= 0} ∩ obstacle
    bound: float = math.nan  # a-posteriori ε̄(c*) at β = 0.05

    def value(self, X: np.ndarray) -> np.ndarray:
        X = np.asarray(X, float)
        return np.einsum("...i,ij,...j->...", X, self.H, X) + X @ self.g + self.d

    def gradient(self, X: np.ndarray) -> np.ndarray:
        return 2.0 * np.asarray(X, float) @ self.H + self.g

    @property
    def fro(self) -> float:
        return float(np.linalg.norm(self.H))

    @property
    def spectral(self) -> float:
        return float(np.abs(np.linalg.eigvalsh(self.H)).max())


@dataclass
class ExampleResult:
    center: np.ndarray
    radius: float
    samples: np.ndarray  # (N, 2) absolute
    h: np.ndarray
    h_center: float
    core: Barrier2D
    paper_form: Barrier2D | None
    paper_form_spectral: Barrier2D | None
    paper: Barrier2D
    simple: bool
    area: float
    notes: dict = field(default_factory=dict)


def build_core(Y: np.ndarray, h: np.ndarray, h_center: float, radius: float,
               structure: str = "full") -> Barrier2D:
    """The barrier from this package's BarrierBuilder, in absolute coordinates."""
    from cbf_filter.core.methods.construction import BallFrame, BarrierBuilder, ConstructionConfig, Samples

    ell = radius ** 2
    builder = BarrierBuilder(2, ConstructionConfig(structure=structure))
    res = builder.build(Samples(Y, h / ell, h_center / ell), BallFrame(np.zeros(2), radius, ell))
    if not res.ok:
        nan = np.full((2, 2), np.nan)
        return Barrier2D("core", nan, np.full(2, np.nan), math.nan, res.status, res.solve_ms)
    B = res.barrier
    # b(x) = ℓ (yᵀHy + gᵀy + d), y = x/r  ->  H ℓ/r², g ℓ/r, d ℓ
    return Barrier2D("core", B.H * ell / radius ** 2, B.g * ell / radius, B.d * ell,
                     res.status, res.solve_ms, res.support)


def build_paper_form(X: np.ndarray, h: np.ndarray, radius: float, norm: str = "fro",
                     epsilon: float = 1e-4) -> Barrier2D:
    """Form (14) ``xᵀHx + d`` (no linear term) by the same program with cvxpy:
    max d s.t. ``b(x_i) ≤ h_i``, ``−b + σ(r² − ‖x‖²)`` SOS (i.e. ``−H ⪰ σI``,
    ``σr² ≥ d``), ``σ ≥ ε``, ``‖H‖ ≤ 1``. ``X`` includes the centre."""
    import time

    import cvxpy as cp

    H = cp.Variable((2, 2), symmetric=True)
    d = cp.Variable()
    s = cp.Variable()
    quad = np.einsum("ni,nj->nij", X, X).reshape(len(X), 4)
    cons = [quad @ cp.reshape(H, (4,), order="C") + d <= h,
            -H - s * np.eye(2) >> 0, s * radius ** 2 - d >= 0, s >= epsilon,
            (cp.norm(H, "fro") if norm == "fro" else cp.sigma_max(H)) <= 1]
    prob = cp.Problem(cp.Maximize(d), cons)
    t0 = time.perf_counter()
    try:
        prob.solve(solver=cp.CLARABEL)
    except cp.error.SolverError as exc:
        nan = np.full((2, 2), np.nan)
        return Barrier2D("paper form", nan, np.zeros(2), math.nan, f"solver error: {exc}")
    ms = (time.perf_counter() - t0) * 1e3
    name = "paper form (14)" + (", ||H||_2<=1" if norm != "fro" else "")
    if prob.status not in ("optimal", "optimal_inaccurate"):
        nan = np.full((2, 2), np.nan)
        return Barrier2D(name, nan, np.zeros(2), math.nan, prob.status, ms)
    support = int(np.sum(np.asarray(cons[0].dual_value) > 1e-6))
    return Barrier2D(name, np.array(H.value), np.zeros(2), float(d.value), prob.status, ms, support)


def run(samples: int = 368, seed: int = 0, dt: float = 1.0) -> ExampleResult:
    from cbf_filter.core.methods.sampling import BallSampler

    center = np.zeros(2)
    radius = math.sqrt(U_NORM_SQ) * dt  # eq. (13) at x = 0: max ‖−0 + u‖·dt
    Y = BallSampler(2, seed).unit(samples).copy()
    X = center + radius * Y
    h = signed_distance(X)
    h_c = float(signed_distance(center[None])[0])
    core = build_core(Y, h, h_c, radius)
    Xc = np.vstack([center, X])
    hc = np.concatenate([[h_c], h])
    try:
        pf = build_paper_form(Xc, hc, radius, "fro")
        pf2 = build_paper_form(Xc, hc, radius, "spectral")
    except ImportError:  # cvxpy is optional for this example
        pf = pf2 = None
    paper = Barrier2D("paper", PAPER_H, np.zeros(2), PAPER_D)
    res = ExampleResult(center, radius, X, h, h_c, core, pf, pf2, paper,
                        is_simple_polygon(VERTICES), polygon_area(VERTICES))
    # How the paper's barrier fares against the same h.
    bp = paper.value(Xc)
    res.notes["paper_violations"] = int(np.sum(bp > hc + 1e-12))
    res.notes["paper_violations_inside"] = int(np.sum((bp > hc) & (hc < 0)))
    res.notes["inside_samples"] = int(np.sum(hc < 0))
    res.notes["paper_vertices_in_B"] = int(np.sum(paper.value(VERTICES) >= 0))
    # Reading the paper's figure ("the outside of the ellipsoid is invariant"):
    # safe set {−b ≥ 0}; where does −b ≤ h hold?
    rr = np.linspace(0, radius, 2000)
    ang = np.linspace(0, 2 * np.pi, 361)
    P = rr[:, None, None] * np.stack([np.cos(ang), np.sin(ang)], -1)[None]
    ok = (-paper.value(P) <= signed_distance(P)).all(axis=1)
    res.notes["flipped_ok_radius"] = float(rr[np.argmin(ok)] if not ok.all() else radius)
    # Empirical violation probability V(z) = P{x ∈ C : b(x) > h(x)} (Monte
    # Carlo with fresh samples) beside the a-posteriori bound ε̄(c*).
    from cbf_filter.core.methods.risk import a_posteriori_bound

    Xt = center + radius * BallSampler(2, seed + 12345).unit(100000)
    ht = signed_distance(Xt)
    for b in (core, pf, pf2, paper):
        if b is None or not np.all(np.isfinite(b.H)):
            continue
        bt = b.value(Xt)
        b.violation = float(np.mean(bt > ht))
        b.unsafe = float(np.mean((bt >= 0) & (ht < 0)))  # of the ball: B ∩ obstacle
        if b is not paper:
            b.bound = a_posteriori_bound(samples, min(b.support, samples), 0.05)
    return res


# ------------------------------------------------------------------ output
def _fmt_H(H: np.ndarray) -> str:
    return f"[[{H[0, 0]: .4f}, {H[0, 1]: .4f}], [{H[1, 0]: .4f}, {H[1, 1]: .4f}]]"


def report(res: ExampleResult) -> str:
    lines = [
        "Paper section IV-A: x' = -x + u, ||u||^2 <= 22, six-vertex non-convex polygon",
        f"polygon v1..v6 in the paper's order: simple = {res.simple}, area = {abs(res.area):.4f}",
        f"ball C: centre x^k = (0, 0), radius r = sqrt(22)*dt = {res.radius:.4f} (dt = 1); "
        f"N = {len(res.samples)} uniform samples + the centre; h(x^k) = {res.h_center:.4f}",
        "",
        f"{'barrier':32s} {'H':42s} {'g':20s} {'d':>8s} {'||H||_F':>8s} {'||H||_2':>8s}",
    ]
    rows = [res.paper, res.core] + [b for b in (res.paper_form, res.paper_form_spectral) if b]
    for b in rows:
        name = {"paper": "paper (reported)", "core": "core BarrierBuilder (b=x'Hx+g'x+d)"}.get(
            b.name, b.name)
        g = f"[{b.g[0]: .4f}, {b.g[1]: .4f}]"
        lines.append(f"{name:32s} {_fmt_H(b.H):42s} {g:20s} {b.d:8.4f} {b.fro:8.4f} {b.spectral:8.4f}"
                     f" {b.support if b.name != 'paper' else '-':>4} {b.violation:7.4f} "
                     f"{b.bound:7.4f} {b.unsafe:7.4f}"
                     + ("" if b.status in ("solved", "optimal") else f"  [{b.status}]"))
    n = res.notes
    lines += [
        "",
        f"paper's b against the same h: b(x_i) > h(x_i) at {n['paper_violations']} of "
        f"{len(res.h) + 1} scenarios ({n['paper_violations_inside']} of the "
        f"{n['inside_samples']} inside the polygon); {n['paper_vertices_in_B']} of 6 vertices "
        "lie in {b >= 0}: the paper's ellipse encloses the obstacle.",
        "V(z): fraction of fresh uniform points of the ball with b > h (the violation "
        "probability of Theorem 2); eps(c*): a-posteriori bound at beta = 0.05 from the support "
        "count c*; B&O: fraction of the ball both in {b >= 0} and inside the obstacle.",
        f"read as 'the outside of the ellipse is safe' (-b <= h), the paper's b holds out to "
        f"|x| = {n['flipped_ok_radius']:.2f} only.",
    ]
    return "\n".join(lines)


def explanation(res: ExampleResult) -> str:
    """Text for the README: why the numbers differ from the paper's."""
    c, p = res.core, res.paper_form
    pf = (f"The paper's own form (14), b = x'Hx + d with the same program (g fixed to 0), gives "
          f"d = {p.d:.4f} with H = {_fmt_H(p.H)}. " if p is not None else "")
    return (
        "The paper's numerical example (section IV-A) is rebuilt by `cbf-filter example-2d`. "
        "The paper does not state the state x^k, the ball, the sample set or h, so the example "
        "uses what its Algorithm 1 implies: the ball is centred at x^k = 0 (the centre of form "
        "(14) and the equilibrium of x' = -x), its radius is eq. (13) at x = 0 with dt = 1, "
        f"r = sqrt(22) = {res.radius:.2f}, h is the exact signed distance to the polygon "
        "(negative inside; v1..v6 in the given order form a simple polygon of area 1), and "
        f"{len(res.samples)} uniform samples plus the centre are the scenarios. "
        f"This core's builder (general form b = x'Hx + g'x + d) gives H = {_fmt_H(c.H)}, "
        f"g = [{c.g[0]:.4f}, {c.g[1]:.4f}], d = {c.d:.4f}. {pf}"
        f"The core's d equals h(x^k) = {res.h_center:.4f}: the centre is a scenario, the barrier "
        "cannot exceed h there, and the linear term lets the ellipse move away from the nearest "
        "edge; form (14) has its peak fixed at x^k, where h slopes down towards the edge, so its "
        "d must stay lower. Either way the safe ellipse sits in the notch of the obstacle "
        f"around the origin. The paper reports H = {_fmt_H(PAPER_H)}, d = {PAPER_D}, whose set "
        "{b >= 0} is a disc of radius about 1.65 that contains the whole obstacle, so b <= h "
        f"fails at every point inside the polygon ({res.notes['paper_violations']} of our "
        f"{len(res.h) + 1} scenarios); its ||H||_F = {res.paper.fro:.3f} also exceeds the "
        f"program's ||H||_F <= 1 (its ||H||_2 = {res.paper.spectral:.3f} fits the spectral "
        "norm the program states first). The paper's Fig. 2 says 'the outside of the ellipsoid "
        "is invariant', so its example evidently treats the complement of {b >= 0} as the safe "
        "set, with a sample set and h that it does not give; with those unknown the numbers "
        "cannot be reproduced, and the differences are the sample set, the definition of h and "
        "of the ball, and the solver (CVX/SeDuMi there, Clarabel here), not the method."
    )


def _cbf_field(b: Barrier2D, X: np.ndarray, kappa: float = 1.0) -> np.ndarray:
    """ẋ = −x + u* with u* the CBF-QP solution for u_nom = 0:
    min ‖u‖² s.t. ∇b·(−x + u) ≥ −κ b, ‖u‖ ≤ √22 (exact: the minimum-norm point
    of the half plane; the largest admissible push when it lies outside the disc)."""
    a = b.gradient(X)
    c = (a * X).sum(-1) - kappa * b.value(X)
    na = np.linalg.norm(a, axis=-1)
    na = np.where(na > 1e-12, na, 1e-12)
    mag = np.where(c > 0, c / na, 0.0)
    mag = np.minimum(mag, math.sqrt(U_NORM_SQ))
    u = (mag / na)[..., None] * a
    return -X + u


def plot(res: ExampleResult, out: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Polygon

    fig, axes = plt.subplots(1, 2, figsize=(12, 5.6))
    barriers = [(res.core, "tab:red", "-", "core b = 0 (x'Hx+g'x+d)")]
    if res.paper_form is not None:
        barriers.append((res.paper_form, "tab:orange", "--", "paper form (14), g = 0: b = 0"))
    barriers.append((res.paper, "tab:green", ":", "paper's reported b = 0"))
    for k, ax in enumerate(axes):
        lim = (res.radius * 1.05, res.radius * 1.05) if k == 0 else (2.2, 2.2)
        ax.add_patch(Polygon(VERTICES, closed=True, facecolor="tab:blue", alpha=0.45,
                             edgecolor="tab:blue", label="obstacle"))
        for i, v in enumerate(VERTICES):
            ax.annotate(f"v{i + 1}", v, fontsize=7, color="navy", xytext=(3, 3),
                        textcoords="offset points")
        ax.scatter(res.samples[:, 0], res.samples[:, 1], s=3, color="0.6", alpha=0.5,
                   label="samples", zorder=1)
        ax.plot(*res.center, "k+", ms=10, label="x^k")
        if k == 0:
            ax.add_patch(Circle(res.center, res.radius, fill=False, ls="-.", color="0.3",
                                label=f"ball C, r = {res.radius:.2f}"))
        gx = np.linspace(-lim[0], lim[0], 400)
        GX, GY = np.meshgrid(gx, gx)
        G = np.stack([GX, GY], -1)
        for b, col, ls, lab in barriers:
            if not np.all(np.isfinite(b.H)):
                continue
            ax.contour(GX, GY, b.value(G), levels=[0.0], colors=[col], linestyles=[ls],
                       linewidths=1.8)
            ax.plot([], [], color=col, ls=ls, label=lab)
        if k == 1:
            qx = np.linspace(-lim[0], lim[0], 23)
            QX, QY = np.meshgrid(qx, qx)
            Q = np.stack([QX, QY], -1)
            F = _cbf_field(res.core, Q)
            ax.quiver(QX, QY, F[..., 0], F[..., 1], color="tab:blue", alpha=0.7,
                      angles="xy", width=0.0025, label="x' = -x + u* (CBF-QP, u_nom = 0)")
        ax.set_xlim(-lim[0], lim[0])
        ax.set_ylim(-lim[1], lim[1])
        ax.set_aspect("equal")
        ax.set_xlabel("x1")
        ax.set_ylabel("x2")
        ax.grid(alpha=0.2)
    axes[0].set_title("reachable ball and samples")
    axes[1].set_title("zoom: zero level sets, CBF-QP vector field (core b)")
    axes[0].legend(loc="lower left", fontsize=7)
    axes[1].legend(loc="lower left", fontsize=7)
    fig.suptitle("Paper IV-A: x' = -x + u, ||u||^2 <= 22 (safe set of b: inside its ellipse)")
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


def main(args=None) -> int:
    """Entry of ``cbf-filter example-2d --out FILE.png [--samples N] [--seed S]``."""
    out = getattr(args, "out", None) or "example2d.png"
    samples = int(getattr(args, "samples", 368) or 368)
    seed = int(getattr(args, "seed", 0) or 0)
    from pathlib import Path

    if not Path(out).resolve().parent.is_dir():
        raise FileNotFoundError(f"{out}: output folder does not exist")
    res = run(samples, seed)
    if not res.core.status == "solved":
        raise RuntimeError(f"example-2d: construction failed: {res.core.status}")
    print(report(res))
    plot(res, out)
    print(f"\nphase portrait written to {out}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    import argparse
    import sys

    ap = argparse.ArgumentParser(prog="python -m cbf_filter.tools.example2d")
    ap.add_argument("--out", default="example2d.png")
    ap.add_argument("--samples", type=int, default=368)
    ap.add_argument("--seed", type=int, default=0)
    sys.exit(main(ap.parse_args()))

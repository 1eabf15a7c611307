"""SCSOS-CBF construction: feasibility of every returned barrier, the ball
inclusion, the active set's optimum, failures as a status."""
import math

import numpy as np
import pytest

from cbf_filter.core.methods.basis import contact_basis
from cbf_filter.core.methods.construction import BallFrame, BarrierBuilder, ConstructionConfig, Samples
from cbf_filter.core.methods.sampling import BallSampler


def UNIT(n):
    """The unit ball at the origin, clearances unscaled (the frame these tests build in)."""
    return BallFrame(np.zeros(n), 1.0, 1.0)


STRUCTURES = ("full", "diagonal", "aligned")


def _data(n, N, seed, kind="planes"):
    """Unit-ball samples and a normalised clearance ĥ: the min of a few
    planes (a non-convex obstacle corner, like a sampled SDF)."""
    rng = np.random.default_rng(seed)
    Y = BallSampler(n, seed).unit(N).copy()
    if kind == "planes":
        W = rng.standard_normal((3, n))
        W /= np.linalg.norm(W, axis=1, keepdims=True)
        off = rng.uniform(0.2, 0.8, 3)
        h = np.min(off + 0.6 * Y @ W.T, axis=1)
        hc = float(np.min(off))
    else:  # a ball obstacle outside the unit ball
        c = np.zeros(n)
        c[0] = 1.6
        h = np.linalg.norm(Y - c, axis=1) - 0.9
        hc = 0.7
    return Y, h, hc


def _local(res):
    B = res.barrier
    return lambda Y: np.einsum("ij,jk,ik->i", Y, B.H, Y) + Y @ B.g + B.d


def _build(n, structure, Y, h, hc, **kw):
    b = BarrierBuilder(n, ConstructionConfig(structure=structure, **kw))
    return b.build(Samples(Y, h, hc), UNIT(n))


@pytest.mark.parametrize("structure", STRUCTURES)
@pytest.mark.parametrize("n,N,seed,kind", [(7, 368, 0, "planes"), (7, 200, 1, "ball"),
                                           (2, 100, 2, "planes"), (3, 150, 3, "ball")])
def test_barrier_properties(structure, n, N, seed, kind):
    Y, h, hc = _data(n, N, seed, kind)
    res = _build(n, structure, Y, h, hc)
    assert res.ok, res.status
    assert res.status == "solved"
    B = res.barrier
    b = _local(res)
    tol = 1e-6
    assert np.all(b(Y) <= h + tol), np.max(b(Y) - h)
    assert B.d <= hc + tol  # the centre is a scenario
    assert B.value(np.zeros(n)) == pytest.approx(B.d)
    eig = np.linalg.eigvalsh(B.H)
    assert eig.max() <= -ConstructionConfig().epsilon * (1 - 1e-6)
    assert np.linalg.norm(B.H) <= 1 + 1e-6
    if structure == "diagonal":
        assert np.count_nonzero(B.H - np.diag(np.diag(B.H))) == 0
    # every point of {b >= 0} lies in the unit ball: sample a wider ball
    P = 2.0 * BallSampler(n, 99).unit(20000)
    inside = b(P) >= 0
    assert np.all(np.linalg.norm(P[inside], axis=1) <= 1 + 1e-6)
    if B.peak > 0:  # the maximiser of b is in the ball too
        ystar = np.linalg.solve(-2 * B.H, B.g)
        assert np.linalg.norm(ystar) <= 1 + 1e-6
    # gradient in absolute coordinates: (ℓ/r)(2Hy + g)
    y = Y[0]
    eps = 1e-6
    fd = np.array([(B.value(y + eps * e) - B.value(y - eps * e)) / (2 * eps) for e in np.eye(n)])
    np.testing.assert_allclose(B.gradient(y), fd, atol=1e-6)


@pytest.mark.parametrize("structure", STRUCTURES)
@pytest.mark.parametrize("seed", [0, 4])
def test_active_set_equals_one_shot(structure, seed):
    n, N = 7, 368
    Y, h, hc = _data(n, N, seed)
    small = _build(n, structure, Y, h, hc)
    big = _build(n, structure, Y, h, hc, slots=N + 1, initial_rows=N + 1)
    assert small.ok and big.ok
    assert big.rounds == 1 and big.rows_used == N + 1
    assert small.rows_used < N + 1
    assert small.barrier.d == pytest.approx(big.barrier.d, abs=1e-5)


def test_solver_pool_sizes_do_not_change_the_optimum():
    """One solver per row count: a builder prepared for 8 rows grows its pool
    when a tick needs more, and a later small tick on a smaller solver gives
    the same optimum as a fresh builder (the buffers of one size never spill
    into another's)."""
    n = 7
    Y, h, hc = _data(n, 368, 0)
    Y2, h2, hc2 = _data(n, 200, 1, "ball")
    pooled = BarrierBuilder(n, ConstructionConfig(slots=8, slot_step=8, initial_rows=20))
    assert sorted(pooled._pool) == [8]
    a = pooled.build(Samples(Y, h, hc), UNIT(n))
    assert a.ok and a.rows_used > 8 and max(pooled._pool) >= a.rows_used
    b = pooled.build(Samples(Y2, h2, hc2), UNIT(n))
    ref_a = _build(n, "aligned", Y, h, hc, slots=N_ALL, initial_rows=N_ALL)
    ref_b = _build(n, "aligned", Y2, h2, hc2)
    assert a.barrier.d == pytest.approx(ref_a.barrier.d, abs=1e-5)
    assert b.ok and b.barrier.d == pytest.approx(ref_b.barrier.d, abs=1e-5)
    with pytest.raises(ValueError, match="slot_step"):
        BarrierBuilder(n, ConstructionConfig(slot_step=0))



@pytest.mark.parametrize("structure", STRUCTURES)
def test_first_round_pruned_to_its_binding_rows(structure):
    """Keeping only the first solve's binding rows before adding the violated
    ones: the same optimum as never dropping a row (and as all rows at once),
    every row satisfied, on fewer rows in the final solve."""
    n = 7
    used = {True: [], False: []}
    try:
        for seed, kind in ((0, "planes"), (1, "ball"), (4, "planes"), (5, "ball")):
            Y, h, hc = _data(n, 368, seed, kind)
            res = {}
            for prune in (True, False):
                BarrierBuilder.prune_first_round = prune
                # A poor first set (the 16 highest samples): rows get violated.
                b = BarrierBuilder(n, ConstructionConfig(structure=structure))
                first = tuple(int(i) + 1 for i in np.argsort(-h)[:16])
                res[prune] = b.build(Samples(Y, h, hc), UNIT(n), initial=first)
                assert res[prune].ok, res[prune].status
                used[prune].append(res[prune].rows_used)
            assert res[True].barrier.d == pytest.approx(res[False].barrier.d, abs=1e-5)
            assert res[True].max_violation <= 1e-6
    finally:
        BarrierBuilder.prune_first_round = True
    assert sum(used[True]) < sum(used[False])

N_ALL = 369


def test_active_set_converges_with_non_unique_optimum():
    """2-D example where d is pinned by the centre row (every other dual is
    zero): the active set used to drop those rows and cycle."""
    Y = BallSampler(2, 0).unit(368).copy()
    r = math.sqrt(22.0)
    from cbf_filter.tools.example2d import signed_distance

    h = signed_distance(r * Y) / r ** 2
    hc = float(signed_distance(np.zeros((1, 2)))[0]) / r ** 2
    for s in STRUCTURES:
        res = _build(2, s, Y, h, hc)
        assert res.ok, (s, res.status)
        assert np.all(_local(res)(Y) <= h + 1e-7)
        assert res.barrier.d == pytest.approx(hc, abs=1e-7)


def test_full_matches_cvxpy():
    """The one check of the program against an independent modelling tool
    (cvxpy is pinned in requirements.txt: missing, this test fails, not skips)."""
    import cvxpy as cp
    n, N = 4, 120
    Y, h, hc = _data(n, N, 6)
    res = _build(n, "full", Y, h, hc)
    assert res.ok
    H = cp.Variable((n, n), symmetric=True)
    g = cp.Variable(n)
    d = cp.Variable()
    s = cp.Variable()
    M = cp.bmat([[-H - s * np.eye(n), -cp.reshape(g, (n, 1), order="C") / 2],
                 [-cp.reshape(g, (1, n), order="C") / 2, cp.reshape(s - d, (1, 1), order="C")]])
    quad = cp.hstack([Y[i] @ H @ Y[i] for i in range(N)])
    cons = [quad + Y @ g + d <= h, d <= hc, (M + M.T) / 2 >> 0, s >= 1e-4, cp.norm(H, "fro") <= 1]
    prob = cp.Problem(cp.Maximize(d), cons)
    prob.solve(solver=cp.CLARABEL)
    assert prob.status == "optimal"
    assert res.barrier.d == pytest.approx(float(d.value), abs=1e-5)


@pytest.mark.parametrize("structure", STRUCTURES)
def test_failure_is_a_status(structure):
    n = 7
    Y, h, hc = _data(n, 100, 0)
    h = h.copy()
    h[5] = np.nan
    res = _build(n, structure, Y, h, hc)
    assert not res.ok and res.barrier is None
    assert "non-finite" in res.status
    res = _build(n, structure, Y, h, math.inf)
    assert not res.ok
    # the builder still works afterwards
    Y, h, hc = _data(n, 100, 0)
    assert _build(n, structure, Y, h, hc).ok


def test_bad_structure_is_rejected():
    with pytest.raises(ValueError, match="structure"):
        BarrierBuilder(3, ConstructionConfig(structure="round"))


def test_cbf_rows_option():
    """(16c) rows with a fixed input per sample. With v = 0 they read
    ``γ b(y_i) ≥ 0`` (every sample inside B), feasible for a clear ball."""
    n, N = 7, 200
    Y = BallSampler(n, 2).unit(N).copy()
    h = 0.5 + 0.1 * Y[:, 0]
    b = BarrierBuilder(n, ConstructionConfig(structure="full", cbf_rows=True, kappa_dt=1.0))
    res = b.build(Samples(Y, h, 0.5, np.zeros((N, n))), UNIT(n))
    assert res.ok, res.status
    bv = _local(res)(Y)
    assert np.all(bv >= -1e-6) and np.all(bv <= h + 1e-6)
    # A demanding input may make the program infeasible: a status, never an exception.
    Y, h, hc = _data(n, N, 2)
    res = b.build(Samples(Y, h, hc, np.tile(np.full(n, 0.1), (N, 1))), UNIT(n))
    if res.ok:
        B = res.barrier
        grad = 2 * Y @ B.H + B.g
        assert np.all((grad * 0.1).sum(1) + _local(res)(Y) >= -1e-6)
    else:
        assert res.status and res.barrier is None


def test_contact_basis_spans_the_normals():
    """Orthonormal; the first columns span the given normals, in order;
    (anti)parallel normals add one axis; zero normals are skipped."""
    rng = np.random.default_rng(2)
    a, b = rng.standard_normal(7), rng.standard_normal(7)
    normals = np.vstack([a, -3.0 * a + 1e-9, np.zeros(7), b])
    V = contact_basis(normals)
    np.testing.assert_allclose(V.T @ V, np.eye(7), atol=1e-12)
    np.testing.assert_allclose(V[:, 0], a / np.linalg.norm(a), atol=1e-12)
    # b lies in the span of the first two columns
    proj = V[:, :2] @ (V[:, :2].T @ b)
    np.testing.assert_allclose(proj, b, atol=1e-10)
    assert contact_basis(np.zeros((2, 7))) is None


@pytest.mark.parametrize("tol", [1e-1, 1e-3])
def test_loose_solver_tolerance_still_builds(tol):
    """The active set counts a row as violated only beyond the solver's own
    tolerance: at 1e-1 every build used to fail ('did not converge')."""
    for seed in range(4):
        Y, h, hc = _data(7, 368, seed)
        res = _build(7, "aligned", Y, h, hc, tolerance=tol)
        assert res.ok, res.status
        assert np.max(_local(res)(Y) - h) <= 10 * tol + 1e-6


@pytest.mark.parametrize("structure", ("full", "aligned"))
def test_lazy_rows_give_the_fully_known_result(structure):
    """build() with most samples known only by a lower bound (refine() gives
    the value on demand) returns bit for bit the barrier of the fully known
    samples, refining only some of the rows."""
    n, N = 7, 368
    Y, h, hc = _data(n, N, 4)
    rng = np.random.default_rng(0)
    lower = h - rng.uniform(0.0, 0.05, N)  # certain lower bounds, a little below
    exact = rng.random(N) < 0.1
    lower[exact] = h[exact]
    asked = []

    def refine(idx):
        asked.extend(int(i) for i in idx)
        return h[idx]

    basis = np.linalg.qr(rng.standard_normal((n, n)))[0] if structure == "aligned" else None
    b = BarrierBuilder(n, ConstructionConfig(structure=structure))
    full = b.build(Samples(Y, h.copy(), hc), UNIT(n), basis=basis)
    lazy = b.build(Samples(Y, lower.copy(), hc, refine=refine, exact=exact), UNIT(n), basis=basis)
    assert full.ok and lazy.ok
    np.testing.assert_array_equal(lazy.barrier.H, full.barrier.H)
    np.testing.assert_array_equal(lazy.barrier.g, full.barrier.g)
    assert lazy.barrier.d == full.barrier.d and lazy.active == full.active
    assert 0 < len(asked) < N // 2 and not exact[asked].any()


def test_rebuild_from_the_binding_rows():
    """binding: the active rows with a non-zero dual, centre row included
    when it binds; a rebuild that loads only them plus a new row reaches the
    optimum of the one that loads every previous active row."""
    n, N = 7, 368
    Y, h, hc = _data(n, N, 5)
    b = BarrierBuilder(n, ConstructionConfig(structure="aligned"))
    first = b.build(Samples(Y, h, hc), UNIT(n))
    assert first.ok
    assert set(first.binding) <= set(first.active)
    assert 0 < len(first.binding) < len(first.active)
    assert first.support == sum(1 for a in first.binding if a != 0)
    # a new sample where the barrier is highest, below it: violated
    B = first.barrier
    y_new = np.linalg.solve(-2.0 * B.H, B.g) * 0.5
    y_new *= min(1.0, 0.9 / max(np.linalg.norm(y_new), 1e-9))
    h_new = float(_local(first)(y_new[None, :])[0]) - 0.05
    Y2, h2 = np.vstack([Y, y_new]), np.append(h, h_new)
    full = b.build(Samples(Y2, h2, hc), UNIT(n), initial=first.active + (N + 1,))
    lean = b.build(Samples(Y2, h2, hc), UNIT(n), initial=first.binding + (N + 1,))
    assert full.ok and lean.ok
    assert lean.barrier.d == pytest.approx(full.barrier.d, abs=1e-6)
    assert float(_local(lean)(y_new[None, :])[0]) <= h_new + 1e-6


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_lazy_rows_lowest_are_the_fully_known_lowest(seed):
    """LazyRows.lowest: the k rows of lowest ĥ − ideal, in order, as with
    every row known, refining only rows whose bound could be among them."""
    from cbf_filter.core.distance.lazy import LazyRows
    rng = np.random.default_rng(seed)
    N, k = 300, 23
    value = rng.normal(size=N)
    bound = value - rng.exponential(0.5, N)
    ideal = rng.normal(scale=0.3, size=N)
    refined = []

    def refine(idx):
        refined.extend(int(i) for i in idx)
        return value[idx]

    exact = rng.random(N) < 0.2
    rhs = np.concatenate([[0.0], np.where(exact, value, bound)])
    rows = LazyRows(rhs, N, refine, exact)
    got = rows.lowest(ideal, k)
    np.testing.assert_array_equal(got, np.argsort(value - ideal)[:k])
    assert len(refined) == len(set(refined)) and not exact[refined].any()
    # Refined: the k lowest bounds, then the rows whose bound is at or below
    # the k-th lowest value known after that.
    first = np.argsort(np.where(exact, value, bound) - ideal)[:k]
    known = exact.copy()
    known[first] = True
    kth = np.sort((value - ideal)[known])[k - 1]
    assert all(i in set(first.tolist()) or bound[i] - ideal[i] <= kth for i in refined)
    assert len(refined) < N - exact.sum()  # (not every unknown row)


def test_solver_update_reads_the_fixed_patterns_data():
    """The values each solve loads into Clarabel (``A.ravel()[data_idx]``) are
    the entries of the solver's fixed pattern in CSC order (by column, then
    row), and every nonzero a build can write lies in that pattern."""
    b = BarrierBuilder(7)
    pool = b._slots_for(20)
    A = pool.A.copy()  # (the fixed rows as set up; the scenario rows as a build writes them)
    b.features(np.random.default_rng(3).standard_normal((20, 7)), A[:20])
    rows, cols = np.unravel_index(pool.data_idx, A.shape)
    order = np.lexsort((rows, cols))
    np.testing.assert_array_equal(order, np.arange(len(order)))
    inside = np.zeros(A.shape, dtype=bool)
    inside[rows, cols] = True
    assert np.all(A[~inside] == 0.0) and A[inside].any()

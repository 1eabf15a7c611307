"""Depth-cloud core (cbf_filter/core/obstacles/cloud): PointCloud2 parsing and every
refused layout, crops and voxels, primitive distances and rays against coal,
the self-filter on the ray caster's ground truth, and the distance bounds
against the exact distance."""
from __future__ import annotations

import math

import coal
import numpy as np
import pytest

from cbf_filter.core.obstacles.cloud import preprocess as prep
from cbf_filter.core.obstacles.cloud.pointcloud import (FLOAT32, FLOAT64, XYZ_FIELDS, CloudFormatError,
                                              pack_xyz, parse_xyz)
from cbf_filter.core.obstacles.cloud.preprocess import (CloudConfig, CloudLimitError, VoxelGrid,
                                              check_bound, crop_and_transform, voxelize)
from cbf_filter.core.obstacles.cloud.shapes import Shape, ShapeError
from cbf_filter.core.obstacles.cloud.staleness import age_margin, cloud_state, protective_separation


def _parse(xyz, **kw):
    data, ps, rs = pack_xyz(xyz)
    a = np.asarray(xyz)
    w, h = (a.shape[1], a.shape[0]) if a.ndim == 3 else (a.shape[0], 1)
    args = dict(fields=XYZ_FIELDS, point_step=ps, row_step=rs, width=w, height=h,
                is_bigendian=False, data=data)
    args.update(kw)
    return parse_xyz(**args)


# ------------------------------------------------------------------ parsing
def test_parse_round_trip_drops_nan_and_inf_and_keeps_pixel_index():
    rng = np.random.default_rng(1)
    img = rng.normal(size=(4, 5, 3)).astype(np.float32)
    img[0, 1] = np.nan
    img[2, 3, 2] = np.inf
    img[3, 0, 0] = -np.inf
    pts = _parse(img)
    assert pts.received == 20 and len(pts.xyz) == 17
    flat = img.reshape(-1, 3)
    assert np.array_equal(pts.xyz, flat[pts.index])
    assert set(range(20)) - set(pts.index.tolist()) == {1, 13, 15}


def test_parse_finds_xyz_by_fields_with_rgb_interleaved_row_padding_and_big_endian():
    rng = np.random.default_rng(2)
    w, h, ps = 3, 2, 20
    row_step = w * ps + 4  # 4 bytes of padding per row
    xyz = rng.normal(size=(h, w, 3)).astype(np.float32)
    buf = bytearray(row_step * h)
    for big in (False, True):
        f4 = ">f4" if big else "<f4"
        for r in range(h):
            for c in range(w):
                base = r * row_step + c * ps
                buf[base:base + 4] = np.float32(7.0).astype(f4).tobytes()  # rgb first
                buf[base + 4:base + 16] = xyz[r, c].astype(f4).tobytes()[::1]
        fields = [("rgb", 0, FLOAT32, 1), ("z", 12, FLOAT32, 1), ("x", 4, FLOAT32, 1),
                  ("y", 8, FLOAT32, 1)]
        pts = parse_xyz(fields, ps, row_step, w, h, big, bytes(buf))
        assert np.array_equal(pts.xyz, xyz.reshape(-1, 3))


@pytest.mark.parametrize("change, message", [
    (dict(fields=XYZ_FIELDS[:2]), "field 'z' is missing"),
    (dict(fields=(("x", 0, FLOAT64, 1),) + XYZ_FIELDS[1:]), "field 'x': datatype float64"),
    (dict(fields=XYZ_FIELDS[:2] + (("z", 8, FLOAT32, 2),)), "field 'z': count 2"),
    (dict(fields=XYZ_FIELDS[:2] + (("z", 14, FLOAT32, 1),)), "field 'z': offset 14"),
    (dict(row_step=8), "field 'row_step'"),
    (dict(data=b"\0" * 10), "field 'data': 10 bytes"),
    (dict(point_step=0), "field 'point_step'"),
    (dict(fields=(("x", 0, FLOAT32),)), "expected (name, offset, datatype, count)"),
])
def test_bad_layouts_are_refused_with_one_line_naming_the_field(change, message):
    with pytest.raises(CloudFormatError) as err:
        _parse(np.zeros((2, 3), dtype=np.float32), **change)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_all_nan_and_empty_clouds_parse_to_no_points():
    assert len(_parse(np.full((3, 3), np.nan)).xyz) == 0
    assert len(_parse(np.zeros((0, 3))).xyz) == 0


# ---------------------------------------------------------- crops and voxels
def test_range_and_workspace_crops_and_the_camera_transform():
    cfg = CloudConfig(min_range=0.5, max_range=2.0, workspace_min=[-1, -1, 0],
                      workspace_max=[1, 1, 1])
    R = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], dtype=float)  # optical z -> scene x
    t = np.array([-1.5, 0.0, 0.5])
    xyz = np.array([[0, 0, 0.3],   # too near
                    [0, 0, 1.0],   # scene (-0.5, 0, 0.5): kept
                    [0, 0, 2.5],   # too far
                    [0, 0.6, 1.0],  # scene z = -0.1: outside the workspace
                    [0.2, -0.1, 1.8]])  # scene (0.3, -0.2, 0.6): kept
    P, idx = crop_and_transform(xyz, R, t, cfg)
    assert idx.tolist() == [1, 4]
    assert np.allclose(P, xyz[idx] @ R.T + t, atol=1e-6)


def test_voxel_counts_min_points_and_both_counting_paths(monkeypatch):
    cfg = CloudConfig(voxel=0.1, min_points_per_voxel=3, workspace_min=[0, 0, 0],
                      workspace_max=[1, 1, 1])
    rng = np.random.default_rng(3)
    P = np.vstack([rng.uniform(0.1, 0.2, (5, 3)), rng.uniform(0.5, 0.6, (2, 3)),
                   rng.uniform(0.0, 1.0, (200, 3))]).astype(np.float32)
    grid = VoxelGrid.of(cfg)
    monkeypatch.setattr(prep, "DENSE_RATIO", 1 << 40)
    dense = voxelize(P, grid, 3)
    monkeypatch.setattr(prep, "DENSE_CELLS", 0)
    sparse = voxelize(P, grid, 3)
    assert np.array_equal(dense.keys, sparse.keys) and np.array_equal(dense.counts, sparse.counts)
    keys = grid.keys(P)
    for k, c in zip(dense.keys, dense.counts):
        assert c == np.sum(keys == k) >= 3
    assert set(np.unique(keys)) - set(dense.keys) == {k for k in np.unique(keys)
                                                      if np.sum(keys == k) < 3}
    # every point of a kept cell is within half a diagonal of its centre
    cell_of = {int(k): i for i, k in enumerate(dense.keys)}
    for p, k in zip(P, keys):
        if int(k) in cell_of:
            assert np.linalg.norm(p - dense.centres[cell_of[int(k)]]) <= cfg.half_diagonal + 1e-6


def test_the_bound_refuses_with_the_count():
    cfg = CloudConfig(voxel=0.1, min_points_per_voxel=1, max_voxels=5,
                      workspace_min=[0, 0, 0], workspace_max=[1, 1, 1])
    P = np.random.default_rng(4).uniform(0, 1, (500, 3))
    cloud = voxelize(P, VoxelGrid.of(cfg), 1)
    with pytest.raises(CloudLimitError, match=rf"{len(cloud.keys)} voxels kept, over the bound "
                                              r"max_voxels = 5"):
        check_bound(cloud, cfg.max_voxels)


def test_bad_config_is_refused():
    with pytest.raises(ValueError, match="voxel"):
        CloudConfig(voxel=0)
    with pytest.raises(ValueError, match="workspace_max"):
        CloudConfig(workspace_min=[0, 0, 0], workspace_max=[1, 0, 1])


# ------------------------------------------------------------------- shapes
SHAPES = [
    (Shape("sphere", np.array([0.1])), coal.Sphere(0.1)),
    (Shape("box", np.array([0.1, 0.2, 0.05])), coal.Box(0.2, 0.4, 0.1)),
    (Shape("cylinder", np.array([0.05, 0.15])), coal.Cylinder(0.05, 0.3)),
    (Shape("capsule", np.array([0.04, 0.1])), coal.Capsule(0.04, 0.2)),
]


@pytest.mark.parametrize("shape, geom", SHAPES, ids=[s.kind for s, _ in SHAPES])
def test_sdf_matches_coal_and_rays_land_on_the_surface(shape, geom):
    rng = np.random.default_rng(5)
    P = rng.uniform(-0.35, 0.35, (300, 3))
    d = shape.sdf(P)
    req, probe = coal.DistanceRequest(), coal.Sphere(1e-9)
    for p, di in zip(P[:60], d[:60]):
        res = coal.DistanceResult()
        coal.distance(geom, coal.Transform3s(), probe, coal.Transform3s(np.eye(3), p), req, res)
        if res.min_distance > 1e-6:  # coal's penetration depth inside is not our sdf's sign
            assert di == pytest.approx(res.min_distance, abs=1e-6)
        else:
            assert di <= 1e-6
    O = rng.normal(size=(400, 3))
    O = 0.6 * O / np.linalg.norm(O, axis=1, keepdims=True)
    D = rng.uniform(-0.2, 0.2, (400, 3)) - O
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    t = shape.ray(O, D)
    hit = np.isfinite(t)
    assert 20 < hit.sum() < 400
    assert np.allclose(shape.sdf(O[hit] + t[hit, None] * D[hit]), 0.0, atol=1e-9)
    # a missed ray passes outside: its closest approach to the origin is clear
    for frac in np.linspace(0, 1.2, 13):
        assert np.all(shape.sdf(O[~hit] + frac * D[~hit] * 0.6) > -1e-12)


def test_convex_hull_of_a_box_equals_the_box():
    box = Shape("box", np.array([0.1, 0.2, 0.05]))
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    hull = Shape.convex(corners * box.size)
    rng = np.random.default_rng(6)
    P = rng.uniform(-0.3, 0.3, (500, 3))
    inside = box.sdf(P) <= 0
    assert np.array_equal(hull.sdf(P) <= 0, inside)
    assert np.all(hull.sdf(P) <= box.sdf(P) + 1e-12)  # a lower bound off the faces
    O = np.tile([0.0, 0.0, 1.0], (100, 1))
    D = np.column_stack([rng.uniform(-0.2, 0.2, (100, 2)), -np.ones(100)])
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    assert np.allclose(hull.ray(O, D), box.ray(O, D))
    with pytest.raises(ShapeError, match="convex hull of 3 vertices"):
        Shape.convex(np.eye(3))


@pytest.mark.parametrize("shape", [s for s, _ in SHAPES] + [
    Shape("ellipsoid", np.array([0.1, 0.05, 0.2])),
    Shape.convex(np.random.default_rng(12).normal(size=(40, 3)) * [0.05, 0.04, 0.15])],
    ids=lambda s: s.kind)
def test_sphere_cover_contains_the_shape(shape):
    rng = np.random.default_rng(7)
    P = rng.uniform(-0.3, 0.3, (20000, 3))
    P = P[shape.sdf(P) <= 0]
    C, R = shape.sphere_cover(0.04)
    inside = np.linalg.norm(P[:, None, :] - C[None], axis=2) <= R[None] + 1e-12
    assert inside.any(axis=1).all()


# --------------------------------------------------------------- staleness
def test_staleness_states_margin_and_the_iso_formula():
    assert cloud_state(5.0, None, 1.0) == "waiting"
    assert cloud_state(5.0, 3.9, 1.0) == "stale"
    assert cloud_state(5.0, 4.5, 1.0) == "fresh"
    assert cloud_state(5.0, 0.0, 0.0) == "fresh"  # 0 disables the check
    assert age_margin(0.1, 1.6, 0.05) == pytest.approx(0.24)
    assert age_margin(-0.01, 1.6) == 0.0
    with pytest.raises(ValueError):
        age_margin(float("nan"), 1.0)
    # 1.6 m/s over 0.1 s reaction + 0.3 s stop, robot 0.5 m/s, 0.1 m stopping
    assert protective_separation(0.5, 0.1, 0.3, 0.1) == pytest.approx(
        1.6 * 0.4 + 0.05 + 0.1)
    assert math.isclose(protective_separation(0, 0, 0, 0, v_human=0), 0.0)

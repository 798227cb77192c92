"""Batched kernels (B hypotheses in one launch) against the same kernels run on each member alone."""

import numpy as np
import pytest

from silpose.data import SHAPE, body_mesh
from silpose.kernels import loops, projection as P
from silpose.kernels.raster import RasterBatch, rasterize
from silpose.kernels.sample import sample_field
from silpose.kernels.visible import incidence, visible_area, visible_nodes

MOVES = np.array([[1, 0, 0, 0], [1, 1, 0, 0], [1, 0, 1, 0], [1, 0, 1, 1]], np.int32)   # a small tree
CAMERA = {"fx": 500.0, "fy": 480.0, "cx": 320.0, "cy": 240.0, "R": np.eye(3), "t": np.array([0.0, 0.0, 4.0])}


@pytest.fixture(scope="module")
def placements():
    """B placements of the body mesh: shifted, scaled in depth, one cut by the near plane, one off-image;
    enough of them that the batched short loops run in parallel (the single ones serially)."""
    xy, z, tri = body_mesh()
    rng = np.random.default_rng(5)
    b = loops.SHORT // len(xy) + 3
    xys = np.stack([xy + rng.uniform(-40, 40, 2) for _ in range(b)])
    zs = np.stack([z * rng.uniform(0.8, 1.2) for _ in range(b)])
    zs[1, : len(z) // 3] = 1e-4          # behind the near plane: the whole image is that member's box
    xys[2] += 5000.0                     # nowhere in the image: an empty box
    assert not loops.serial(b * len(xy))
    return xys, zs, tri


def test_batched_raster_equals_each_alone(placements):
    xys, zs, tri = placements
    batch = rasterize(xys, zs, tri, SHAPE, cull=1)
    assert isinstance(batch, RasterBatch) and len(batch) == len(xys)
    assert batch[1].box == (0, SHAPE[0], 0, SHAPE[1]) and batch[2].covered == 0
    for member, xy, z in zip(batch, xys, zs):
        alone = rasterize(xy, z, tri, SHAPE, cull=1)
        assert member.box == alone.box
        np.testing.assert_array_equal(member.box_id, alone.box_id)
        np.testing.assert_array_equal(member.box_depth, alone.box_depth)


def test_batched_visibility_equals_each_alone(placements):
    xys, zs, tri = placements
    inc = incidence(tri, xys.shape[1])
    batch = rasterize(xys, zs, tri, SHAPE)
    together = visible_area(batch, xys, zs, tri, incident=inc, near=1e-3)
    nodes = visible_nodes(batch, xys, zs, near=1e-3)
    assert nodes.shape == zs.shape
    for b, (member, xy, z) in enumerate(zip(batch, xys, zs)):
        alone = visible_area(rasterize(xy, z, tri, SHAPE), xy, z, tri, incident=inc, near=1e-3)
        np.testing.assert_array_equal(together[b].nodes, alone.nodes)
        np.testing.assert_array_equal(nodes[b], alone.nodes)
        np.testing.assert_array_equal(together[b].triangles, alone.triangles)
        np.testing.assert_array_equal(together[b].gradient, alone.gradient)
        assert together[b].area == alone.area


def test_batched_sampling_is_sampling_of_the_concatenated_points(placements):
    xys, _, _ = placements
    field = np.random.default_rng(1).uniform(0, 9, (60, 80)).astype(np.float32)
    pts = xys.reshape(-1, 2) / 8.0
    value, grad, hess = sample_field(field, pts)
    k = len(pts) // 7
    v1, g1, h1 = sample_field(field, pts[:k])     # a short run (serial) against the long one (parallel)
    # the same to rounding: on an AMD EPYC the two compiled loops differ in the last bits
    # (3.6e-15 of values up to 9); on the machines before it they were equal bit for bit
    for long, short in ((value[:k], v1), (grad[:k], g1), (hess[:k], h1)):
        np.testing.assert_allclose(long, short, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("shared_local", [True, False])
def test_batched_projection_equals_each_alone(shared_local):
    rng = np.random.default_rng(2)
    n, b = 300, loops.SHORT // 300 + 2
    group = rng.integers(0, 4, n)
    art = P.articulation(group, [0, 0, 1, 2, 2, 3, 1, 3], MOVES, [0, 1, 2, 3, -1, 4, 5, 5], 7)
    rotation = np.linalg.qr(rng.normal(size=(b, 4, 3, 3)))[0]
    origin = rng.normal(size=(b, 4, 3)) * 0.3
    twists = rng.normal(size=(b, 6, 8))
    local = rng.uniform(-1, 1, (n, 3)) if shared_local else rng.uniform(-1, 1, (b, n, 3))
    out = P.project_articulated(local, rotation, origin, **CAMERA, articulation=art, twists=twists)
    assert out[0].shape == (b, n, 3) and out[4].shape == (b, n, 2, 7)
    for m in range(0, b, 7):
        alone = P.project_articulated(local if shared_local else local[m], rotation[m], origin[m], **CAMERA,
                                      articulation=art, twists=twists[m])
        for got, want in zip(out, alone):
            np.testing.assert_array_equal(got[m], want)


def test_a_camera_per_hypothesis_projects_each_as_its_own_camera_alone():
    """B views of one pose in one launch: hypothesis m through camera m equals it alone through that camera."""
    rng = np.random.default_rng(3)
    n, b = 200, 4
    group = rng.integers(0, 4, n)
    art = P.articulation(group, [0, 0, 1, 2, 2, 3, 1, 3], MOVES, [0, 1, 2, 3, -1, 4, 5, 5], 7)
    rotation = np.broadcast_to(np.linalg.qr(rng.normal(size=(4, 3, 3)))[0], (b, 4, 3, 3))
    origin = np.broadcast_to(rng.normal(size=(4, 3)) * 0.3, (b, 4, 3))
    twists = np.broadcast_to(rng.normal(size=(6, 8)), (b, 6, 8))
    local = rng.uniform(-1, 1, (n, 3))
    cams = [{**CAMERA, "fx": CAMERA["fx"] * (1 + 0.1 * m), "cx": CAMERA["cx"] + 3 * m,
             "R": np.linalg.qr(rng.normal(size=(3, 3)))[0],
             "t": np.asarray(CAMERA["t"], float) + (0, 0, 0.5 * m)} for m in range(b)]
    table = {k: np.stack([c[k] for c in cams]) for k in CAMERA}
    out = P.project_articulated(local, rotation, origin, **table, articulation=art, twists=twists)
    for m in range(b):
        alone = P.project_articulated(local, rotation[m], origin[m], **cams[m], articulation=art, twists=twists[m])
        for got, want in zip(out, alone):
            np.testing.assert_array_equal(got[m], want)
    with pytest.raises(ValueError, match="3 cameras for 4 hypotheses"):
        P.project_articulated(local, rotation, origin, **{k: v[:3] for k, v in table.items()}, articulation=art,
                              twists=twists)
    with pytest.raises(ValueError, match="one camera"):
        P.pinhole_project(local, **table)

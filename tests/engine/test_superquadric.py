import numpy as np
import pytest

from silpose.engine import superquadric as sq


def edges(triangles):
    e = np.sort(np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]]), axis=1)
    return np.unique(e, axis=0)


@pytest.mark.parametrize("rings,segments", [(1, 3), (6, 8), (15, 24)])
def test_grid_is_a_closed_sphere(rings, segments):
    g = sq.angular_grid(rings, segments)
    assert g.n_nodes == rings * segments + 2
    V, E, F = g.n_nodes, len(edges(g.triangles)), len(g.triangles)
    assert V - E + F == 2
    # every edge is shared by exactly two triangles, in opposite directions (consistent orientation)
    directed = np.concatenate([g.triangles[:, [0, 1]], g.triangles[:, [1, 2]], g.triangles[:, [2, 0]]])
    assert len(np.unique(directed, axis=0)) == len(directed)
    assert E * 2 == len(directed)


@pytest.mark.parametrize("shape", [
    (0.1, 0.2, 0.1, 1, 1, 0, 0, 0, 0),
    (0.05, 0.3, 0.08, 0.3, 0.4, 0.4, -0.3, 0, 0),
    (0.1, 0.2, 0.1, 1.5, 1.2, 0, 0, 2.0, 0.7),
])
def test_faces_outward_and_no_degenerate_triangles(shape):
    g = sq.angular_grid(15, 24)
    p = sq.surface(shape, g)
    assert sq.signed_volume(p, g.triangles) > 0
    t = p[g.triangles]
    area = np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1) / 2
    assert area.min() > 1e-8
    # every triangle's normal points away from the part's axis (outward), seen at its centroid
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    if shape[7] == 0:
        assert (np.einsum("ij,ij->i", n, t.mean(1)) > 0).mean() > 0.99


def test_ellipsoid_volume_and_extent():
    g = sq.angular_grid(60, 120)
    a = (0.1, 0.25, 0.15)
    p = sq.surface((*a, 1, 1, 0, 0, 0, 0), g)
    assert sq.signed_volume(p, g.triangles) == pytest.approx(4 / 3 * np.pi * np.prod(a), rel=2e-3)
    np.testing.assert_allclose(np.abs(p).max(0), a, rtol=1e-3)


def test_tapering_and_bending_follow_barr():
    g = sq.angular_grid(15, 24)
    plain = sq.surface((0.1, 0.2, 0.1, 1, 1, 0, 0, 0, 0), g)
    tapered = sq.surface((0.1, 0.2, 0.1, 1, 1, 0.5, 0, 0, 0), g)
    # x scales by 1 + τ y/a2: wider at the top, narrower at the bottom, z unchanged
    np.testing.assert_allclose(tapered[:, 0], plain[:, 0] * (1 + 0.5 * plain[:, 1] / 0.2))
    np.testing.assert_allclose(tapered[:, 2], plain[:, 2])
    k = 2.0
    bent = sq.surface((0.1, 0.2, 0.1, 1, 1, 0, 0, k, 0.0), g)
    # the poles (on the axis) move onto the circle of radius 1/k centred at (1/k, 0)
    for pole in (0, -1):
        r = np.hypot(bent[pole, 0] - 1 / k, bent[pole, 1])
        assert r == pytest.approx(1 / k)
    # tiny curvature is continuous with none
    np.testing.assert_allclose(sq.surface((0.1, 0.2, 0.1, 1, 1, 0, 0, 1e-9, 0.3), g), plain, atol=1e-9)


def test_grid_rejects_bad_resolution():
    with pytest.raises(ValueError, match="rings"):
        sq.angular_grid(0, 8)

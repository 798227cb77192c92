"""Test images, meshes and bodies, as ``skimage.data``: numpy and OpenCV only.

Kernel and engine tests and the benchmarks draw their inputs from here, so no
layer's tests depend on a higher one: a person-like mask and the noise of
background subtraction (:func:`person_mask`, :func:`noisy`), a body-like mesh
already projected to 640×480 (:func:`body_mesh`), and a body model of another
person than the default (:func:`another_body`; the engine is imported when it
is called).

Examples
--------
>>> from silpose.data import person_mask, noisy
>>> mask = person_mask(120, 160)
>>> mask.shape, mask.dtype, bool(mask[55, 80])
((120, 160), dtype('bool'), True)
>>> int((noisy(mask, seed=1) != mask).sum()) > 0
True
"""

import cv2
import numpy as np

__all__ = ["CAMERA", "SHAPE", "another_body", "body_mesh", "noisy", "person_mask"]

def person_mask(height: int = 480, width: int = 640) -> np.ndarray:
    """A person-like silhouette (torso ellipse, head disk, four limb capsules), bool (H, W).

    Drawn with OpenCV in a frame of the given size, scaled with the height, arms
    spread so that every limb is its own branch of the skeleton.
    """
    s = height / 480.0
    m = np.zeros((height, width), np.uint8)
    cx = width / 2.0

    def pt(x, y):
        return int(round(cx + x * s)), int(round(y * s))

    cv2.ellipse(m, pt(0, 220), (int(45 * s), int(80 * s)), 0, 0, 360, 1, -1)
    cv2.circle(m, pt(0, 110), int(28 * s), 1, -1)
    limbs = [((-35, 160), (-120, 255)), ((35, 160), (110, 75)),       # arms
             ((-22, 285), (-55, 445)), ((22, 285), (60, 445))]        # legs
    for a, b in limbs:
        cv2.line(m, pt(*a), pt(*b), 1, max(3, int(22 * s)), cv2.LINE_8)
    return m.astype(bool)


def noisy(mask: np.ndarray, seed: int = 0, *, speckle: float = 0.002, holes: int = 12,
          jag: float = 2.0) -> np.ndarray:
    """``mask`` with the noise of background subtraction, bool (H, W).

    Spurious foreground pixels and small blobs outside (``speckle`` of the
    pixels), small holes inside (``holes`` disks of 5 px), and a jagged
    boundary (the mask dilated or eroded by up to ``jag`` px along random runs
    of the contour).
    """
    rng = np.random.default_rng(seed)
    m = mask.copy()
    H, W = m.shape
    u8 = m.astype(np.uint8)
    grow = cv2.dilate(u8, np.ones((2 * int(jag) + 1,) * 2, np.uint8)).astype(bool)
    shrink = cv2.erode(u8, np.ones((2 * int(jag) + 1,) * 2, np.uint8)).astype(bool)
    # smooth random field along the boundary: +1 grows, -1 shrinks
    field = cv2.GaussianBlur(rng.standard_normal((H, W)).astype(np.float32), (0, 0), 3.0)
    field /= field.std() + 1e-12
    m = np.where(field > 0.8, grow, np.where(field < -0.8, shrink, m))
    m |= rng.random((H, W)) < speckle
    blobs = rng.random((H, W)) < speckle / 20
    m |= cv2.dilate(blobs.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    centres = np.zeros((H, W), np.uint8)
    centres.flat[rng.choice(np.flatnonzero(shrink), size=min(holes, int(shrink.sum())),
                            replace=False)] = 1
    disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
    m &= ~cv2.dilate(centres, disk).astype(bool)
    return m


SHAPE = (480, 640)
CAMERA = (500.0, 500.0, 319.5, 239.5)     # fx, fy, cx, cy of a 640x480 pinhole

# A standing person 3 m away, as ellipsoids: (centre x, y, z; semi-axes a, b, c), metres,
# camera frame (x right, y down, z forward).
PARTS = (
    ((0.0, -0.25, 3.0), (0.17, 0.30, 0.11)),      # torso
    ((0.0, -0.72, 3.0), (0.10, 0.12, 0.10)),      # head
    ((0.0, 0.12, 3.0), (0.16, 0.10, 0.10)),       # pelvis
    ((-0.23, -0.35, 2.95), (0.05, 0.16, 0.05)),   # upper arms
    ((0.23, -0.35, 2.95), (0.05, 0.16, 0.05)),
    ((-0.30, -0.05, 2.85), (0.04, 0.15, 0.04)),   # forearms
    ((0.33, -0.08, 3.05), (0.04, 0.15, 0.04)),
    ((-0.09, 0.42, 3.0), (0.07, 0.22, 0.07)),     # thighs
    ((0.09, 0.42, 3.0), (0.07, 0.22, 0.07)),
    ((-0.10, 0.85, 3.0), (0.05, 0.22, 0.05)),     # shins
    ((0.10, 0.85, 2.95), (0.05, 0.22, 0.05)),
)


def body_mesh(n: int = 24):
    """A body-like closed mesh projected to 640x480: ``(xy, depth, triangles)``.

    Eleven overlapping ellipsoids, each a UV sphere with ``n`` latitude rings and
    ``n`` meridians (``2 n (n - 1)`` triangles per part; 12,144 in all for n=24).
    """
    lat = np.linspace(0.0, np.pi, n + 1)[1:-1]
    lon = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    unit = np.concatenate([
        [[0.0, -1.0, 0.0]],
        np.stack([np.sin(lat)[:, None] * np.cos(lon), -np.cos(lat)[:, None] * np.ones(n),
                  np.sin(lat)[:, None] * np.sin(lon)], -1).reshape(-1, 3),
        [[0.0, 1.0, 0.0]],
    ])
    ring = lambda k: 1 + k * n + np.arange(n)                       # noqa: E731
    nxt = lambda k: 1 + k * n + (np.arange(n) + 1) % n               # noqa: E731
    south = len(unit) - 1
    tris = [np.stack([np.zeros(n, int), nxt(0), ring(0)], 1)]
    for k in range(n - 2):
        tris += [np.stack([ring(k), nxt(k), nxt(k + 1)], 1),
                 np.stack([ring(k), nxt(k + 1), ring(k + 1)], 1)]
    tris.append(np.stack([ring(n - 2), nxt(n - 2), np.full(n, south)], 1))
    tris = np.concatenate(tris)
    points, triangles = [], []
    for centre, axes in PARTS:
        triangles.append(tris + sum(len(p) for p in points))
        points.append(np.asarray(centre) + unit * np.asarray(axes))
    points, triangles = np.concatenate(points), np.concatenate(triangles)
    fx, fy, cx, cy = CAMERA
    z = points[:, 2]
    xy = np.stack([fx * points[:, 0] / z + cx, fy * points[:, 1] / z + cy], 1)
    return xy, z, triangles


def another_body(seed: int, *, rings: int = 24, segments: int = 36) -> tuple:
    """A different person for synthetic targets: a finer mesh, other shape and proportions.

    Every part's widths (a1, a3) change by 6–10 % either way, its length (a2)
    by up to 3 %, its superquadric exponents by up to ±0.1, and the
    proportions by up to 5 %; left and right parts change alike (people are
    nearly symmetric). Returns the model and its rest pose, feet on the floor.
    Fitting such targets with the default model avoids the "inverse crime" of
    fitting a model to its own renderings.
    """
    from silpose.engine import superquadric as sq
    from silpose.engine.body import BodyModel

    rng = np.random.default_rng([seed, 1])
    model = BodyModel.default(rings=rings, segments=segments)
    x = model.rest_pose()
    shape = x[model.shape_slice].reshape(-1, 9).copy()
    kinds = sorted({p.name.removeprefix("l_").removeprefix("r_") for p in model.parts})
    kind = np.array([kinds.index(p.name.removeprefix("l_").removeprefix("r_")) for p in model.parts])
    n = len(kinds)
    widths = 1 + rng.choice([-1.0, 1.0], (n, 2)) * rng.uniform(0.06, 0.10, (n, 2))
    shape[:, [0, 2]] *= widths[kind]
    shape[:, 1] *= (1 + rng.uniform(-0.03, 0.03, n))[kind]
    shape[:, 3:5] += rng.uniform(-0.1, 0.1, (n, 2))[kind]
    x[model.shape_slice] = np.clip(shape, sq.SHAPE_LOWER, sq.SHAPE_UPPER).ravel()
    props = model.proportion_slice
    x[props] *= 1 + rng.uniform(-0.05, 0.05, props.stop - props.start)
    x = model.check(x, clip=True)
    x[model.index["root_ty"]] -= model.mesh(x).vertices[:, 1].min()
    return model, x

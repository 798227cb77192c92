"""What a run assumes when the user gives no camera and no body: :func:`default_camera`
for an uncalibrated video (when the walker does not calibrate it) and :func:`default_body`,
its mesh as fine as the person's size in the image needs."""

from __future__ import annotations

from silpose.engine import BodyModel, Camera

__all__ = ["FINE_MESH_PX", "default_body", "default_camera"]


def default_camera(width: int, height: int, *, fov_y_deg: float = 55.0, eye=(0.0, 1.2, 5.0),
                   target=(0.0, 1.2, 0.0)) -> Camera:
    """The camera assumed for an uncalibrated video.

    By default 1.2 m above the floor (y = 0), looking horizontally along −z at
    a subject about 5 m away, 55° vertical field of view, principal point at
    the centre, square pixels.

    Examples
    --------
    >>> cam = default_camera(640, 480)
    >>> cam.width, cam.height, [round(float(v), 2) for v in cam.center]
    (640, 480, [0.0, 1.2, 5.0])
    """
    return Camera.look_at(eye, target, width=width, height=height, fov_y_deg=fov_y_deg)


#: A person this many pixels tall or more gets the default mesh; a smaller one the coarse mesh.
FINE_MESH_PX = 200


def default_body(roi=None, views: int = 1) -> BodyModel:
    """The default body, its mesh as fine as the person's size in the image needs: the default
    15 rings × 24 segments per part, or 8 × 12 for a person (the ``roi``'s height) under
    :data:`FINE_MESH_PX` pixels tall, where a ring of the finer mesh spans under two pixels of
    a limb (and an LM iteration costs about 1.5 × as much, docs/BENCHMARKS.md), and for
    several ``views``, where each view's silhouette checks the others' and the coarse mesh
    fits as well: on the 4-view mocap benchmark 43.0 mm against 43.3 (six clips, 60 frames,
    people 70–340 px tall), an evaluation of the four views in 8.8 ms against 16.2.

    Examples
    --------
    >>> default_body().rings, default_body((250, 214, 40, 100)).rings, default_body(views=4).rings
    (15, 8, 8)
    """
    if (roi is not None and roi[3] < FINE_MESH_PX) or views > 1:
        return BodyModel.default(rings=8, segments=12)
    return BodyModel.default()

"""Two walkers crossing, tracked end to end: the model stays on the chosen one (against the truth)."""

import cv2
import numpy as np

from silpose.data import another_body
from silpose.engine import BodyModel, Camera, draw_model, render_silhouette
from silpose.tracking.log import read_log
from silpose.tracking.run import track
from silpose.tracking.sources import Frame

CAMERA = Camera.look_at((0, 1.5, 6.0), (0, 0.9, 0), width=320, height=240, fov_y_deg=50)


class Crossing:
    """The subject walks right in front, another person (in grey) walks left behind it."""

    name, fps, size, camera = "crossing", 25.0, (320, 240), CAMERA

    def __init__(self, frames=22):
        self.frames = frames
        self.model, self.rest = another_body(4, rings=10, segments=16)
        self.background = np.full((240, 320, 3), (150, 105, 145), np.uint8)

    def pose(self, who: int, k: int) -> np.ndarray:
        x0, direction, z = ((-0.7, 1, 0.0), (0.7, -1, -1.2))[who]
        phi = 0.3 * k                                     # 1.5 m/s at 25 fps: 6 cm a frame
        x = self.model.pose(self.rest, root_tx=x0 + direction * 0.06 * k, root_tz=z,
                            root_ry=direction * np.pi / 2,
                            l_hip_x=0.3 * np.sin(phi), r_hip_x=-0.3 * np.sin(phi))
        x[self.model.index["root_ty"]] -= self.model.mesh(x).vertices[:, 1].min()
        return x

    def __len__(self):
        return self.frames

    def __iter__(self):
        for k in range(self.frames):
            other = draw_model(self.model, self.pose(1, k), CAMERA, background=self.background)
            image = cv2.cvtColor(cv2.cvtColor(other, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)
            grey = render_silhouette(self.model, self.pose(1, k), CAMERA)
            image[~grey] = self.background[~grey]
            mine = render_silhouette(self.model, self.pose(0, k), CAMERA)
            image[mine] = draw_model(self.model, self.pose(0, k), CAMERA, background=self.background)[mine]
            yield Frame(k, k / self.fps, image)


def test_the_tracked_walker_is_kept_through_the_crossing(tmp_path):
    source = Crossing()
    model = BodyModel.default(rings=10, segments=16)
    init = source.pose(0, 0).copy()
    init[~model.joint_mask] = model.rest_pose()[~model.joint_mask]
    ys, xs = np.nonzero(render_silhouette(source.model, source.pose(0, 0), CAMERA))
    roi = tuple(int(v) for v in (xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1))
    track(source, tmp_path / "run.mcap", init=init, roi=roi, model=model, progress=False, images=False)
    fits = [f.fit for f in read_log(tmp_path / "run.mcap")]
    assert len(fits) == source.frames
    assert all(f["identity"]["state"] != "lost" and f["params"] for f in fits)
    tx = model.index["root_tx"]
    crossed = 0
    for k, fit in enumerate(fits):
        x = np.asarray(fit["params"])
        a, b = source.pose(0, k)[tx], source.pose(1, k)[tx]
        # on the subject, against the truth: nearer its root than the other's (where they are apart)
        assert abs(x[tx] - a) < 0.25, (k, x[tx], a, b)
        mask = render_silhouette(model, x, CAMERA)
        subject, other = (render_silhouette(source.model, source.pose(w, k), CAMERA) for w in (0, 1))
        assert (mask & subject).sum() > 0.5 * mask.sum()
        crossed += bool((subject & other).any())
    assert crossed >= 3                                           # the two silhouettes did meet

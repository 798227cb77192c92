import cv2
import numpy as np
import pytest

from silpose.engine import Camera


def test_projection_matches_opencv(rng):
    cam = Camera.look_at((0.7, 1.4, 3.5), (0.1, 0.9, 0.0), width=640, height=480, fov_y_deg=45)
    X = rng.normal(size=(200, 3)) * 0.5 + (0, 1, 0)
    P = cam.project(X)
    ref, _ = cv2.projectPoints(X, cv2.Rodrigues(cam.R)[0], cam.t, cam.K, None)
    assert P.in_front.all()
    np.testing.assert_allclose(P.xy, ref[:, 0], atol=1e-9)


def test_projection_jacobian_matches_finite_differences(rng):
    cam = Camera.look_at((0.3, 1.2, 4.0), (0, 0.9, 0), width=320, height=240)
    X = rng.normal(size=(50, 3))
    J = cam.project(X, jacobian=True).jacobian
    h = 1e-6
    num = np.stack([(cam.project(X + h * e).xy - cam.project(X - h * e).xy) / (2 * h) for e in np.eye(3)], -1)
    np.testing.assert_allclose(J, num, rtol=1e-6, atol=1e-6)


def test_look_at_conventions():
    cam = Camera.look_at((0, 1, 4), (0, 1, 0), width=640, height=480)
    P = cam.project(np.array([[0, 1, 0], [1, 1, 0], [0, 2, 0]]))
    c, right, up = P.xy
    assert c == pytest.approx(((640 - 1) / 2, (480 - 1) / 2))
    assert right[0] > c[0] and up[1] < c[1]  # x right, y down in the image
    np.testing.assert_allclose(cam.center, (0, 1, 4))


def test_points_behind_are_reported():
    cam = Camera.look_at((0, 1, 4), (0, 1, 0), width=64, height=48)
    P = cam.project(np.array([[0, 1, 0], [0, 1, 5]]), jacobian=True)
    assert P.in_front.tolist() == [True, False]
    assert np.all(P.jacobian[1] == 0)


def test_json_roundtrip_and_opencv_calibration(tmp_path):
    cam = Camera.look_at((0.2, 1.5, 3.0), (0, 1, 0), width=800, height=600, fov_y_deg=60)
    path = tmp_path / "cam.json"
    cam.save(path)
    back = Camera.load(path)
    np.testing.assert_allclose(back.R, cam.R)
    assert (back.fx, back.width) == (cam.fx, cam.width)
    rvec = cv2.Rodrigues(cam.R)[0]
    cv_cam = Camera.from_dict({"K": cam.K.tolist(), "width": 800, "height": 600,
                               "rvec": rvec.ravel().tolist(), "tvec": cam.t.tolist()})
    np.testing.assert_allclose(cv_cam.R, cam.R, atol=1e-9)


@pytest.mark.parametrize("kwargs,match", [
    (dict(fx=0.0), "focal"), (dict(fy=-1.0), "focal"), (dict(width=0), "size"),
    (dict(cx=float("nan")), "finite"), (dict(R=np.ones((3, 3))), "rotation"),
])
def test_bad_cameras_raise(kwargs, match):
    base = dict(fx=500.0, fy=500.0, cx=320.0, cy=240.0, width=640, height=480)
    with pytest.raises(ValueError, match=match):
        Camera(**{**base, **kwargs})


def test_bad_points_and_files(tmp_path):
    cam = Camera(500, 500, 320, 240, 640, 480)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        cam.project(np.zeros((4, 2)))
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        Camera.load(bad)
    bad.write_text('{"fx": 1}')
    with pytest.raises(ValueError, match="lacks the key"):
        Camera.load(bad)

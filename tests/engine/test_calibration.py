import doctest
import json
import tomllib

import cv2
import numpy as np
import pytest

from silpose.engine import Camera, calibration, load_calibration, save_calibration
from silpose.engine.calibration import CalibratedView, Undistorter, align_world
from silpose.errors import UserError

NAMES = ["front", "left", "back", "right"]  # not sorted: the file's order must be kept


@pytest.fixture
def rig():
    """Four cameras around the origin as plain OpenCV numbers: name, K, dist, rvec, tvec, (w, h)."""
    cams = []
    for i, name in enumerate(NAMES):
        a = np.pi / 2 * i + 0.3
        look = Camera.look_at((4 * np.sin(a), 1.2 + 0.1 * i, 4 * np.cos(a)), (0, 1, 0), width=640, height=480)
        K = np.array([[520.0 + 10 * i, 0, 318.5 + i], [0, 515.0 + 7 * i, 241.25 - i], [0, 0, 1]])
        dist = np.zeros(5) if i == 1 else np.array([-0.21, 0.04, 1e-3, -5e-4, 0.01]) * (1 + 0.1 * i)
        cams.append((name, K, dist, cv2.Rodrigues(look.R)[0].ravel(), look.t + (0.01 * i, 0, 0), (640, 480)))
    return cams


def toml_text(cams):
    nums = lambda a: "[" + ", ".join(repr(float(x)) for x in np.ravel(a)) + "]"
    tables = [f'[cam_{i}]\nname = "{n}"\nsize = [{s[0]}, {s[1]}]\n'
              f'matrix = [{", ".join(nums(r) for r in K)}]\ndistortions = {nums(d)}\n'
              f'rotation = {nums(r)}\ntranslation = {nums(t)}\nfisheye = false\n'
              for i, (n, K, d, r, t, s) in enumerate(cams)]
    return "\n".join(tables) + "\n[metadata]\nadjusted = false\nerror = 0.25\n"


def write_toml(path, cams):
    path.write_text(toml_text(cams))


def write_opencv(path, cams, json_format=False):
    flags = cv2.FILE_STORAGE_WRITE | (cv2.FILE_STORAGE_FORMAT_JSON if json_format else 0)
    fs = cv2.FileStorage(str(path), flags)
    fs.write("calibration_time", "today")
    for i, (name, K, dist, rvec, tvec, size) in enumerate(cams):
        fs.startWriteStruct(name, cv2.FileNode_MAP)
        fs.write("K" if json_format else "camera_matrix", K)
        fs.write("dist" if json_format else "distortion_coefficients", dist.reshape(1, -1))
        if i % 2:
            fs.write("R", cv2.Rodrigues(rvec)[0])
        else:
            fs.write("rvec", rvec)
        fs.write("tvec" if i % 2 else "T", tvec.reshape(3, 1))
        if json_format:
            fs.write("size", np.array(size, np.float64))
        else:
            fs.write("image_width", size[0])
            fs.write("image_height", size[1])
        fs.endWriteStruct()
    fs.release()


def project_json(cams):
    return [dict(Camera.from_opencv(K, s[0], s[1], r, t).to_dict(), name=n) for n, K, d, r, t, s in cams]


WRITERS = {
    "calib.toml": write_toml,
    "calib.yml": write_opencv,
    "calib.json": lambda p, c: write_opencv(p, c, json_format=True),
    "cameras.json": lambda p, c: p.write_text(json.dumps(project_json(c))),
    "named.json": lambda p, c: p.write_text(json.dumps({d.pop("name"): d for d in project_json(c)})),
}


@pytest.mark.parametrize("filename", list(WRITERS))
def test_every_format_loads_the_same_cameras(tmp_path, rig, rng, filename):
    WRITERS[filename](tmp_path / filename, rig)
    views = load_calibration(tmp_path / filename)
    assert [v.name for v in views] == NAMES
    X = rng.normal(size=(100, 3)) * 0.5 + (0, 1, 0)
    for view, (name, K, dist, rvec, tvec, size) in zip(views, rig):
        ref, _ = cv2.projectPoints(X, rvec, tvec, K, None)
        np.testing.assert_allclose(view.camera.project(X).xy, ref[:, 0], atol=1e-6, rtol=0)
        assert (view.camera.width, view.camera.height) == size
        if filename.startswith("calib"):  # the project's camera JSON has no distortion
            np.testing.assert_allclose(view.distortion, dist, rtol=0, atol=0)
        else:
            assert not np.any(view.distortion)


def test_saved_toml_reads_back_and_in_other_readers(tmp_path, rig, rng):
    write_toml(tmp_path / "in.toml", rig)
    views = load_calibration(tmp_path / "in.toml")
    save_calibration(tmp_path / "out.toml", views)
    again = load_calibration(tmp_path / "out.toml")
    tables = tomllib.loads((tmp_path / "out.toml").read_text())
    assert list(tables) == NAMES + ["metadata"]
    X = rng.normal(size=(50, 3)) + (0, 1, 0)
    for before, view, table, name in zip(views, again, tables.values(), NAMES):
        ref, _ = cv2.projectPoints(X, np.array(table["rotation"]), np.array(table["translation"]),
                                   np.array(table["matrix"]), None)
        np.testing.assert_allclose(before.camera.project(X).xy, ref[:, 0], atol=1e-6, rtol=0)
        np.testing.assert_allclose(view.camera.project(X).xy, ref[:, 0], atol=1e-6, rtol=0)
        assert view.name == table["name"] == name and table["size"] == [640, 480]
    for a, b in zip(views, again):
        np.testing.assert_allclose(a.distortion, b.distortion, rtol=0, atol=0)


def test_bare_cameras_save_with_index_names(tmp_path):
    cam = Camera.look_at((0, 1, 3), (0, 1, 0), width=64, height=48)
    save_calibration(tmp_path / "c.toml", [cam, cam])
    assert [v.name for v in load_calibration(tmp_path / "c.toml")] == ["cam_0", "cam_1"]


@pytest.mark.parametrize("up", ["z", "-z", "x", "-y", "y", (1.0, 2.0, 3.0)])
def test_align_world_puts_up_on_y_and_keeps_the_rig(tmp_path, rig, up):
    write_toml(tmp_path / "c.toml", rig)
    views = load_calibration(tmp_path / "c.toml")
    floor, unit = 250.0, 0.001
    u = {"z": (0, 0, 1), "-z": (0, 0, -1), "x": (1, 0, 0), "-y": (0, -1, 0), "y": (0, 1, 0)}.get(up, up)
    u = np.asarray(u, float) / np.linalg.norm(u)
    moved = align_world(views, up, floor=floor, unit=unit)
    for a, b in zip(views, moved):
        assert b.camera.center[1] == pytest.approx(unit * (u @ a.camera.center - floor), abs=1e-12)
    for i, (a, b) in enumerate(zip(views, moved)):  # each camera sees the others where it did, scaled
        for c, d in zip(views, moved):
            np.testing.assert_allclose(b.camera.R @ d.camera.R.T, a.camera.R @ c.camera.R.T, atol=1e-12)
            np.testing.assert_allclose(b.camera.R @ (d.camera.center - b.camera.center),
                                       unit * a.camera.R @ (c.camera.center - a.camera.center), atol=1e-12)


@pytest.mark.parametrize("up, center", [("z", (1, 1.5, 3)), ("-y", (1, 3, -1.5))])
def test_align_world_keeps_x_for_up_z_and_minus_y(up, center):
    cam = Camera.look_at((1, -3, 1.5), (0, 0, 1), width=64, height=48, up=(0, 0, 1))
    [view] = align_world([CalibratedView("a", cam)], up)
    np.testing.assert_allclose(view.camera.center, center, atol=1e-12)


def pixel_grid(w, h):
    return np.dstack(np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32)))


@pytest.mark.parametrize("fisheye", [False, True])
def test_undistorted_pixels_come_from_where_opencv_says(fisheye):
    w, h = 160, 120
    cam = Camera(130.0, 128.0, 80.5, 59.0, w, h)
    dist = np.array([0.05, -0.01, 0.002, -5e-4]) if fisheye else np.array([-0.25, 0.08, 1e-3, -1e-3, 0.01])
    undistort = Undistorter(CalibratedView("a", cam, dist, fisheye))
    source = np.dstack(undistort.maps)  # the distorted pixel each undistorted pixel is read from
    stop = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    points = source.reshape(-1, 1, 2).astype(np.float64)
    if fisheye:
        ref = cv2.fisheye.undistortPoints(points, cam.K, dist, P=cam.K, criteria=stop)
    else:
        ref = cv2.undistortPoints(points, cam.K, dist, None, cam.K, criteria=stop)
    np.testing.assert_allclose(ref.reshape(h, w, 2), pixel_grid(w, h), atol=1e-4, rtol=0)
    # a frame holding its own pixel coordinates, undistorted, says where each pixel came from
    read = undistort(pixel_grid(w, h))
    inside = np.all((source >= 0) & (source <= (w - 1, h - 1)), axis=-1)
    assert inside.mean() > 0.9
    np.testing.assert_allclose(read[inside], source[inside], atol=1 / 32, rtol=0)  # cv2.remap's 1/32 px steps


def test_no_distortion_is_the_identity_and_sizes_must_match():
    frame = np.zeros((48, 64, 3), np.uint8)
    undistort = Undistorter(CalibratedView("a", Camera(60, 60, 32, 24, 64, 48), np.zeros(5)))
    assert undistort(frame) is frame
    with pytest.raises(UserError, match="frame is 32x48 but its calibration is 64x48"):
        undistort(frame[:, :32])


GOOD = '[cam_0]\nname = "a"\nsize = [64, 48]\nmatrix = [[50.0, 0, 32], [0, 50.0, 24], [0, 0, 1]]\n' \
       'distortions = [0.0, 0.0, 0.0, 0.0, 0.0]\nrotation = [0.0, 0.0, 0.0]\ntranslation = [0.0, 0.0, 3.0]\n'


def yaml_with(**fields):
    def write(path):
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
        rotation = {} if "R" in fields else {"rvec": np.zeros(3)}
        for key, value in dict(K=np.eye(3) * 50 + np.diag([0, 0, -49]), image_width=64, image_height=48,
                               tvec=np.array([0, 0, 3.0]), **rotation, **fields).items():
            fs.write(key, value)
        fs.release()
    return write


BAD = {
    "missing matrix": ("c.toml", GOOD + "\n".join(line for line in GOOD.replace("cam_0", "cam_2").splitlines()
                                                   if not line.startswith(("matrix", "name"))),
                       "camera 'cam_2' lacks 'matrix' (or 'K', 'camera_matrix')"),
    "ragged matrix": ("c.toml", GOOD.replace("[0, 50.0, 24]", "[0, 50.0]"), "'matrix' must be numbers"),
    "text in matrix": ("c.toml", GOOD.replace("50.0, 0, 32", '"fifty", 0, 32'), "'matrix' must be numbers"),
    "skewed matrix": ("c.toml", GOOD.replace("50.0, 0, 32", "50.0, 0.5, 32"), "'matrix' must be [[fx, 0,"),
    "rvec of 2": ("c.toml", GOOD.replace("rotation = [0.0, 0.0, 0.0]", "rotation = [0.1, 0.2]"),
                  "'rotation' must be 3 numbers"),
    "R not a rotation": ("c.yml", yaml_with(R=2 * np.eye(3)), "'R' must be 3 numbers (Rodrigues) or a 3x3"),
    "R a reflection": ("c.yml", yaml_with(R=np.diag([1.0, 1.0, -1.0])), "'R' must be"),
    "3 distortions": ("c.toml", GOOD.replace("0.0, 0.0, 0.0, 0.0, 0.0", "0.1, 0, 0"), "'distortions' must have"),
    "zero size": ("c.toml", GOOD.replace("[64, 48]", "[0, 48]"), "image size must be 2 whole numbers"),
    "short translation": ("c.toml", GOOD.replace("[0.0, 0.0, 3.0]", "[0.0, 3.0]"), "'translation' must be 3"),
    "no cameras": ("c.toml", "[metadata]\nerror = 0.1\n", "no cameras found"),
    "repeated names": ("c.toml", GOOD + GOOD.replace("cam_0", "cam_1"), "camera names repeat"),
    "bad TOML": ("c.toml", GOOD.replace("size =", "size"), "not valid TOML"),
    "bad YAML": ("c.yml", "%YAML:1.0\n---\nK: [1, 2\n  : : :\n", "not a valid OpenCV FileStorage YML"),
    "bad JSON": ("c.json", '[{"fx": 1', "not valid JSON"),
    "JSON list of numbers": ("c.json", "[1, 2]", "camera 'cam_0' must be a table"),
    "JSON camera lacks fy": ("c.json", json.dumps([{"fx": 50, "cx": 1, "cy": 1, "width": 4, "height": 4,
                                                    "R": np.eye(3).tolist(), "t": [0, 0, 1]}]), "lacks 'fy'"),
    "unknown format": ("c.txt", GOOD, "unknown calibration format '.txt'"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_files_give_one_line_naming_file_and_field(tmp_path, case):
    filename, content, fragment = BAD[case]
    path = tmp_path / filename
    content(path) if callable(content) else path.write_text(content)
    with pytest.raises(UserError) as err:
        load_calibration(path)
    message = str(err.value)
    assert "\n" not in message and message.startswith(str(path)) and fragment in message, message


def test_missing_file_and_bad_up_give_one_line(tmp_path):
    with pytest.raises(UserError, match=r"nope\.toml: cannot read \(No such file"):
        load_calibration(tmp_path / "nope.toml")
    with pytest.raises(UserError, match=r"up must be x, y, z, -x, -y, -z or 3 numbers, got 'w'"):
        align_world([], "w")
    with pytest.raises(UserError, match="views must have distinct names"):
        save_calibration(tmp_path / "c.toml", [CalibratedView("a", Camera(1, 1, 0, 0, 2, 2))] * 2)
    assert not (tmp_path / "c.toml").exists()


def test_docstring_examples_run():
    assert doctest.testmod(calibration).failed == 0


def test_views_match_names_or_else_file_order():
    views = [CalibratedView(n, Camera(50, 50, 32, 24, 64, 48)) for n in ("cam1", "cam10", "top")]
    pick = lambda names: [v.name for v in calibration.match_views(views, names)]
    assert pick(["top", "cam1"]) == ["top", "cam1"]
    assert pick(["walk_cam10.mp4", "walk_cam1.mp4", "walk_top.mp4"]) == ["cam10", "cam1", "top"]
    assert pick(["a", "b", "c"]) == ["cam1", "cam10", "top"]
    with pytest.raises(UserError, match=r"no camera in the calibration matches \['side'\]"):
        pick(["top", "side"])
    with pytest.raises(UserError, match="one camera each"):
        pick(["top", "top_again"])
    with pytest.raises(UserError, match=r"matches \['a', 'b'\]"):
        pick(["a", "b"])


def test_pose2sim_and_anipose_spellings_load(tmp_path):
    """Float sizes and 4 coefficients (Pose2Sim), trailing commas and a table key unlike the name (anipose)."""
    (tmp_path / "c.toml").write_text(
        '[cam_01]\nname = "M11139"\nsize = [ 1920.0, 1080.0]\n'
        'matrix = [ [ 1237.03, 0.0, 951.80], [ 0.0, 1239.26, 528.53], [ 0.0, 0.0, 1.0]]\n'
        'distortions = [ -0.1306, 0.1340, 0.00019, -0.00102]\nrotation = [ 0.9619, 1.5294, 0.5242]\n'
        'translation = [ -0.6271, -0.4860, 1.6648]\nfisheye = false\n\n'
        '[cam_1]\nname = "B"\nsize = [ 1280, 720,]\nmatrix = [ [ 900.0, 0.0, 640.0,], [ 0.0, 900.0, 360.0,],'
        ' [ 0.0, 0.0, 1.0,],]\ndistortions = [ -0.2, 0.05, 0.0, 0.0, 0.0,]\nrotation = [ 0.1, 0.2, 0.3,]\n'
        'translation = [ 0.5, 0.1, 3.0,]\n\n[metadata]\nadjusted = false\nerror = 0.41\n')
    a, b = load_calibration(tmp_path / "c.toml")
    assert (a.name, a.camera.shape, a.distortion.size) == ("M11139", (1080, 1920), 4)
    assert (b.name, b.camera.shape, b.distortion.size) == ("B", (720, 1280), 5)
    np.testing.assert_allclose(a.camera.t, (-0.6271, -0.4860, 1.6648), rtol=0, atol=0)

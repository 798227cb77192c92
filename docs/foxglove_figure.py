"""Regenerate ``docs/foxglove.png``: ``python docs/foxglove_figure.py`` (about a minute).

What the layout ``docs/foxglove-layout.json`` shows for a demo run, drawn from the run log's own
messages: the Image panel (``/camera/image`` with ``/camera/annotations`` decoded and drawn as
Foxglove draws them), the 3D panel (``/model/scene`` ellipsoids in the z-up ``floor`` frame and the
camera's frustum from ``/camera/calibration`` and its transform) and the Plot panels of
``/fit.iou`` and ``/fit.energy``. It is a composed picture, not a screenshot of Foxglove.
"""

from pathlib import Path

import cv2
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from silpose.tracking.log import LogReader  # noqa: E402
from silpose.tracking.run import track  # noqa: E402

HERE = Path(__file__).parent
FRAMES, SHOWN = 25, 20
DARK, PANEL, TEXT = "#15151a", "#202027", "#d8d8e0"


def quat_matrix(q) -> np.ndarray:
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def messages(run: Path) -> dict:
    reader = LogReader(run)
    out: dict = {}
    for msg in reader.messages():
        out.setdefault(msg.topic, {})[msg.sequence] = reader.decode(msg)
    return out


def draw_annotations(image: np.ndarray, ann) -> np.ndarray:
    """Foxglove's drawing of an ImageAnnotations message (its points are half a pixel off
    OpenCV's pixel centres), with OpenCV, at 4x for smooth lines."""
    k = 4
    big = cv2.resize(image, None, fx=k, fy=k, interpolation=cv2.INTER_LINEAR)
    bgr = lambda c: tuple(int(255 * v) for v in (c.b, c.g, c.r))  # noqa: E731
    for p in ann.points:
        pts = np.round((np.array([(q.x, q.y) for q in p.points]) - 0.5) * k + k / 2).astype(np.int32)
        width = max(1, int(round(p.thickness * k / 2)))
        if p.type == 2:
            cv2.polylines(big, [pts], True, bgr(p.outline_color), width, cv2.LINE_AA)
        elif p.type == 4:
            for a, b in pts.reshape(-1, 2, 2):
                cv2.line(big, tuple(a), tuple(b), bgr(p.outline_color), width, cv2.LINE_AA)
        elif p.type == 1:
            for c in pts:
                cv2.circle(big, tuple(c), int(p.thickness * k / 2), bgr(p.fill_color), -1, cv2.LINE_AA)
    for t in ann.texts:
        org = (int(t.position.x * k), int(t.position.y * k))
        scale = t.font_size * k / 30
        (w, h), _ = cv2.getTextSize(t.text, cv2.FONT_HERSHEY_SIMPLEX, scale, 2 * k // 2)
        cv2.rectangle(big, (org[0] - 6, org[1] - h - 10), (org[0] + w + 6, org[1] + 10), (20, 20, 20), -1)
        cv2.putText(big, t.text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, bgr(t.text_color), 2 * k // 2,
                    cv2.LINE_AA)
    return cv2.resize(big, (image.shape[1] * 2, image.shape[0] * 2), interpolation=cv2.INTER_AREA)


def ellipsoid_surface(pose: np.ndarray, size) -> tuple:
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 18), np.linspace(0, np.pi, 10))
    pts = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)], -1) * np.array(size) / 2
    pts = pts @ pose[:3, :3].T + pose[:3, 3]
    return pts[..., 0], pts[..., 1], pts[..., 2]


def to_floor(tf) -> dict:
    """World-frame pose of every frame in /model/transforms, then into ``floor`` (z up)."""
    poses = {}
    for t in tf.transforms:
        m = np.eye(4)
        m[:3, :3] = quat_matrix(t.rotation)
        m[:3, 3] = (t.translation.x, t.translation.y, t.translation.z)
        poses[(t.parent_frame_id, t.child_frame_id)] = m
    return poses


def main() -> None:
    run = HERE / "foxglove_demo.mcap"
    print(track(None, run, frames=FRAMES, progress=False))
    msgs = messages(run)
    fits = [msgs["/fit"][i] for i in sorted(msgs["/fit"])]
    image = cv2.imdecode(np.frombuffer(msgs["/camera/image"][SHOWN].data, np.uint8), cv2.IMREAD_COLOR)
    shown = draw_annotations(image, msgs["/camera/annotations"][SHOWN])

    plt.rcParams.update({"text.color": TEXT, "axes.labelcolor": TEXT, "xtick.color": TEXT,
                         "ytick.color": TEXT, "axes.edgecolor": "#555560", "font.size": 9})
    fig = plt.figure(figsize=(14, 7.2), facecolor=DARK)
    grid = fig.add_gridspec(2, 4, height_ratios=[1.7, 1], hspace=0.28, wspace=0.25,
                            left=0.03, right=0.98, top=0.93, bottom=0.07)
    ax_img = fig.add_subplot(grid[:, :2])
    ax_img.imshow(cv2.cvtColor(shown, cv2.COLOR_BGR2RGB))
    ax_img.set_title("Image  /camera/image + /camera/annotations", loc="left", color=TEXT)
    ax_img.axis("off")

    ax3 = fig.add_subplot(grid[0, 2:], projection="3d", facecolor=PANEL)
    tf = to_floor(msgs["/model/transforms"][SHOWN])
    floor = tf[("floor", "world")]
    for sphere in msgs["/model/scene"][SHOWN].entities[0].spheres:
        pose = np.eye(4)
        pose[:3, :3] = quat_matrix(sphere.pose.orientation)
        pose[:3, 3] = (sphere.pose.position.x, sphere.pose.position.y, sphere.pose.position.z)
        X, Y, Z = ellipsoid_surface(floor @ pose, (sphere.size.x, sphere.size.y, sphere.size.z))
        ax3.plot_surface(X, Y, Z, color=(sphere.color.r, sphere.color.g, sphere.color.b), shade=True,
                         linewidth=0, alpha=0.95)
    cal = msgs["/camera/calibration"][SHOWN]
    cam = floor @ tf[("world", "camera")]
    K, depth = np.reshape(cal.K, (3, 3)), 1.2
    corners = np.array([[0, 0], [cal.width, 0], [cal.width, cal.height], [0, cal.height]], float)
    rays = np.c_[(corners - K[:2, 2]) / np.diag(K)[:2], np.ones(4)] * depth
    pts = rays @ cam[:3, :3].T + cam[:3, 3]
    for p in pts:
        ax3.plot(*zip(cam[:3, 3], p), color="#ffcc00", lw=1)
    ax3.plot(*np.vstack([pts, pts[:1]]).T, color="#ffcc00", lw=1)
    for g in np.arange(-3, 3.5, 0.5):
        ax3.plot([g, g], [-6, 2], [0, 0], color="#248eff", lw=0.5, alpha=0.5)
    for g in np.arange(-6, 2.5, 0.5):
        ax3.plot([-3, 3], [g, g], [0, 0], color="#248eff", lw=0.5, alpha=0.5)
    ax3.set(xlim=(-3, 3), ylim=(-6, 2), zlim=(0, 2.4))
    ax3.set_box_aspect((6, 8, 2.4), zoom=1.5)
    ax3.view_init(elev=16, azim=-28)
    ax3.set_axis_off()
    ax3.set_title("3D  /model/scene + /camera/calibration (frame floor, z up)", loc="left", color=TEXT)

    t = [f["time_s"] for f in fits]
    for col, key, label in ((2, "iou", "/fit.iou"), (3, "energy", "/fit.energy")):
        ax = fig.add_subplot(grid[1, col], facecolor=PANEL)
        ax.plot(t, [f[key] for f in fits], ".-", color="#4ec9b0" if key == "iou" else "#c586c0", lw=1.5)
        ax.axvline(fits[SHOWN]["time_s"], color="#ffcc00", lw=1)
        ax.set_title(f"Plot  {label}", loc="left", color=TEXT)
        ax.set_xlabel("time (s)")
        ax.grid(alpha=0.2)
    fig.suptitle("silpose run log in Foxglove with docs/foxglove-layout.json (composed from the log's "
                 f"messages, frame {SHOWN} of a {FRAMES}-frame demo run)", color=TEXT, x=0.03, ha="left")
    fig.savefig(HERE / "foxglove.png", dpi=100, facecolor=DARK)
    run.unlink()


if __name__ == "__main__":
    main()

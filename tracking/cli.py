"""The ``silpose`` command line: a thin layer over the engine and the tracker.

User errors (bad files, bad values, bad flags, a full disk) print one line
``silpose: error: ...`` and exit with status 2; Ctrl-C exits with 130 and
SIGTERM, handled as Ctrl-C (the run log closed, its path said), with 143.
Warnings print as one line ``silpose: warning: ...``. Tracebacks are for bugs
only. No command writes over one of its inputs, nor over an existing file
unless given ``--overwrite`` (:mod:`silpose.tracking.outputs`).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import signal
import sys
import threading
import warnings

from silpose.errors import UserError
from silpose.tracking.outputs import check_outputs


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Ctrl-C would be, so that it unwinds (and closes logs) alike."""


class _Parser(argparse.ArgumentParser):
    """argparse with the one-line errors of the rest of the command line."""

    def error(self, message: str):
        self.exit(2, f"silpose: error: {message} (see {self.prog} --help)\n")


def _whole(text: str) -> int:
    """A whole number for a count flag: ``1e20`` or ``10**20`` is refused in one line."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if abs(value) > 2**31:
        raise argparse.ArgumentTypeError(f"{text} is too large")
    return value


def _image_output(path: str) -> str:
    import cv2

    if not cv2.haveImageWriter(path):
        raise UserError(f"output {path!r}: unsupported image extension {os.path.splitext(path)[1]!r} "
                        f"(use .png or .jpg)", param="output")
    return path


# ----------------------------------------------------------------------------- render
def _add_camera_flags(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("camera (a JSON file, or a look-at camera from flags)")
    g.add_argument("--camera", metavar="CAM.json", help="camera JSON (see Camera.save)")
    g.add_argument("--width", type=int, default=640)
    g.add_argument("--height", type=int, default=480)
    g.add_argument("--fov", type=float, default=50.0, help="vertical field of view, degrees")
    g.add_argument("--eye", default="0,1.0,4.0", help="camera position x,y,z in metres")
    g.add_argument("--target", default="0,0.9,0", help="point looked at x,y,z in metres")


def camera_from_args(args):
    from silpose.engine import Camera

    if args.camera:
        return Camera.load(args.camera)
    eye = _floats(args.eye, 3, "--eye")
    target = _floats(args.target, 3, "--target")
    return Camera.look_at(eye, target, width=args.width, height=args.height, fov_y_deg=args.fov)


def _floats(text: str, n: int, flag: str) -> tuple:
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        vals = ()
    if len(vals) != n:
        raise UserError(f"{flag} expects {n} comma-separated numbers, got {text!r}")
    return vals


def _check_in_view(model, params, camera) -> None:
    """Refuse a pose with a mesh node in the camera's own plane (depth 0, as at its centre):
    such a node has no image point, the camera being inside the body."""
    import numpy as np

    xy = camera.project(model.mesh(model.check(params)).vertices).xy
    bad = int((~np.isfinite(xy).all(axis=1)).sum())
    if bad:
        raise UserError(f"the pose puts {bad} mesh node(s) in the camera's plane (at its centre): the camera "
                        f"is inside the body; move the camera or the pose")


def cmd_render(args) -> int:
    import cv2

    from silpose.engine import BodyModel, draw_model

    check_outputs([_image_output(args.output)], [args.pose, args.camera], overwrite=args.overwrite)
    model = BodyModel.default()
    params = model.load_pose(args.pose) if args.pose else model.rest_pose()
    camera = camera_from_args(args)
    _check_in_view(model, params, camera)
    image = draw_model(model, params, camera)
    if not cv2.imwrite(args.output, image):
        raise UserError(f"cannot write image {args.output!r}")
    print(f"wrote {args.output} ({camera.width}x{camera.height})")
    return 0


# ----------------------------------------------------------------------------- bench
def cmd_bench(args) -> int:
    from silpose.kernels import runtime
    from silpose.tracking import bench

    if args.arch:
        runtime.init(arch=args.arch)
    bench.run(args.suite or None, quick=args.quick, json_path=args.json)
    return 0


# ----------------------------------------------------------------------------- smooth
def cmd_smooth(args) -> int:
    import cv2

    from silpose.engine.metrics import iou
    from silpose.engine.smoothing import skeleton_smoothing, smoothing_panel

    check_outputs([_image_output(args.output)], [args.image], overwrite=args.overwrite)
    image = cv2.imread(args.image, cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise UserError(f"cannot read image {args.image!r}")
    mask = image > 127
    result = skeleton_smoothing(mask, args.threshold)
    overlap = iou(mask, result.smoothed)
    if not cv2.imwrite(args.output, smoothing_panel(result, mask)):
        raise UserError(f"cannot write image {args.output!r}")
    print(f"threshold {result.threshold:.2f} px; IoU raw->smoothed {overlap:.4f}; wrote {args.output}")
    return 0


# ----------------------------------------------------------------------------- track
def cmd_track(args) -> int:
    from silpose.tracking.run import resolve_cameras, track
    from silpose.tracking.sources import MaskSource, open_source
    from silpose.tracking.views import open_views

    # before any source is opened; track() checks again against what the sources read
    check_outputs([args.output], [*args.sources, args.calibration, args.camera, args.init,
                                     *(args.background or [])],
                  overwrite=args.overwrite)
    if len(args.sources) > 1 or args.calibration:
        if not args.calibration:
            raise UserError(f"{len(args.sources)} videos need --calibration (their cameras)")
        if args.camera:
            raise UserError("--camera is for one video; several take --calibration")
        offsets = [int(v) for v in _floats(args.offsets, len(args.sources), "--offsets")] if args.offsets else None
        source = open_views(args.sources, args.calibration, start=args.start, frames=args.frames,
                            offsets=offsets, up=args.up, floor=args.floor, unit=args.unit)
        camera = source.cameras
    else:
        source = open_source(args.sources[0] if args.sources else None, start=args.start,
                             frames=args.frames, views=args.views)
        if args.masks:
            source = MaskSource(source, args.masks)
        look_at = (args.fov, args.eye, args.target) != (55.0, "0,1.2,5", "0,1.2,0")
        camera = None  # none given: the source's own, else self-calibrated from the walker
        if args.camera or look_at:
            camera = resolve_cameras(source, [args.camera] if args.camera else None, fov_y_deg=args.fov,
                                     eye=_floats(args.eye, 3, "--eye"),
                                     target=_floats(args.target, 3, "--target"))
    roi = tuple(int(v) for v in _floats(args.roi, 4, "--roi")) if args.roi else None
    if args.image_every < 1:
        raise UserError(f"--image-every must be >= 1, got {args.image_every}")
    summary = track(source, args.output, start=args.start, frames=args.frames,  # logged with the run
                    init=args.init, camera=camera, roi=roi,
                    background=args.background, images=not args.no_images,
                    image_every=args.image_every, overwrite=args.overwrite, save_camera=args.save_camera)
    print(summary)
    return 0


# ----------------------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
    from silpose import __version__

    parser = _Parser(
        prog="silpose", description="3D human pose from silhouettes (Sminchisescu & Telea 2002).")
    parser.add_argument("--version", action="version", version=f"silpose {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("render", help="draw the body model at a pose to a PNG")
    p.add_argument("--pose", metavar="POSE.json", help="pose JSON {name: value}; default rest pose")
    p.add_argument("-o", "--output", default="render.png", help="output PNG")
    p.add_argument("--overwrite", action="store_true", help="replace the output if it exists")
    _add_camera_flags(p)
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("bench", help="benchmarks, each beside its peer, measured in the same run")
    p.add_argument("--quick", action="store_true", help="small sizes and few repeats (< 1 min)")
    p.add_argument("--suite", action="append", metavar="NAME", help="run only this suite (repeatable)")
    p.add_argument("--json", metavar="FILE", help="write the results as JSON")
    p.add_argument("--arch", help="Taichi arch (cpu, cuda, vulkan); default SILPOSE_ARCH or cpu")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("smooth", help="skeleton-based smoothing of a silhouette image (fig. 6 panel)")
    p.add_argument("image", metavar="IMAGE", help="silhouette image; pixels > 127 are foreground")
    p.add_argument("--threshold", type=float, metavar="T",
                   help="pruning threshold, px of boundary length; default: automatic")
    p.add_argument("-o", "--output", default="smooth.png", help="output panel PNG")
    p.add_argument("--overwrite", action="store_true", help="replace the output if it exists")
    p.set_defaults(func=cmd_smooth)

    p = sub.add_parser("track", help="track a person through videos, folders of images, mocap or the demo")
    p.add_argument("sources", nargs="*", metavar="SOURCE", help="video file or folder of images (several, "
                   "one per view, with --calibration), or mocap:CLIP; none: the built-in demo")
    p.add_argument("-o", "--output", required=True, metavar="RUN.mcap", help="run log to write")
    p.add_argument("--overwrite", action="store_true", help="replace the run log if it exists")
    p.add_argument("--frames", type=_whole, metavar="N", help="track at most N frames")
    p.add_argument("--start", type=_whole, default=0, metavar="K", help="first frame index")
    p.add_argument("--init", metavar="POSE.json", help="pose of the first frame; default automatic")
    p.add_argument("--roi", metavar="x,y,w,h", help="box around the subject in the first frame")
    p.add_argument("--background", action="append", metavar="IMG", help="image of the empty scene; with "
                   "several videos once per video, in their order; default the demo's, else the temporal "
                   "median of frames sampled over the source")
    p.add_argument("--masks", metavar="DIR", help="folder of the subject's masks, one image per frame "
                   "(same names as the frames, else in order); background subtraction is skipped")
    p.add_argument("--save-camera", metavar="CAM.json", help="write the run's camera (self-calibrated "
                   "from the walker when none is given) to this file")
    p.add_argument("--no-images", action="store_true", help="leave the image channels out of the log")
    p.add_argument("--image-every", type=_whole, default=1, metavar="K", help="log images every K-th frame")
    g = p.add_argument_group("camera (a JSON file; else the source's own; else self-calibrated from the "
                             "walker, or the look-at camera these flags set: by default 1.2 m high, 5 m "
                             "from the subject, level)")
    g.add_argument("--camera", metavar="CAM.json", help="camera JSON (see Camera.save)")
    g.add_argument("--fov", type=float, default=55.0, help="vertical field of view, degrees")
    g.add_argument("--eye", default="0,1.2,5", help="camera position x,y,z in metres (floor: y = 0)")
    g.add_argument("--target", default="0,1.2,0", help="point looked at x,y,z in metres")
    g = p.add_argument_group("several views")
    g.add_argument("--calibration", metavar="CALIB", help="cameras of the videos: anipose/Pose2Sim TOML, "
                   "OpenCV YAML/JSON or a list of camera JSONs; matched by name, else by order")
    g.add_argument("--offsets", metavar="k1,k2,...", help="per video, its frame index of the first "
                   "video's frame 0 (default all 0)")
    g.add_argument("--up", default="y", help="the calibration world's up axis: x, y, z, -z, ... (default y)")
    g.add_argument("--floor", type=float, default=0.0, help="the floor's height along --up, file units")
    g.add_argument("--unit", type=float, default=1.0, help="metres per calibration unit (0.001: mm)")
    g.add_argument("--views", type=int, default=1, metavar="N",
                   help="views rendered by the demo or a mocap source (1 or more, default 1)")
    p.set_defaults(func=cmd_track)

    from silpose.tracking import batch, logcli

    logcli.register(sub)
    batch.register(sub)
    return parser


#: What a command loads first, with the signals held: a Ctrl-C inside a C extension's
#: initialisation (Taichi's) would be an ImportError, or lost. Default: the engine.
_PRELOAD = {"log": ("cv2", "zstandard", "mcap.records")}
#: The commands that initialise Taichi as they start, with the default arch (not bench: --arch).
_TAICHI = ("track", "render", "smooth")


def _load_kernels() -> None:
    """Import every kernel module and initialise Taichi: Taichi's kernel decorator swallows a
    Ctrl-C that comes while it runs (a bare ``except`` in its source inspection)."""
    import pkgutil

    from silpose import kernels

    for info in pkgutil.iter_modules(kernels.__path__):
        importlib.import_module(f"{kernels.__name__}.{info.name}")
    kernels.runtime.ensure()


@contextlib.contextmanager
def _signals_held():
    """Note SIGINT and SIGTERM in the block instead of raising there; raise on leaving it.

    (Blocking them would not do: a signal sent to the process goes to a thread that does
    not block it, BLAS's for one.)
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[int] = []
    before = {s: signal.signal(s, lambda signum, frame: got.append(signum))
              for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, handler in before.items():
            signal.signal(s, handler)
    if got:
        raise Terminated if got[0] == signal.SIGTERM else KeyboardInterrupt


def _terminate(signum, frame) -> None:
    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # once: the log is being closed
    raise Terminated


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    print(f"silpose: warning: {str(message).splitlines()[0]}", file=sys.stderr)


def _one_line(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.strerror:  # "No space left on device: 'out.csv'"
        return exc.strerror + (f": {exc.filename!r}" if exc.filename else "")
    msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    param = getattr(exc, "param", None)
    if param and msg.startswith(param):  # the library names its parameter, the user typed a flag
        msg = "--" + param.replace("_", "-") + msg[len(param):]
    return msg.replace("pass overwrite", "pass --overwrite")


def main(argv: list[str] | None = None) -> int:
    previous = False
    try:  # from the first line, so that Ctrl-C as the command starts is one line too
        if threading.current_thread() is threading.main_thread():  # where signals can be handled
            previous = signal.signal(signal.SIGTERM, _terminate)
        warnings.showwarning = _show_warning
        warnings.simplefilter("default", UserWarning)  # each warning once
        with _signals_held():
            args = build_parser().parse_args(argv)
            for name in _PRELOAD.get(args.command, ("silpose.engine",)):
                importlib.import_module(name)
            if args.command in _TAICHI:
                _load_kernels()
        return int(args.func(args) or 0)
    except KeyboardInterrupt as exc:
        terminated = isinstance(exc, Terminated)
        print(f"silpose: {'terminated' if terminated else 'interrupted'}", file=sys.stderr)
        return 143 if terminated else 130
    except BrokenPipeError:  # e.g. `silpose log frames RUN.mcap | head`
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (UserError, ValueError, OSError) as exc:
        print(f"silpose: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    finally:
        if previous is not False:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())

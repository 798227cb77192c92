"""A run log exported for other tools: tables (CSV, JSON) and motion (BVH, TRC).

Every format's columns and fields are described in ``docs/OUTPUTS.md``. The
tables hold one row per logged frame as fitted; the motion files hold the body
of the log's ``/config`` (the default body, with the logged shape and
proportions) moved by the logged parameters, in the world of the run (metres
scaled to ``units``, y up, the floor at y = 0, the body facing +z at rest):

* **BVH** (Blender, MotionBuilder, Unity): the model's kinematic tree as the
  hierarchy, one joint per body part named after its joint, offsets from the
  first fitted frame's proportions, the root's ``X/Y/Zposition`` and then, for
  every joint, three rotation channels in the model's own order for that joint
  (the root ``Yrotation Xrotation Zrotation``: heading first), the angles
  being the model's (degrees, sign folded in) and zero for an axis the joint
  does not turn about; the end points (head top, fingertips, toes) as
  ``End Site``. Composing the channels in the order written (BVH's convention)
  gives back :meth:`~silpose.engine.BodyModel.joint_positions` exactly.
* **TRC** (OpenSim, Pose2Sim): the joint centres
  (:attr:`~silpose.engine.BodyModel.joint_names`) as markers.

Both have one frame per logged frame at the source's frame rate. A frame
without a good fit (status ``failed``, or no person) takes parameters linearly
interpolated in time between the nearest good frames (held before the first and
after the last); :attr:`Export.interpolated` lists them.
"""

from __future__ import annotations

import csv
import io
import json
import os
from dataclasses import dataclass

import numpy as np

from silpose.engine import BodyModel
from silpose.engine.anatomy import ROOT_DOFS
from silpose.engine.render import skeleton_segments
from silpose.errors import UserError

from .reader import LogReader, read_log
from .schema import FAILURE_STATUSES

__all__ = ["DEFAULT_UNITS", "FORMATS", "UNITS", "Export", "Motion", "bvh_text", "export", "export_rows",
           "read_motion", "table_text", "trc_text", "with_bodies"]

#: The formats, each with what it holds (the CLI's help).
FORMATS = {"csv": "one row per frame: metrics, energy terms, timings, parameters, truth",
           "json": "the same rows as a JSON array of objects",
           "bvh": "the body's motion as a BVH skeleton animation",
           "trc": "the joint centres as a TRC marker file (OpenSim)"}
#: Length units of the motion formats, as metres' multiples.
UNITS = {"mm": 1000.0, "cm": 100.0, "m": 1.0}
DEFAULT_UNITS = {"bvh": "cm", "trc": "mm"}
_AXES = "XYZ"


@dataclass(frozen=True)
class Export:
    """A log exported: the file's ``text``, its frame count, the indexes of the frames
    whose pose was interpolated (motion formats) and the length unit (``None`` for tables)."""

    text: str
    frames: int
    interpolated: tuple = ()
    units: str | None = None


# ----------------------------------------------------------------------------- tables
def export_rows(run: str | os.PathLike) -> list[dict]:
    """One flat row per frame: metrics, ``term.*``, ``ms.*``, the parameters by name,
    and ``true.*`` where the frame has a ground truth with ``param_names``/``params``."""
    rows = []
    for f in read_log(run):
        fit = f.fit
        row = {"index": f.index, "time_s": f.time_s,
               **{k: fit.get(k) for k in ("status", "iou", "energy", "iterations", "lambda")},
               **{f"term.{k}": v for k, v in (fit.get("terms") or {}).items()},
               **{f"ms.{k}": v for k, v in (fit.get("timings_ms") or {}).items()},
               **dict(zip(fit["param_names"], fit["params"]))}
        gt = f.ground_truth or {}
        row.update({f"true.{k}": v for k, v in zip(gt.get("param_names", ()), gt.get("params", ()))})
        rows.append(row)
    return rows


def table_text(rows: list[dict], format: str) -> str:
    """The rows as CSV (every key a column, in order of first appearance; blank where a
    row lacks it) or as a JSON array.

    Examples
    --------
    >>> table_text([{"index": 0, "iou": 0.9}, {"index": 1}], "csv").splitlines()
    ['index,iou', '0,0.9', '1,']
    """
    out = io.StringIO()
    if format == "json":
        json.dump(rows, out, indent=1)
        out.write("\n")
    else:
        columns = list(dict.fromkeys(k for row in rows for k in row))
        writer = csv.DictWriter(out, fieldnames=columns, restval="")
        writer.writeheader()
        writer.writerows(rows)
    return out.getvalue()


# ----------------------------------------------------------------------------- motion
@dataclass(frozen=True)
class Motion:
    """The logged poses as full parameter vectors of ``model``, one row per logged frame."""

    model: BodyModel
    index: np.ndarray         # (F,) source frame index
    time_s: np.ndarray        # (F,) source time
    params: np.ndarray        # (F, P); interpolated rows where ``interpolated``
    interpolated: np.ndarray  # (F,) bool
    fps: float

    @property
    def skeleton(self) -> np.ndarray:
        """The parameters whose shape and proportions give the BVH offsets: the first good frame's."""
        return self.params[np.flatnonzero(~self.interpolated)[0]]

    def joints(self) -> np.ndarray:
        """(F, J, 3) world positions of :attr:`BodyModel.joint_names`, metres."""
        return np.stack([self.model.joint_positions(x) for x in self.params])


def _config(run) -> dict:
    messages = LogReader(run).messages(["/config"])
    try:
        msg = next(messages, None)
    finally:
        messages.close()
    if msg is None:
        raise UserError(f"{run} has no /config message", param="run")
    return json.loads(msg.data)


def _model(config: dict) -> BodyModel:
    described = config.get("model") or {}
    model = BodyModel.default(rings=int(described.get("rings", 15)), segments=int(described.get("segments", 24)))
    if described.get("parts") != [p.name for p in model.parts]:
        raise UserError("the run log's body is not the default body (its parts differ); "
                        "only the csv and json formats can export it", param="format")
    return model


def with_bodies(records, base: BodyModel | None = None):
    """Each record with the body the tracker fitted it with: ``base`` (default: the default
    body) until a frame's ``body_size`` says a measured size was adopted, that scaled body from
    then on (:func:`~silpose.engine.body_size.scaled_body`; the joints of a pose depend on it).

    Yields
    ------
    (record, BodyModel)
    """
    from silpose.engine.body_size import scaled_body

    base = base or BodyModel.default()
    model = base
    for rec in records:
        size = rec.fit.get("body_size") if rec.fit else None
        if size and size.get("adopted"):
            model = scaled_body(base, size["height_scale"], size["width_scale"])[0]
        yield rec, model


def read_motion(run: str | os.PathLike) -> Motion:
    """The poses of a run log (:class:`Motion`), the frames without a good fit interpolated.

    The motion's body is the person's: the size the tracker measured and adopted
    (:func:`with_bodies`), else the default body.

    Raises
    ------
    UserError
        A log without frames, without a good fit, with parameters the default
        body lacks, or without a frame rate.
    """
    config = _config(run)
    model = _model(config)
    index, times, rows, good = [], [], [], []
    body = model
    for f, body in with_bodies(read_log(run), model):
        x = model.rest_pose()
        names, values = f.fit.get("param_names") or [], f.fit.get("params") or []
        unknown = [n for n in names if n not in model.index]
        if unknown:
            raise UserError(f"frame {f.index} has parameters the default body lacks: "
                            f"{', '.join(unknown[:3])}", param="run")
        x[[model.index[n] for n in names]] = values
        index.append(f.index)
        times.append(f.time_s)
        rows.append(x)
        good.append(bool(names) and f.fit.get("status") not in FAILURE_STATUSES)
    if not rows:
        raise UserError(f"{run} has no frames to export", param="run")
    good = np.array(good)
    if not good.any():
        raise UserError(f"{run} has no fitted frame to export a motion from", param="run")
    times, params = np.array(times), np.array(rows)
    for j in range(params.shape[1]):  # the frames without a good fit, linearly in time
        params[~good, j] = np.interp(times[~good], times[good], params[good, j])
    fps = (config.get("source") or {}).get("fps")
    if not fps:
        steps = np.diff(times)
        if not steps.size or np.median(steps) <= 0:
            raise UserError(f"{run} gives no frame rate (source fps) and too few frames to infer one",
                            param="run")
        fps = 1.0 / float(np.median(steps))
    return Motion(body, np.array(index), times, params, ~good, float(fps))


def _rotations(model: BodyModel) -> list[list[tuple[int, int, float]]]:
    """Per part, its three BVH rotation channels: (axis, parameter index or -1, sign).

    The part's own rotations in the model's order, then the axes it does not turn
    about (fixed at zero, so their place in the order changes nothing)."""
    out = []
    for i, part in enumerate(model.parts):
        dofs = ROOT_DOFS[3:] if i == 0 else part.dofs
        channels = [(d.axis, model.index[d.name], d.sign) for d in dofs]
        channels += [(a, -1, 0.0) for a in range(3) if a not in {c[0] for c in channels}]
        out.append(channels)
    return out


def _end_sites(model: BodyModel, x: np.ndarray) -> dict[int, np.ndarray]:
    """Part index → its end point (head top, fingertip, toe) in the part's frame."""
    kin = model.kinematics(x)
    ends = model.joint_positions(x)
    joint_row = {p.joint: i for i, p in enumerate(model.parts)}
    part_of_row = {joint_row[model.joint_names[a]]: b for a, b in skeleton_segments(model)
                   if b >= len(model.parts)}
    return {i: kin.rotation[i].T @ (ends[row] - kin.origin[i]) for i, row in part_of_row.items()}


def _units(units: str | None, format: str) -> tuple[str, float]:
    units = units or DEFAULT_UNITS[format]
    if units not in UNITS:
        raise UserError(f"units must be one of {', '.join(UNITS)}, got {units!r}", param="units")
    return units, UNITS[units]


def bvh_text(motion: Motion, units: str = "cm") -> str:
    """The motion as a BVH file (see the module's notes), lengths in ``units``.

    Examples
    --------
    >>> model = BodyModel.default(rings=4, segments=6)
    >>> rest = Motion(model, np.array([0]), np.array([0.0]), model.rest_pose()[None], np.array([False]), 25.0)
    >>> text = bvh_text(rest)
    >>> text.splitlines()[:2], text.count("JOINT") + 1, text.splitlines()[-2:-1]
    (['HIERARCHY', 'ROOT root'], 17, ['Frame Time: 0.04000000'])
    """
    units, scale = _units(units, "bvh")
    model = motion.model
    x0 = motion.skeleton
    kin = model.kinematics(x0)
    ends = _end_sites(model, x0)
    rotations = _rotations(model)
    children: dict[int, list[int]] = {}
    for i, part in enumerate(model.parts[1:], 1):
        children.setdefault(model.part_index[part.parent], []).append(i)

    digits = 8 if units == "m" else 6  # a micrometre or finer

    def vec(v) -> str:
        return " ".join(f"{round(scale * float(c), digits) + 0.0:.{digits}f}" for c in v)

    def joint(i: int, depth: int) -> list[str]:
        pad = "  " * depth
        part = model.parts[i]
        rot = " ".join(f"{_AXES[a]}rotation" for a, _, _ in rotations[i])
        if part.parent is None:
            out = [f"ROOT {part.joint}", "{", f"  OFFSET {vec((0, 0, 0))}",
                   f"  CHANNELS 6 Xposition Yposition Zposition {rot}"]
        else:
            p = model.part_index[part.parent]
            offset = kin.rotation[p].T @ (kin.origin[i] - kin.origin[p])
            out = [f"{pad}JOINT {part.joint}", f"{pad}{{", f"{pad}  OFFSET {vec(offset)}",
                   f"{pad}  CHANNELS 3 {rot}"]
        for c in children.get(i, []):
            out += joint(c, depth + 1)
        if i in ends or not children.get(i):
            out += [f"{pad}  End Site", f"{pad}  {{", f"{pad}    OFFSET {vec(ends.get(i, (0, 0, 0)))}",
                    f"{pad}  }}"]
        return out + [f"{pad}}}"]

    lines = ["HIERARCHY", *joint(0, 0)]
    X = motion.params
    columns = [scale * X[:, model.index[d.name]] for d in ROOT_DOFS[:3]]
    for i in _tree_order(children, 0):  # the hierarchy's order
        for _, q, sign in rotations[i]:
            columns.append(np.degrees(sign * X[:, q]) if q >= 0 else np.zeros(len(X)))
    values = np.stack(columns, axis=1)
    lines += ["MOTION", f"Frames: {len(X)}", f"Frame Time: {1.0 / motion.fps:.8f}"]
    lines += [" ".join(f"{v + 0.0:.{digits}f}" for v in row) for row in np.round(values, digits)]
    return "\n".join(lines) + "\n"


def _tree_order(children: dict[int, list[int]], i: int) -> list[int]:
    """Part ``i`` and its subtree, depth first: the order the hierarchy lists them."""
    return [i] + [d for c in children.get(i, []) for d in _tree_order(children, c)]


def trc_text(motion: Motion, units: str = "mm", name: str = "run.trc") -> str:
    """The joint centres as an OpenSim TRC marker file (tab-separated), lengths in ``units``.

    Examples
    --------
    >>> model = BodyModel.default(rings=4, segments=6)
    >>> rest = Motion(model, np.array([0]), np.array([0.0]), model.rest_pose()[None], np.array([False]), 25.0)
    >>> trc_text(rest).splitlines()[2].split()
    ['25', '25', '1', '22', 'mm', '25', '1', '1']
    """
    units, scale = _units(units, "trc")
    names = motion.model.joint_names
    joints = scale * motion.joints()
    n, m = joints.shape[:2]
    rate = f"{motion.fps:.6g}"
    lines = [f"PathFileType\t4\t(X/Y/Z)\t{name}",
             "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
             f"{rate}\t{rate}\t{n}\t{m}\t{units}\t{rate}\t{int(motion.index[0]) + 1}\t{n}",
             "Frame#\tTime\t" + "\t\t\t".join(names) + "\t\t",
             "\t\t" + "\t".join(f"X{k}\tY{k}\tZ{k}" for k in range(1, m + 1)),
             ""]
    for i in range(n):
        coords = "\t".join(f"{v:.6f}" for v in joints[i].ravel())
        lines.append(f"{int(motion.index[i]) + 1}\t{motion.time_s[i]:.6f}\t{coords}")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- one entry point
def export(run: str | os.PathLike, format: str, *, units: str | None = None, name: str | None = None) -> Export:
    """A run log in one of :data:`FORMATS`, as text (nothing is written).

    Parameters
    ----------
    run
        The ``.mcap`` run log (complete or truncated).
    format
        ``csv``, ``json``, ``bvh`` or ``trc``.
    units
        Length unit of ``bvh`` (default ``cm``) and ``trc`` (default ``mm``):
        ``mm``, ``cm`` or ``m``; the tables keep the log's metres and radians.
    name
        The file name a TRC header states (default the run's, ``.trc``).

    Raises
    ------
    UserError
        An unknown format or unit, units for a table, or a log that cannot be exported.
    """
    if format not in FORMATS:
        raise UserError(f"format must be one of {', '.join(FORMATS)}, got {format!r}", param="format")
    if format in ("csv", "json"):
        if units is not None:
            raise UserError("units apply to the bvh and trc formats only", param="units")
        rows = export_rows(run)
        return Export(table_text(rows, format), len(rows))
    units, _ = _units(units, format)
    motion = read_motion(run)
    if format == "bvh":
        text = bvh_text(motion, units)
    else:
        text = trc_text(motion, units, name or os.path.splitext(os.path.basename(run))[0] + ".trc")
    return Export(text, len(motion.index), tuple(int(i) for i in motion.index[motion.interpolated]), units)

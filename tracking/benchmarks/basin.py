"""The basin study: the paper's figure 4 as numbers (issue: likelihood and fitting).

Targets are rendered from a *different* body (finer mesh, other shape and
proportions: no inverse crime), at varied poses, with the noise of
background subtraction (speckle, small holes, a boundary jagged by a pixel),
then smoothed (section 5). Each term set is fitted
from starts perturbed by increasing joint-angle noise (and translation), and
scored against the clean target: success (IoU ≥ 0.9), final IoU, mean 2D
joint error, iterations and time.

The search study (:func:`search_study`, issue 14) asks more: the same body at
random poses (every joint 20° from rest), no silhouette noise, starts with
every joint perturbed by 20° or 30°; fit_frame against search_frame.
"""

from __future__ import annotations

import time

import numpy as np

from silpose.engine import BodyModel, Camera, fit_frame, iou, render_silhouette, search_frame, smooth_silhouette
from silpose.data import another_body
from silpose.engine.prior import non_penetration
from silpose.tracking.bench import Row, suite
from silpose.data import noisy

TERM_SETS = {
    "attraction only": ("attraction",),
    "Deutscher (inside)": ("inside",),
    "area + attraction (paper)": ("area", "attraction"),
    "+ explanation (ours)": ("area", "attraction", "explanation"),
}

POSES = [
    dict(l_elbow=0.8, r_shoulder_z=0.9, l_hip_x=0.4, l_knee=0.5, root_ry=0.3, lumbar_x=0.1),
    dict(l_shoulder_z=0.6, r_shoulder_z=0.5, r_elbow=1.2, l_hip_z=0.3, r_knee=0.4, root_ry=-0.4),
    dict(l_shoulder_x=0.8, r_shoulder_x=-0.4, l_elbow=0.5, r_hip_x=0.5, l_hip_x=-0.2, root_ry=0.8),
    dict(l_shoulder_z=1.4, r_shoulder_z=1.4, l_elbow=0.3, r_elbow=0.3, l_hip_z=0.25, r_hip_z=0.25),
]


def targets(n_poses: int, camera: Camera):
    body, rest = another_body(seed=7)
    out = []
    for i, pose in enumerate(POSES[:n_poses]):
        x = body.pose(rest, **pose)
        clean = render_silhouette(body, x, camera)
        observed = smooth_silhouette(noisy(clean, seed=i, speckle=0.001, holes=6, jag=1.0))
        out.append((x, body.joint_positions(x), clean, observed))
    return out


def perturbed_start(model: BodyModel, truth: np.ndarray, deg: float, rng) -> np.ndarray:
    x = model.rest_pose()
    x[: model.n_joint] = truth[: model.n_joint]
    x[6: model.n_joint] += np.radians(deg) * rng.standard_normal(model.n_joint - 6)
    x[:3] += rng.normal(0, 0.01 * deg / 5, 3)  # 1 cm of root translation per 5°
    return model.check(x, clip=True)


def ceiling(model: BodyModel, cases, camera: Camera) -> float:
    """Mean IoU of the fitted model *at the true pose* with the clean targets: the best a fit can do."""
    scores = []
    for truth, _, clean, _ in cases:
        x = model.rest_pose()
        x[: model.n_joint] = truth[: model.n_joint]
        scores.append(iou(render_silhouette(model, x, camera), clean))
    return float(np.mean(scores))


def study(*, levels=(5, 10, 20, 30), n_poses=4, seeds=2, max_iterations=60, terms=TERM_SETS):
    """Run the study; returns one dict per (term set, noise level)."""
    camera = Camera.look_at((0, 1.0, 4.0), (0, 0.9, 0), width=640, height=480)
    model = BodyModel.default()
    cases = targets(n_poses, camera)
    best = ceiling(model, cases, camera)
    results = []
    for label, term_set in terms.items():
        for deg in levels:
            rows = []
            for p, (truth, joints, clean, observed) in enumerate(cases):
                for seed in range(seeds):
                    init = perturbed_start(model, truth, deg, np.random.default_rng([p, seed, int(deg)]))
                    t = time.perf_counter()
                    res = fit_frame(model, camera, observed, init, terms=term_set,
                                    max_iterations=max_iterations)
                    ms = 1e3 * (time.perf_counter() - t)
                    score = iou(render_silhouette(model, res.params, camera), clean)
                    err = np.linalg.norm(camera.project(joints).xy
                                         - camera.project(model.joint_positions(res.params)).xy, axis=1)
                    rows.append((score, err.mean(), res.iterations, ms))
            a = np.array(rows)
            results.append({"terms": label, "noise_deg": deg, "runs": len(a), "ceiling_iou": best,
                            "success": float((a[:, 0] >= 0.9).mean()), "iou": float(a[:, 0].mean()),
                            "joint_px": float(a[:, 1].mean()), "iterations": float(a[:, 2].mean()),
                            "ms": float(np.median(a[:, 3]))})
    return results


TARGET_DEG = 20.0   # random target poses of the search study: every joint N(0, 20°) from rest
SEARCH_METHODS = {
    "fit_frame, area + attraction (paper)": ("fit", ("area", "attraction")),
    "fit_frame, + explanation (ours)": ("fit", ("area", "attraction", "explanation")),
    "search_frame, + explanation (ours)": ("search", ("area", "attraction", "explanation")),
}


def random_trials(model: BodyModel, camera: Camera, n: int, start_deg: float, target_deg: float = TARGET_DEG,
                  first: int = 0):
    """``n`` trials ``(truth, silhouette, start)``: the same body, no silhouette noise, the target's
    joints N(0, target_deg) from rest, the start's every joint N(0, start_deg) from the target's.
    Trial ``k`` is the same whatever ``n``; ``first`` skips the first trials (the bench's are
    0–9: constants are chosen on others).

    Targets whose parts pass through each other (non-penetration energy above 0) are drawn
    again: no body takes them, and the prior would rightly prefer another pose."""
    lo, hi = model.limits
    joints = slice(6, model.n_joint)
    cols = np.flatnonzero(model.estimated)
    out = []
    for trial in range(first, first + n):
        rng = np.random.default_rng([trial, int(start_deg), 14])
        while True:
            truth = model.rest_pose()
            truth[joints] += np.radians(target_deg) * rng.standard_normal(model.n_joint - 6)
            truth = np.clip(truth, lo, hi)
            if non_penetration(model, truth, model.kinematics(truth), cols).energy == 0.0:
                break
        start = truth.copy()
        start[joints] += np.radians(start_deg) * rng.standard_normal(model.n_joint - 6)
        out.append((truth, render_silhouette(model, truth, camera), np.clip(start, lo, hi)))
    return out


def search_study(*, levels=(20, 30), trials=10, hypotheses=64, methods=SEARCH_METHODS):
    """fit_frame against search_frame on :func:`random_trials`: one dict per (method, start noise)."""
    camera = Camera.look_at((0, 1.0, 4.0), (0, 0.9, 0), width=640, height=480)
    model = BodyModel.default()
    results = []
    for deg in levels:
        cases = random_trials(model, camera, trials, deg)
        for label, (how, terms) in methods.items():
            rows = []
            for truth, silhouette, start in cases:
                t = time.perf_counter()
                if how == "search":
                    res = search_frame(model, camera, silhouette, start, terms=terms, hypotheses=hypotheses)
                else:
                    res = fit_frame(model, camera, silhouette, start, terms=terms)
                ms = 1e3 * (time.perf_counter() - t)
                err = np.linalg.norm(camera.project(model.joint_positions(truth)).xy
                                     - camera.project(model.joint_positions(res.params)).xy, axis=1)
                rows.append((iou(render_silhouette(model, res.params, camera), silhouette), err.mean(),
                             res.hypotheses, ms))
            a = np.array(rows)
            results.append({"terms": label, "noise_deg": deg, "runs": len(a), "success": float((a[:, 0] >= 0.9).mean()),
                            "successes": int((a[:, 0] >= 0.9).sum()), "iou": float(a[:, 0].mean()),
                            "joint_px": float(a[:, 1].mean()), "hypotheses": float(a[:, 2].mean()),
                            "ms": float(np.median(a[:, 3]))})
    return results


def search_markdown(results) -> str:
    """The search study as a markdown table."""
    lines = [f"Targets: the same body at random poses (every joint N(0, {TARGET_DEG:g}°) from rest), no silhouette "
             "noise, 640x480; starts: every joint of the target N(0, noise).", "",
             "| method | start noise | IoU ≥ 0.9 | final IoU | 2D joint error (px) | hypotheses | median ms / frame |",
             "|---|---|---|---|---|---|---|"]
    for r in results:
        lines.append(f"| {r['terms']} | {r['noise_deg']}° | {r['successes']}/{r['runs']} | {r['iou']:.3f} | "
                     f"{r['joint_px']:.1f} | {r['hypotheses']:.0f} | {r['ms']:.0f} |")
    return "\n".join(lines)


def markdown(results) -> str:
    """The study as a markdown table."""
    lines = [f"IoU of the fitted model at the true pose (the ceiling): {results[0]['ceiling_iou']:.3f}", "",
             "| terms | start noise | success (IoU ≥ 0.9) | final IoU | 2D joint error (px) | iterations | ms / fit |",
             "|---|---|---|---|---|---|---|"]
    for r in results:
        lines.append(f"| {r['terms']} | {r['noise_deg']}° | {100 * r['success']:.0f} % | {r['iou']:.3f} | "
                     f"{r['joint_px']:.1f} | {r['iterations']:.1f} | {r['ms']:.0f} |")
    return "\n".join(lines)


@suite("basin")
def basin(quick: bool):
    kw = dict(levels=(5, 20), n_poses=1, seeds=1, max_iterations=15) if quick else {}
    out = []
    for r in search_study(**(dict(levels=(20,), trials=1, hypotheses=16) if quick else {})):
        out.append(Row("basin", f"random 20° target, start from {r['noise_deg']}° noise", r["terms"],
                       f"{r['runs']} frames, 640x480", median_ms=r["ms"], repeats=r["runs"],
                       accuracy={"success": f"{r['successes']}/{r['runs']}", "iou": round(r["iou"], 4),
                                 "joint_px": round(r["joint_px"], 2), "hypotheses": r["hypotheses"]},
                       note="target >= 9/10 IoU >= 0.9 at a median <= 2 s per frame (search_frame, 20°)"))
    for r in study(**kw):
        out.append(Row("basin", f"fit from {r['noise_deg']}° noise", r["terms"], f"{r['runs']} fits, 640x480",
                       median_ms=r["ms"], repeats=r["runs"],
                       accuracy={"success": r["success"], "iou": round(r["iou"], 4),
                                 "ceiling_iou": round(r["ceiling_iou"], 4),
                                 "joint_px": round(r["joint_px"], 2), "iterations": r["iterations"]}))
    return out


if __name__ == "__main__":  # python -m silpose.tracking.benchmarks.basin > docs/basin.md
    print(markdown(study()))
    print()
    print(search_markdown(search_study()))

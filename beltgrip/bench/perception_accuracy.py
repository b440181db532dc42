"""Perception against the simulator's ground truth: full revolutions of all 32 samples.

Each sample is turned through 360 deg (plus a slow translation of the centroid) and every
pose is rendered by the simulator's own camera module (beltgrip.sim.camera: the same
scene, colours, anti-aliasing and noise as a simulated trial), with the fingers touching
the object's extremes. Perception runs on each frame in both modes ("color", "auto"); the
errors against the known pose are:

- centroid: |c_pos - true centroid| (mm);
- orientation: |theta - true cumulative marker angle| (deg), unwrapped by perception;
- contact X: |p_c^X - true extreme X| per side (mm), the quantity the fingers follow;
- contact: distance from p_c to the true touching set: the points of the true outline
  (densified to 0.05 mm) within `tie_mm` (perception's contact_tie_mm, 0.1 mm) of the
  true extreme X. Where one vertex is clearly extreme that set is the vertex and its
  immediate neighbourhood; where an edge lies flat on the belt, or on a curve, it is the
  part of the outline the belt touches, and any point of it is a correct answer;
- contact (strict): distance from p_c to the single extreme point of the true outline,
  reported for completeness (it is ill-defined near a switch of contacts and on curves).

The contacts measured are the ones the controller uses (perception/contacts.py), tie
hysteresis included: where a frame finds an edge flat on a belt and the next one has
turned it by less than the keep band (contact_keep_factor x contact_tie_mm, 0.5 mm), the
held corner counts as an error up to the band in X (a short edge at a large step).

Prints one JSON object: per sample and mode the max and mean of each error and the
number of frames without a usable observation.
Usage: python -m beltgrip.bench.perception_accuracy [--step-deg 2] [--noise 0] [--samples a,b]
       [--full-frame]  (no tracking window: the figures the tracked window must equal)
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

from beltgrip.camera_model import nominal_camera_info
from beltgrip.hand import load_hand
from beltgrip.perception.pipeline import Perception, PerceptionParams
from beltgrip.schemas.messages import CameraInfo, Header, Image
from beltgrip.sim.camera import DEPTH_SCALE_M, Camera
from beltgrip.sim.objects import SAMPLE_NAMES, sample
from beltgrip.sim.rules import LOOP_RATE_HZ


def densify(outline: np.ndarray, step_mm: float = 0.05) -> np.ndarray:
    """Points along the closed outline every <= step_mm."""
    out = []
    for a, b in zip(outline, np.roll(outline, -1, axis=0), strict=True):
        n = max(1, int(math.ceil(np.linalg.norm(b - a) / step_mm)))
        t = np.arange(n)[:, None] / n
        out.append(a + t * (b - a))
    return np.vstack(out)


def contact_errors(p: np.ndarray, dense: np.ndarray, side: str, tie_mm: float) -> tuple:
    """(X error, touching-set distance, strict distance) of a perceived contact p."""
    x = dense[:, 0] if side == "right" else -dense[:, 0]
    xm = x.max()
    touching = dense[x >= xm - tie_mm]
    strict = dense[int(np.argmax(x))]
    ex = abs((p[0] if side == "right" else -p[0]) - xm)
    return (
        ex,
        float(np.min(np.hypot(*(touching - p).T))),
        float(np.hypot(*(strict - p))),
    )


def camera_info(hand, seq: int) -> CameraInfo:
    return nominal_camera_info(hand, Header(seq=seq, stamp_ns=seq), DEPTH_SCALE_M)


def run_sample(hand, obj, modes, step_deg, noise, blur, seed, depth, track=True) -> dict:
    """`track` False: every frame searched on the whole workspace (PerceptionParams.track),
    the reference the tracking window must match (issue 20)."""
    cam = Camera(hand, seed=seed, noise_sigma=noise, blur_sigma_px=blur)
    g = hand.geometry
    n_seg = 12
    seg_y = g.belt_top_y_mm - g.belt_length_mm / n_seg * (np.arange(n_seg) + 0.5)
    zeros = (np.zeros(n_seg), np.zeros(n_seg))
    outline = np.asarray(obj.outline_mm, float)
    marker = np.asarray(obj.marker_mm, float)
    percs = {m: Perception(PerceptionParams(mode=m, track=track), hand) for m in modes}
    tie = percs[modes[0]].params.contact_tie_mm
    n = int(round(360.0 / step_deg)) + 1
    errs = {m: {k: [] for k in ("centroid", "theta", "cx", "contact", "strict")} for m in modes}
    lost = {m: 0 for m in modes}
    th0 = obj.marker_angle_rad
    for k in range(n):
        th = math.radians(k * step_deg)
        x = 1.5 * math.sin(2 * math.pi * k / n)
        y = g.belt_mid_y_mm + 2.0 * math.sin(4 * math.pi * k / n)
        c, s = math.cos(th), math.sin(th)
        R = np.array([[c, -s], [s, c]])
        world = outline @ R.T + (x, y)
        mk = R @ marker + (x, y)
        fx = (float(world[:, 0].min()), float(world[:, 0].max()))
        img, dep = cam.render(
            world, tuple(mk), fx, zeros, seg_y, obj.color_bgr, k, k / LOOP_RATE_HZ, depth
        )
        w, h = img.shape[1], img.shape[0]
        color = Image(Header(seq=k, stamp_ns=k), w, h, "bgr8", w * 3, img.tobytes())
        dimg = (
            Image(Header(seq=k, stamp_ns=k), w, h, "z16", w * 2, dep.tobytes()) if depth else None
        )
        info = camera_info(hand, k)
        dense = densify(world)
        for m in modes:
            o = percs[m].step(color, info, dimg)
            if not (o.found and o.marker_found):
                lost[m] += 1
                continue
            e = errs[m]
            e["centroid"].append(math.hypot(o.centroid_mm[0] - x, o.centroid_mm[1] - y))
            e["theta"].append(abs(math.degrees(o.theta_rad - (th + th0))))
            for side, pc in (("left", o.contact_left_mm), ("right", o.contact_right_mm)):
                ex, et, es = contact_errors(np.array(pc), dense, side, tie)
                e["cx"].append(ex)
                e["contact"].append(et)
                e["strict"].append(es)
    out = {}
    for m in modes:
        out[m] = {"frames": n, "lost": lost[m]}
        for key, v in errs[m].items():
            a = np.array(v) if v else np.array([math.nan])
            out[m][key] = {"max": round(float(a.max()), 4), "mean": round(float(a.mean()), 4)}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--step-deg", type=float, default=2.0, help="rotation per frame (deg)")
    ap.add_argument("--noise", type=float, default=0.0, help="sensor noise sigma (8-bit levels)")
    ap.add_argument("--blur", type=float, default=0.0, help="Gaussian blur sigma (px)")
    ap.add_argument("--depth", action="store_true", help="also give perception the depth image")
    ap.add_argument("--samples", default="", help="comma list name/size (default: all 32)")
    ap.add_argument("--modes", default="color,auto")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--full-frame",
        action="store_true",
        help="no tracking window: every frame searched on the whole workspace (the "
        "reference the tracked window's figures must equal)",
    )
    a = ap.parse_args(argv)
    hand = load_hand()
    if a.samples:
        todo = [tuple(s.split("/")) if "/" in s else (s, "large") for s in a.samples.split(",")]
    else:
        todo = [(n, sz) for n in SAMPLE_NAMES for sz in ("large", "small")]
    modes = a.modes.split(",")
    res = {}
    for name, size in todo:
        obj = sample(name, size, hand.geometry.max_width_mm)
        res[f"{name}/{size}"] = run_sample(
            hand, obj, modes, a.step_deg, a.noise, a.blur, a.seed, a.depth, not a.full_frame
        )
    summary = {}
    for m in modes:
        summary[m] = {
            key: max(r[m][key]["max"] for r in res.values())
            for key in ("centroid", "theta", "cx", "contact", "strict")
        }
        summary[m]["lost"] = sum(r[m]["lost"] for r in res.values())
    json.dump({"args": vars(a), "worst": summary, "samples": res}, sys.stdout, indent=1)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

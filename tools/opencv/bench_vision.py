#!/usr/bin/env python3
"""OpenCV peer for `asterism bench vision`: times the OpenCV equivalents of Asterism's vision kernels.

`asterism bench vision` renders frames, saves them as PNG, times its own Rust kernels on them, then
runs this script on the same frames and compares per-frame medians. One resolution per call.

Usage:
    bench_vision.py --frames DIR --palette PALETTE.json --repeat N \
        [--points 300] [--window 21] [--levels 4] --json OUT.json

    DIR holds frame000.png, frame001.png, ... (8-bit RGB or greyscale PNGs, all the same size; at
    least 2). Decoding is not timed. Greyscale frames are converted GRAY->BGR once, untimed, so the
    colour ops still run (they then find no saturated pixels, so no LEDs).

Palette (PALETTE.json). Asterism's own palette is chromaticity-based; its bench writes this simpler
HSV form from it, which is what an OpenCV user would write by hand:
    {"classes": [{"name": "red",   "hue_deg": [350, 10],  "min_saturation": 0.5, "min_value": 0.5},
                 {"name": "green", "hue_deg": [90, 150],  "min_saturation": 0.5, "min_value": 0.5},
                 {"name": "white", "hue_deg": [0, 360],   "min_saturation": 0.0, "min_value": 0.8,
                  "max_saturation": 0.2}],
     "min_area_px": 3, "max_area_px": 5000}
    hue_deg      [from, to] in degrees 0-360, inclusive; from > to wraps through 0 (two inRange
                 masks). OpenCV stores hue as degrees/2 (0-179).
    min_/max_saturation, min_value   fractions 0-1 of the 0-255 HSV channels (max_saturation
                 optional, default 1).
    min_area_px / max_area_px   a connected component (8-connectivity) is a blob when its pixel
                 count lies in this inclusive range.

Ops, each timed per frame with time.perf_counter_ns: 3 untimed warm-up calls, then --repeat timed
calls. Everything single-threaded (cv2.setNumThreads(1)), SIMD dispatch on (setUseOptimized(True)).
    led_detection      cvtColor BGR->HSV, per class inRange (OR of two where hue wraps),
                       connectedComponentsWithStats (8-conn), area filter, centroids.
    grey               cvtColor BGR->GRAY (separate, since the Rust side may receive grey frames).
    corners            goodFeaturesToTrack, Harris (k=0.04), quality 0.01, minDistance 10, block 3.
    pyramid            buildOpticalFlowPyramid(grey, window, levels-1) with the default
                       withDerivatives=True: pyrDown levels plus Scharr dx/dy per level, all padded by
                       the window. calcOpticalFlowPyrLK given plain images does the same internally
                       (it builds both pyramids without derivatives, then Scharr on each prev level).
    tracking           calcOpticalFlowPyrLK(prev, next, pts) on plain consecutive grey frames
                       (includes its internal pyramid + derivative work); exactly --points points:
                       the previous frame's corners, repeated cyclically if fewer were found.
    tracking_prebuilt  LK tracking alone. The Python bindings cannot pass prebuilt pyramids back in
                       (opencv/opencv#4777: list is "not a numerical tuple"; the returned levels have
                       lost their border padding anyway), so this is ESTIMATED as the paired
                       difference tracking(points) - tracking(1 point) per repeat, i.e. the pyramid,
                       derivative and call overhead removed. Marked "estimated": true.
    binary_features    cv2.ORB_create(nfeatures=500, scaleFactor=2, nlevels=3, edgeThreshold=16,
                       patchSize=31, HARRIS_SCORE).detectAndCompute(grey): the peer of the edge's
                       binary place-recognition features (oriented corners, 256-bit steered tests).
    vo_step            a whole visual-odometry step as an OpenCV user writes it: grey, LK forward,
                       LK backward, keep points whose round trip is within 1 px,
                       estimateAffinePartial2D(RANSAC, 1 px) between kept points, and when fewer
                       than half of --points remain, goodFeaturesToTrack with a mask around kept
                       points to top up. The chain is run once untimed to get each frame's input
                       state; each frame's step is then timed from that state (frames 1..N-1).

Output JSON: opencv_version, threads, optimized, width, height, frames, grey_input, repeat, points,
window, levels, ops.{op}.{median_ms, p10_ms, p90_ms, mean_ms, samples, per_frame_median_ms[, note,
estimated]}, led_blobs_per_frame, corners_per_frame, tracked_fraction (mean over vo steps of kept /
tracked points), vo_redetections. per_frame_median_ms has one entry per frame; for tracking,
tracking_prebuilt and vo_step entry k is the step into frame k+1. Percentiles and mean pool all
samples of all frames. A table goes to stderr. Exit 2 (with the argument named) on bad inputs.
"""

import argparse
import gc
import json
import math
import os
import re
import sys
import time

import cv2
import numpy as np

WARMUP = 3
LK_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01)
GFTT = dict(qualityLevel=0.01, minDistance=10, blockSize=3, useHarrisDetector=True, k=0.04)
# The edge's binary features' settings: 500 features, 3 levels halving, Harris ranking, 31 px patch.
ORB = dict(nfeatures=500, scaleFactor=2.0, nlevels=3, edgeThreshold=16, patchSize=31,
           scoreType=cv2.ORB_HARRIS_SCORE)
FB_MAX_PX = 1.0


def load_palette(path, fail):
    """Palette JSON -> ([(name, [(lower, upper) HSV bounds, ...])], min_area, max_area)."""
    try:
        with open(path) as f:
            doc = json.load(f)
        classes = []
        for c in doc["classes"]:
            lo, hi = (float(h) for h in c["hue_deg"])
            s_lo = math.ceil(float(c["min_saturation"]) * 255)
            s_hi = math.floor(float(c.get("max_saturation", 1.0)) * 255)
            v_lo = math.ceil(float(c["min_value"]) * 255)
            if not (0 <= lo <= 360 and 0 <= hi <= 360 and 0 <= s_lo <= s_hi <= 255 and 0 <= v_lo <= 255):
                raise ValueError(f"class {c.get('name')!r}: values out of range")
            h_lo, h_hi = math.floor(lo / 2), min(math.ceil(hi / 2), 180)
            spans = [(h_lo, h_hi)] if lo <= hi else [(h_lo, 180), (0, h_hi)]
            bounds = [(np.array([a, s_lo, v_lo], np.uint8), np.array([b, s_hi, 255], np.uint8)) for a, b in spans]
            classes.append((str(c["name"]), bounds))
        amin, amax = int(doc["min_area_px"]), int(doc["max_area_px"])
        if not classes or not 0 < amin <= amax:
            raise ValueError("need at least one class and 0 < min_area_px <= max_area_px")
    except KeyError as e:
        fail(f"--palette {path}: unreadable palette: missing key {e}")
    except (OSError, ValueError, TypeError) as e:
        fail(f"--palette {path}: unreadable palette: {e}")
    return classes, amin, amax


def load_frames(d, fail):
    """frameNNN.png in numeric order -> (list of BGR uint8 images, any_grey)."""
    if not os.path.isdir(d):
        fail(f"--frames {d}: not a directory")
    names = sorted((int(m.group(1)), n) for n in os.listdir(d) if (m := re.fullmatch(r"frame(\d+)\.png", n)))
    if len(names) < 2:
        fail(f"--frames {d}: need at least 2 frameNNN.png files, found {len(names)}")
    frames, grey_input = [], False
    first = names[0][1]
    for _, n in names:
        img = cv2.imread(os.path.join(d, n), cv2.IMREAD_UNCHANGED)
        if img is None or img.dtype != np.uint8:
            fail(f"--frames {d}: {n} is not an 8-bit PNG")
        if img.ndim == 2:
            grey_input, img = True, cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        elif img.shape[2] == 4:
            img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
        if frames and img.shape != frames[0].shape:
            fail(f"--frames {d}: mixed frame sizes ({n} is {img.shape[1]}x{img.shape[0]}, "
                 f"{first} is {frames[0].shape[1]}x{frames[0].shape[0]})")
        frames.append(img)
    return frames, grey_input


def detect_leds(bgr, classes, amin, amax):
    """OpenCV baseline frame -> LED blobs: [(class index, centroids (k, 2) float64)]."""
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
    blobs = []
    for ci, (_, bounds) in enumerate(classes):
        mask = cv2.inRange(hsv, *bounds[0])
        if len(bounds) > 1:
            mask = cv2.bitwise_or(mask, cv2.inRange(hsv, *bounds[1]))
        _, _, stats, cents = cv2.connectedComponentsWithStats(mask, connectivity=8, ltype=cv2.CV_32S)
        area = stats[1:, cv2.CC_STAT_AREA]
        blobs.append((ci, cents[1:][(area >= amin) & (area <= amax)]))
    return blobs


def time_calls(fn, repeat):
    """WARMUP untimed calls, then `repeat` timed ones -> (samples in ns, last result)."""
    for _ in range(WARMUP):
        out = fn()
    samples = []
    for _ in range(repeat):
        t0 = time.perf_counter_ns()
        out = fn()
        samples.append(time.perf_counter_ns() - t0)
    return samples, out


def time_paired(fn_a, fn_b, repeat):
    """Paired difference samples a - b, interleaved so machine noise hits both alike."""
    for _ in range(WARMUP):
        fn_a(), fn_b()
    samples = []
    for _ in range(repeat):
        t0 = time.perf_counter_ns()
        fn_a()
        t1 = time.perf_counter_ns()
        fn_b()
        samples.append((t1 - t0) - (time.perf_counter_ns() - t1))
    return samples


def summarize(per_frame):
    """List of per-frame sample lists (ns) -> the JSON op entry (ms)."""
    allv = np.concatenate([np.asarray(s, np.float64) for s in per_frame]) / 1e6
    return {"median_ms": float(np.median(allv)), "p10_ms": float(np.percentile(allv, 10)),
            "p90_ms": float(np.percentile(allv, 90)), "mean_ms": float(allv.mean()),
            "samples": int(allv.size),
            "per_frame_median_ms": [float(np.median(s)) / 1e6 for s in per_frame]}


def exactly(pts, n, shape):
    """Corners (k, 1, 2) or None -> exactly n points, repeating cyclically (grid if none)."""
    if pts is None or len(pts) == 0:
        h, w = shape
        side = math.ceil(math.sqrt(n))
        gx, gy = np.meshgrid(np.linspace(20, w - 21, side), np.linspace(20, h - 21, side))
        pts = np.stack([gx.ravel(), gy.ravel()], 1)
    return np.resize(pts.reshape(-1, 2), (n, 2)).astype(np.float32).reshape(-1, 1, 2)


def main():
    ap = argparse.ArgumentParser(description="OpenCV peer timings for `asterism bench vision`.")
    ap.add_argument("--frames", required=True, help="directory of frame000.png, frame001.png, ...")
    ap.add_argument("--palette", required=True, help="palette JSON (see module docstring)")
    ap.add_argument("--repeat", type=int, default=10, help="timed calls per frame and op")
    ap.add_argument("--points", type=int, default=300, help="corners to detect / points to track")
    ap.add_argument("--window", type=int, default=21, help="LK window side, px")
    ap.add_argument("--levels", type=int, default=4, help="pyramid levels including full resolution")
    ap.add_argument("--json", required=True, help="output JSON path")
    a = ap.parse_args()
    for name in ("repeat", "points", "window", "levels"):
        if getattr(a, name) < 1:
            ap.error(f"--{name} must be >= 1")
    classes, amin, amax = load_palette(a.palette, ap.error)
    frames, grey_input = load_frames(a.frames, ap.error)

    cv2.setNumThreads(1)
    cv2.setUseOptimized(True)
    win, max_level, npts, rep = (a.window, a.window), a.levels - 1, a.points, a.repeat
    lk = dict(winSize=win, maxLevel=max_level, criteria=LK_CRITERIA)
    h, w = frames[0].shape[:2]
    ops = {}
    t = {k: [] for k in ("led_detection", "grey", "corners", "pyramid", "tracking", "tracking_prebuilt", "vo_step",
                         "binary_features")}
    orb = cv2.ORB_create(**ORB)
    blobs_per_frame, corners_per_frame, greys, corners, orb_per_frame = [], [], [], [], []

    gc.disable()
    for bgr in frames:
        s, blobs = time_calls(lambda: detect_leds(bgr, classes, amin, amax), rep)
        t["led_detection"].append(s)
        blobs_per_frame.append(int(sum(len(c) for _, c in blobs)))
        s, g = time_calls(lambda: cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), rep)
        t["grey"].append(s)
        greys.append(g)
        s, c = time_calls(lambda: cv2.goodFeaturesToTrack(g, npts, **GFTT), rep)
        t["corners"].append(s)
        corners_per_frame.append(0 if c is None else len(c))
        corners.append(exactly(c, npts, (h, w)))
        t["pyramid"].append(time_calls(lambda: cv2.buildOpticalFlowPyramid(g, win, max_level), rep)[0])
        s, kd = time_calls(lambda: orb.detectAndCompute(g, None), rep)
        t["binary_features"].append(s)
        orb_per_frame.append(len(kd[0]))

    for i in range(1, len(frames)):
        g0, g1, p0 = greys[i - 1], greys[i], corners[i - 1]
        track_all = lambda: cv2.calcOpticalFlowPyrLK(g0, g1, p0, None, **lk)
        track_one = lambda: cv2.calcOpticalFlowPyrLK(g0, g1, p0[:1], None, **lk)
        t["tracking"].append(time_calls(track_all, rep)[0])
        t["tracking_prebuilt"].append(time_paired(track_all, track_one, rep))

    def vo_step(bgr, prev_grey, prev_pts):
        grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
        nxt, st, _ = cv2.calcOpticalFlowPyrLK(prev_grey, grey, prev_pts, None, **lk)
        back, st_b, _ = cv2.calcOpticalFlowPyrLK(grey, prev_grey, nxt, None, **lk)
        fb = np.linalg.norm((back - prev_pts).reshape(-1, 2), axis=1)
        keep = (st.ravel() == 1) & (st_b.ravel() == 1) & (fb <= FB_MAX_PX)
        p0, p1 = prev_pts[keep], nxt[keep]
        motion = cv2.estimateAffinePartial2D(p0, p1, method=cv2.RANSAC, ransacReprojThreshold=1.0)[0] \
            if len(p1) >= 3 else None
        pts, redetected = p1, False
        if len(pts) < npts / 2:
            mask = np.full(grey.shape, 255, np.uint8)
            for x, y in pts.reshape(-1, 2):
                cv2.circle(mask, (int(x), int(y)), GFTT["minDistance"], 0, -1)
            new = cv2.goodFeaturesToTrack(grey, npts - len(pts), mask=mask, **GFTT)
            if new is not None:
                pts = np.concatenate([pts, new.astype(np.float32)])
            redetected = True
        return grey, pts.reshape(-1, 1, 2), motion, int(keep.sum()) / max(len(prev_pts), 1), redetected

    g0 = cv2.cvtColor(frames[0], cv2.COLOR_BGR2GRAY)
    c0 = cv2.goodFeaturesToTrack(g0, npts, **GFTT)
    state = (g0, exactly(None, npts, (h, w)) if c0 is None else c0)
    fractions, redetections = [], 0
    for bgr in frames[1:]:
        s, out = time_calls(lambda: vo_step(bgr, *state), rep)
        t["vo_step"].append(s)
        fractions.append(out[3])
        redetections += out[4]
        state = (out[0], out[1] if len(out[1]) else exactly(None, npts, (h, w)))
    gc.enable()

    for name, per_frame in t.items():
        ops[name] = summarize(per_frame)
    ops["pyramid"]["note"] = "withDerivatives=True (pyrDown + Scharr dx/dy per level, window-padded)"
    ops["tracking"]["note"] = "plain images: includes both internal pyramids and prev Scharr derivatives"
    ops["tracking_prebuilt"]["estimated"] = True
    ops["tracking_prebuilt"]["note"] = ("tracking(points) - tracking(1 point), paired per repeat; Python "
                                       "cv2 cannot take prebuilt pyramids (opencv/opencv#4777)")
    result = {"opencv_version": cv2.__version__, "threads": cv2.getNumThreads(),
              "optimized": bool(cv2.useOptimized()), "width": w, "height": h, "frames": len(frames),
              "grey_input": grey_input, "repeat": rep, "points": npts, "window": a.window,
              "levels": a.levels, "ops": ops, "led_blobs_per_frame": blobs_per_frame,
              "corners_per_frame": corners_per_frame, "binary_features_per_frame": orb_per_frame,
              "tracked_fraction": float(np.mean(fractions)), "vo_redetections": redetections}
    with open(a.json, "w") as f:
        json.dump(result, f, indent=2)
        f.write("\n")

    print(f"OpenCV {cv2.__version__}, {result['threads']} thread, optimized={result['optimized']}, "
          f"{w}x{h}, {len(frames)} frames, repeat {rep}", file=sys.stderr)
    print(f"{'op':<18}{'median':>9}{'p10':>9}{'p90':>9}{'mean':>9}{'n':>7}  (ms)", file=sys.stderr)
    for name, o in ops.items():
        mark = " (est.)" if o.get("estimated") else ""
        print(f"{name:<18}{o['median_ms']:9.3f}{o['p10_ms']:9.3f}{o['p90_ms']:9.3f}{o['mean_ms']:9.3f}"
              f"{o['samples']:7d}{mark}", file=sys.stderr)
    print(f"blobs/frame {np.mean(blobs_per_frame):.1f}, corners/frame {np.mean(corners_per_frame):.0f}, "
          f"tracked fraction {result['tracked_fraction']:.3f}, re-detections {redetections}", file=sys.stderr)


if __name__ == "__main__":
    main()

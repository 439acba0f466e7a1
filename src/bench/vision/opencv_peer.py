#!/usr/bin/env python3
"""OpenCV peer of `asterism bench vision`, as one long-lived child that times on request.

The bench starts it once per frame size, pinned to the core its own timing thread is pinned to,
and alternates blocks of repetitions between itself and this child (A B A B ...), so that both
sides see the same machine at nearly the same moment. Each op is OpenCV's counterpart of one of
Asterism's kernels, on the same PNG frames, with the same settings.

Usage (by the bench; not meant to be run by hand):
    opencv_peer.py --frames DIR --palette PALETTE.json --points N --window W --levels L \
        [--core C]

Start-up (untimed): loads frame000.png ... (RGB), converts them to grey, finds each frame's corners
(goodFeaturesToTrack, Harris) and the visual-odometry state before each frame, pins itself to core
C (os.sched_setaffinity) and sets cv2.setNumThreads(1), then writes one JSON line:
    {"opencv_version", "threads", "frames", "led_blobs_per_frame", "corners_per_frame"}.
Then, per line read from stdin, a request {"op": NAME, "frame": I, "repeat": N, "warmup": K}
answers one JSON line {"ns": [N samples]}: K untimed calls, then N timed ones, each timed by the
thread's CPU time (time.thread_time_ns, CLOCK_THREAD_CPUTIME_ID: the time other processes hold the
core is left out, as on the bench's side), garbage collection off. An empty line or end of input ends the child.

Ops (frame I):
    led_detection      cvtColor RGB->HSV, inRange per class (OR of two where the hue wraps),
                       connectedComponentsWithStats (8-conn), area filter, centroids.
    grey               cvtColor RGB->GRAY.
    corners            goodFeaturesToTrack, Harris k 0.04, quality 0.01, minDistance 10, block 3.
    pyramid            buildOpticalFlowPyramid(grey, window, levels - 1) with derivatives.
    tracking           calcOpticalFlowPyrLK(grey I, grey I + 1, exactly --points corners of I).
    tracking_prebuilt  ESTIMATED: tracking(points) - tracking(1 point), paired per repetition (the
                       Python binding cannot take prebuilt pyramids).
    vo_step            the visual-odometry step into frame I (I >= 1) as an OpenCV user writes it
                       (grey, LK forward and back, 1 px round trip, estimateAffinePartial2D RANSAC,
                       top-up goodFeaturesToTrack), from the state before frame I.
    binary_features    ORB (500 features, scale 2, 3 levels, edge 16, patch 31, Harris score).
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

LK_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01)
GFTT = dict(qualityLevel=0.01, minDistance=10, blockSize=3, useHarrisDetector=True, k=0.04)
ORB = dict(nfeatures=500, scaleFactor=2.0, nlevels=3, edgeThreshold=16, patchSize=31,
           scoreType=cv2.ORB_HARRIS_SCORE)
FB_MAX_PX = 1.0


def load_palette(path):
    """Palette JSON -> ([(name, [(lower, upper) HSV bounds, ...])], min_area, max_area)."""
    with open(path) as f:
        doc = json.load(f)
    classes = []
    for c in doc["classes"]:
        lo, hi = (float(h) for h in c["hue_deg"])
        s_lo = math.ceil(float(c["min_saturation"]) * 255)
        s_hi = math.floor(float(c.get("max_saturation", 1.0)) * 255)
        v_lo = math.ceil(float(c["min_value"]) * 255)
        h_lo, h_hi = math.floor(lo / 2), min(math.ceil(hi / 2), 180)
        spans = [(h_lo, h_hi)] if lo <= hi else [(h_lo, 180), (0, h_hi)]
        bounds = [(np.array([a, s_lo, v_lo], np.uint8), np.array([b, s_hi, 255], np.uint8)) for a, b in spans]
        classes.append((str(c["name"]), bounds))
    return classes, int(doc["min_area_px"]), int(doc["max_area_px"])


def load_frames(d):
    """frameNNN.png in numeric order -> list of RGB uint8 images."""
    names = sorted((int(m.group(1)), n) for n in os.listdir(d) if (m := re.fullmatch(r"frame(\d+)\.png", n)))
    return [cv2.cvtColor(cv2.imread(os.path.join(d, n), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB) for _, n in names]


def detect_leds(rgb, classes, amin, amax):
    """OpenCV baseline frame -> LED blobs: [(class index, centroids (k, 2))]."""
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    blobs = []
    for ci, (_, bounds) in enumerate(classes):
        mask = cv2.inRange(hsv, *bounds[0])
        if len(bounds) > 1:
            mask = cv2.bitwise_or(mask, cv2.inRange(hsv, *bounds[1]))
        _, _, stats, cents = cv2.connectedComponentsWithStats(mask, connectivity=8, ltype=cv2.CV_32S)
        area = stats[1:, cv2.CC_STAT_AREA]
        blobs.append((ci, cents[1:][(area >= amin) & (area <= amax)]))
    return blobs


def exactly(pts, n, shape):
    """Corners (k, 1, 2) or None -> exactly n points, repeating cyclically (grid if none)."""
    if pts is None or len(pts) == 0:
        h, w = shape
        side = math.ceil(math.sqrt(n))
        gx, gy = np.meshgrid(np.linspace(20, w - 21, side), np.linspace(20, h - 21, side))
        pts = np.stack([gx.ravel(), gy.ravel()], 1)
    return np.resize(pts.reshape(-1, 2), (n, 2)).astype(np.float32).reshape(-1, 1, 2)


class Peer:
    def __init__(self, a):
        self.classes, self.amin, self.amax = load_palette(a.palette)
        self.frames = load_frames(a.frames)
        self.win, self.max_level, self.npts = (a.window, a.window), a.levels - 1, a.points
        self.lk = dict(winSize=self.win, maxLevel=self.max_level, criteria=LK_CRITERIA)
        self.shape = self.frames[0].shape[:2]
        self.orb = cv2.ORB_create(**ORB)
        self.greys = [cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in self.frames]
        found = [cv2.goodFeaturesToTrack(g, self.npts, **GFTT) for g in self.greys]
        self.corners_found = [0 if c is None else len(c) for c in found]
        self.corners = [exactly(c, self.npts, self.shape) for c in found]
        self.blobs = [int(sum(len(c) for _, c in detect_leds(f, self.classes, self.amin, self.amax)))
                      for f in self.frames]
        c0 = found[0]
        state = (self.greys[0], exactly(None, self.npts, self.shape) if c0 is None else c0)
        self.vo_state = [None, state]
        for rgb in self.frames[1:-1]:
            out = self.vo_step(rgb, *state)
            state = (out[0], out[1] if len(out[1]) else exactly(None, self.npts, self.shape))
            self.vo_state.append(state)

    def vo_step(self, rgb, prev_grey, prev_pts):
        lk, npts = self.lk, self.npts
        grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        nxt, st, _ = cv2.calcOpticalFlowPyrLK(prev_grey, grey, prev_pts, None, **lk)
        back, st_b, _ = cv2.calcOpticalFlowPyrLK(grey, prev_grey, nxt, None, **lk)
        fb = np.linalg.norm((back - prev_pts).reshape(-1, 2), axis=1)
        keep = (st.ravel() == 1) & (st_b.ravel() == 1) & (fb <= FB_MAX_PX)
        p0, p1 = prev_pts[keep], nxt[keep]
        if len(p1) >= 3:
            cv2.estimateAffinePartial2D(p0, p1, method=cv2.RANSAC, ransacReprojThreshold=1.0)
        pts = p1
        if len(pts) < npts / 2:
            mask = np.full(grey.shape, 255, np.uint8)
            for x, y in pts.reshape(-1, 2):
                cv2.circle(mask, (int(x), int(y)), GFTT["minDistance"], 0, -1)
            new = cv2.goodFeaturesToTrack(grey, npts - len(pts), mask=mask, **GFTT)
            if new is not None:
                pts = np.concatenate([pts, new.astype(np.float32)])
        return grey, pts.reshape(-1, 1, 2)

    def call(self, op, i):
        """The op on frame i as a nullary function (a pair of them for tracking_prebuilt)."""
        rgb, g = self.frames[i], self.greys[i]
        if op == "led_detection":
            return lambda: detect_leds(rgb, self.classes, self.amin, self.amax)
        if op == "grey":
            return lambda: cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        if op == "corners":
            return lambda: cv2.goodFeaturesToTrack(g, self.npts, **GFTT)
        if op == "pyramid":
            return lambda: cv2.buildOpticalFlowPyramid(g, self.win, self.max_level)
        if op == "binary_features":
            return lambda: self.orb.detectAndCompute(g, None)
        if op in ("tracking", "tracking_prebuilt"):
            g1, p0 = self.greys[i + 1], self.corners[i]
            all_ = lambda: cv2.calcOpticalFlowPyrLK(g, g1, p0, None, **self.lk)
            one = lambda: cv2.calcOpticalFlowPyrLK(g, g1, p0[:1], None, **self.lk)
            return all_ if op == "tracking" else (all_, one)
        if op == "vo_step":
            state = self.vo_state[i]
            return lambda: self.vo_step(rgb, *state)
        raise ValueError(f"unknown op {op!r}")

    def time(self, op, i, repeat, warmup):
        f = self.call(op, i)
        pair = isinstance(f, tuple)
        for _ in range(warmup):
            (f[0](), f[1]()) if pair else f()
        ns = []
        for _ in range(repeat):
            t0 = time.thread_time_ns()
            if pair:
                f[0]()
                t1 = time.thread_time_ns()
                f[1]()
                ns.append((t1 - t0) - (time.thread_time_ns() - t1))
            else:
                f()
                ns.append(time.thread_time_ns() - t0)
        return ns


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", required=True)
    ap.add_argument("--palette", required=True)
    ap.add_argument("--points", type=int, default=300)
    ap.add_argument("--window", type=int, default=21)
    ap.add_argument("--levels", type=int, default=4)
    ap.add_argument("--core", type=int, default=None)
    a = ap.parse_args()
    if a.core is not None:
        os.sched_setaffinity(0, {a.core})
    cv2.setNumThreads(1)
    cv2.setUseOptimized(True)
    peer = Peer(a)
    hello = {"opencv_version": cv2.__version__, "threads": cv2.getNumThreads(), "frames": len(peer.frames),
             "led_blobs_per_frame": peer.blobs, "corners_per_frame": peer.corners_found}
    print(json.dumps(hello), flush=True)
    gc.disable()
    for line in sys.stdin:
        if not line.strip():
            break
        r = json.loads(line)
        ns = peer.time(r["op"], int(r["frame"]), int(r["repeat"]), int(r.get("warmup", 1)))
        print(json.dumps({"ns": ns}), flush=True)


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Golden fixtures for the Rust Harris kernel (edge-agent/src/vision/odometry/corners.rs).

For each sample image this writes one small JSON file with
  * the cv2.cornerHarris response of the 8-bit grey image, sampled at the 200 strongest pixels
    plus a 16x12 grid that includes the image borders (and a grid for two other block sizes);
  * the cv2.goodFeaturesToTrack(useHarrisDetector=True) corners for the kernel's default
    parameters, for the same with a rectangular mask, and for a second parameter set.

Grey conversion: OpenCV's IMREAD_GRAYSCALE lets libpng/libjpeg convert, with their own weights,
so it is NOT used. The colour image is read with cv2.imread (BGR, 8-bit) and converted with the
integer formula Y = (9798 R + 19235 G + 3735 B + 16384) >> 15, which the Rust test reproduces from
the same PNG; the FNV-1a 64 hash of the grey bytes is stored so the test can check that both sides
see bit-identical images. (That formula is what cv2.cvtColor(BGR2GRAY) computes in OpenCV 5; the
file records whether the installed OpenCV agrees.) Grey PNGs give R = G = B, so Y = the grey value.

Usage (from the repository root): python3 tools/opencv/harris_fixtures.py [--data DIR] [--out DIR]
"""

import argparse
import json
import pathlib

import cv2
import numpy as np

IMAGES = ["rubberwhale1.png", "basketball1.png", "graf1.png"]
DEFAULT = dict(maxCorners=300, qualityLevel=0.01, minDistance=10.0, blockSize=3, gradientSize=3,
               useHarrisDetector=True, k=0.04)
ALT = dict(maxCorners=400, qualityLevel=0.05, minDistance=4.5, blockSize=5, gradientSize=3,
           useHarrisDetector=True, k=0.06)
EXTRA_BLOCKS = [(2, 0.05), (5, 0.06)]
TOP_N = 200
GRID = (16, 12)


def fnv1a64(data: bytes) -> str:
    h = 0xCBF29CE484222325
    for b in data:
        h = ((h ^ b) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return f"{h:016x}"


def to_gray(bgr: np.ndarray) -> np.ndarray:
    b, g, r = (bgr[:, :, i].astype(np.int64) for i in range(3))
    return ((r * 9798 + g * 19235 + b * 3735 + 16384) >> 15).astype(np.uint8)


def f32(v) -> float:
    """Shortest text that round-trips a float32."""
    return float(f"{float(np.float32(v)):.9g}")


def grid_pixels(w, h):
    xs = sorted({round(i * (w - 1) / (GRID[0] - 1)) for i in range(GRID[0])})
    ys = sorted({round(j * (h - 1) / (GRID[1] - 1)) for j in range(GRID[1])})
    return [(x, y) for y in ys for x in xs]


def harris(gray, block, k):
    return cv2.cornerHarris(gray, block, 3, k, borderType=cv2.BORDER_REFLECT_101)


def samples(resp, pixels):
    return [[int(x), int(y), f32(resp[y, x])] for (x, y) in pixels]


def top_pixels(resp, n):
    flat = resp.ravel()
    order = np.lexsort((-np.arange(flat.size), -flat))[:n]  # R desc, then later pixel first
    w = resp.shape[1]
    return [(int(i % w), int(i // w)) for i in order]


def gftt(gray, resp, params, mask=None):
    pts = cv2.goodFeaturesToTrack(gray, mask=mask, **params)
    pts = [] if pts is None else pts.reshape(-1, 2)
    return [[int(x), int(y), f32(resp[int(y), int(x)])] for x, y in pts]


def fixture(path: pathlib.Path) -> dict:
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise SystemExit(f"cannot read {path}")
    gray = to_gray(bgr)
    h, w = gray.shape
    resp = harris(gray, DEFAULT["blockSize"], DEFAULT["k"])
    resp_f32 = harris(gray.astype(np.float32), DEFAULT["blockSize"], DEFAULT["k"])
    big = np.abs(resp) > 1e-3 * np.abs(resp).max()
    ratio = float(np.median(resp_f32[big] / resp[big]))
    pix = list(dict.fromkeys(top_pixels(resp, TOP_N) + grid_pixels(w, h)))
    rect = [w // 4, h // 4, w // 2, (3 * h) // 4]  # x0, y0, x1, y1 (half-open) masked out
    mask = np.full((h, w), 255, np.uint8)
    mask[rect[1]:rect[3], rect[0]:rect[2]] = 0
    extra = []
    for block, k in EXTRA_BLOCKS:
        r = harris(gray, block, k)
        extra.append(dict(block_size=block, k=k, max=f32(r.max()),
                          samples=samples(r, list(dict.fromkeys(top_pixels(r, 20) + grid_pixels(w, h))))))
    resp_alt = harris(gray, ALT["blockSize"], ALT["k"])
    return {
        "generator": "tools/opencv/harris_fixtures.py",
        "opencv_version": cv2.__version__,
        "numpy_version": np.__version__,
        "image": path.name,
        "width": w,
        "height": h,
        "gray": {
            "conversion": "cv2.imread(IMREAD_COLOR); Y = (9798 R + 19235 G + 3735 B + 16384) >> 15",
            "fnv1a64": fnv1a64(gray.tobytes()),
            "equals_cvtColor_BGR2GRAY": bool((cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY) == gray).all()),
            "equals_IMREAD_GRAYSCALE": bool((cv2.imread(str(path), cv2.IMREAD_GRAYSCALE) == gray).all()),
        },
        "harris": {
            "call": "cv2.cornerHarris(gray_u8, blockSize, ksize=3, k, borderType=cv2.BORDER_REFLECT_101)",
            "block_size": DEFAULT["blockSize"], "ksize": 3, "k": DEFAULT["k"],
            "max": f32(resp.max()), "min": f32(resp.min()),
            "float32_input_over_u8_input": ratio,
            "samples_note": f"[x, y, R]: the {TOP_N} largest R (ties: later pixel first) then a {GRID[0]}x{GRID[1]} grid incl. borders",
            "samples": samples(resp, pix),
        },
        "extra_harris": extra,
        "gftt": {"params": DEFAULT, "corners_note": "[x, y, cornerHarris R at (x, y)], OpenCV's order",
                 "corners": gftt(gray, resp, DEFAULT)},
        "gftt_masked": {"params": DEFAULT, "mask_zero_rect": rect, "corners": gftt(gray, resp, DEFAULT, mask)},
        "gftt_alt": {"params": ALT, "corners": gftt(gray, resp_alt, ALT)},
    }


def main():
    root = pathlib.Path(__file__).resolve().parents[2]
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=pathlib.Path, default=root / "../shared/data",
                    help="shared data folder (default: ../shared/data from the repository root)")
    ap.add_argument("--out", type=pathlib.Path, default=root / "edge-agent/src/vision/odometry/testdata/opencv",
                    help="output folder (default: edge-agent/src/vision/odometry/testdata/opencv)")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    args.out.mkdir(parents=True, exist_ok=True)
    for name in IMAGES:
        fx = fixture(args.data / "opencv-samples" / name)
        text = json.dumps(fx, separators=(",", ":"))
        dst = args.out / (pathlib.Path(name).stem + "_harris.json")
        dst.write_text(text + "\n")
        print(f"{dst}: {len(text)} bytes, {len(fx['gftt']['corners'])} corners, "
              f"R max {fx['harris']['max']:.6g}, f32/u8 ratio {fx['harris']['float32_input_over_u8_input']:.6g}")


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Generate OpenCV pyramidal Lucas-Kanade fixtures for the Rust tracker's tests
(edge-agent/src/vision/odometry/flow/tests/opencv.rs).

For each image pair the first image's grey version gets 300 Shi-Tomasi corners
(goodFeaturesToTrack(grey, 300, 0.01, 7)), which are tracked into the second image with
calcOpticalFlowPyrLK(winSize=(21, 21), maxLevel=3, criteria=(COUNT|EPS, 30, 0.01), flags=0,
minEigThreshold=1e-4). Points, next points, status, err, parameters, cv2.__version__ and an
FNV-1a 64 checksum of each grey image are written to lk_<name>.json. The rubberwhale fixture also
stores checksums of each pyramid level (cv2.pyrDown) and its Scharr derivatives (cv2.Scharr, int16),
which the Rust pyramid must reproduce bit for bit.

Grey images: cv2.imread(IMREAD_COLOR), then OpenCV's documented integer BGR2GRAY formula
Y = (R*4899 + G*9617 + B*1868 + 8192) >> 14 evaluated in numpy, which the Rust test reproduces bit
for bit (the checksum is asserted there). cv2.cvtColor itself is not used for the fixtures: builds
with the IPP HAL (e.g. opencv-python 5.x) round differently for a few pixels per image (off by one
DN); the generator asserts that cvtColor differs by at most 1 DN and records how many pixels differ.

For graf1 -> graf3 the known homography H1to3p.xml gives the truth; the fixture also stores the
fraction of all points that OpenCV tracks to within TOL_PX of H*p, which the Rust test must match.

Usage (from the repository root):
    python3 tools/opencv/lk_fixtures.py [--data ../shared/data] [--out edge-agent/src/vision/odometry/testdata/opencv]
"""

import argparse
import json
import os

import cv2
import numpy as np

WIN = 21
MAX_LEVEL = 3
COUNT = 30
EPS = 0.01
MIN_EIG = 1e-4
GFTT = {"max_corners": 300, "quality_level": 0.01, "min_distance": 7}
TOL_PX = 1.0
PAIRS = [
    ("rubberwhale", "rubberwhale1.png", "rubberwhale2.png"),
    ("basketball", "basketball1.png", "basketball2.png"),
    ("graf", "graf1.png", "graf3.png"),
]


def fnv1a64(data: bytes) -> str:
    h = 0xCBF29CE484222325
    for b in data:
        h = ((h ^ b) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return f"{h:016x}"


def grey(path: str):
    """Grey image by the integer formula, and how many pixels cv2.cvtColor gives differently."""
    bgr = cv2.imread(path, cv2.IMREAD_COLOR)
    if bgr is None:
        raise SystemExit(f"cannot read {path}")
    b, g, r = (bgr[..., i].astype(np.int64) for i in range(3))
    y = ((r * 4899 + g * 9617 + b * 1868 + 8192) >> 14).astype(np.uint8)
    cv = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    diff = np.abs(cv.astype(np.int16) - y.astype(np.int16))
    assert diff.max() <= 1, f"{path}: cvtColor differs from the formula by {diff.max()} DN"
    return y, int((diff > 0).sum())


def homography(path: str) -> np.ndarray:
    fs = cv2.FileStorage(path, cv2.FILE_STORAGE_READ)
    h = fs.getFirstTopLevelNode().mat()
    fs.release()
    return np.asarray(h, dtype=np.float64)


def track(prev: np.ndarray, nxt: np.ndarray):
    pts = cv2.goodFeaturesToTrack(prev, GFTT["max_corners"], GFTT["quality_level"],
                                  GFTT["min_distance"])
    pts = pts.reshape(-1, 1, 2).astype(np.float32)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, COUNT, EPS)
    nxt_pts, status, err = cv2.calcOpticalFlowPyrLK(
        prev, nxt, pts, None, winSize=(WIN, WIN), maxLevel=MAX_LEVEL, criteria=crit,
        flags=0, minEigThreshold=MIN_EIG)
    return pts.reshape(-1, 2), nxt_pts.reshape(-1, 2), status.reshape(-1), err.reshape(-1)


def pyramid_checksums(img: np.ndarray) -> list:
    """FNV-1a 64 of each pyrDown level and its Scharr derivatives (int16, little-endian)."""
    out = []
    for _ in range(MAX_LEVEL + 1):
        dx = cv2.Scharr(img, cv2.CV_16S, 1, 0, borderType=cv2.BORDER_REFLECT_101)
        dy = cv2.Scharr(img, cv2.CV_16S, 0, 1, borderType=cv2.BORDER_REFLECT_101)
        out.append({"width": int(img.shape[1]), "height": int(img.shape[0]),
                    "image_fnv1a64": fnv1a64(img.tobytes()),
                    "dx_fnv1a64": fnv1a64(dx.astype("<i2").tobytes()),
                    "dy_fnv1a64": fnv1a64(dy.astype("<i2").tobytes())})
        img = cv2.pyrDown(img, borderType=cv2.BORDER_REFLECT_101)
    return out


def r4(a) -> list:
    return [round(float(v), 4) for v in a]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default="../shared/data", help="shared data folder")
    ap.add_argument("--out", default="edge-agent/src/vision/odometry/testdata/opencv")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    os.makedirs(args.out, exist_ok=True)
    samples = os.path.join(args.data, "opencv-samples")
    for name, a, b in PAIRS:
        (prev, prev_cvt), (nxt, next_cvt) = (grey(os.path.join(samples, a)),
                                              grey(os.path.join(samples, b)))
        pts, nxt_pts, status, err = track(prev, nxt)
        fixture = {
            "generator": "tools/opencv/lk_fixtures.py",
            "opencv_version": cv2.__version__,
            "prev": f"opencv-samples/{a}",
            "next": f"opencv-samples/{b}",
            "width": int(prev.shape[1]),
            "height": int(prev.shape[0]),
            "prev_grey_fnv1a64": fnv1a64(prev.tobytes()),
            "next_grey_fnv1a64": fnv1a64(nxt.tobytes()),
            "cvtcolor_pixels_off_by_one": [prev_cvt, next_cvt],
            "params": {"win_size": WIN, "max_level": MAX_LEVEL, "criteria_count": COUNT,
                       "criteria_eps": EPS, "min_eig_threshold": MIN_EIG, "flags": 0,
                       "good_features": GFTT},
            "points": [r4(p) for p in pts],
            "next_points": [r4(p) for p in nxt_pts],
            "status": [int(s) for s in status],
            "err": r4(err),
        }
        if name == "rubberwhale":
            fixture["prev_pyramid"] = pyramid_checksums(prev)
        if name == "graf":
            h = homography(os.path.join(samples, "H1to3p.xml"))
            proj = cv2.perspectiveTransform(pts.reshape(-1, 1, 2).astype(np.float64), h)
            dist = np.linalg.norm(proj.reshape(-1, 2) - nxt_pts.astype(np.float64), axis=1)
            good = (status == 1) & (dist < TOL_PX)
            fixture["homography_tol_px"] = TOL_PX
            fixture["opencv_fraction_within_tol"] = round(float(good.mean()), 4)
        path = os.path.join(args.out, f"lk_{name}.json")
        with open(path, "w") as f:
            json.dump(fixture, f, separators=(",", ":"))
            f.write("\n")
        print(f"{path}: {len(pts)} points, {int(status.sum())} tracked"
              + (f", {fixture['opencv_fraction_within_tol']:.3f} within {TOL_PX} px of H*p"
                 if name == "graf" else ""))


if __name__ == "__main__":
    main()

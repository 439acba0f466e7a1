"""The OpenCV peer of the real-frame place benchmark: ORB (500 features) on every reference and
query frame, each query matched against every reference by brute force (Hamming) with Lowe's
ratio test (0.75); the reference with most good matches is the answer, none when no match passes.
Single-threaded. Prints one JSON object: the answer per query and median times (ms)."""

import json
import sys
import time
from pathlib import Path

import cv2

RATIO = 0.75


def frames(folder):
    return sorted(p for p in Path(folder).iterdir() if p.suffix.lower() in (".jpg", ".jpeg", ".png"))


def main(ref_dir, query_dir):
    cv2.setNumThreads(1)
    orb = cv2.ORB_create(nfeatures=500)
    matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
    feature_ms = []

    def describe(path):
        img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        t0 = time.perf_counter()
        _, des = orb.detectAndCompute(img, None)
        feature_ms.append(1e3 * (time.perf_counter() - t0))
        return des

    refs = [describe(p) for p in frames(ref_dir)]
    best, query_ms, per_frame = [], [], []
    for path in frames(query_dir):
        des = describe(path)
        per_frame.append(0 if des is None else len(des))
        t0 = time.perf_counter()
        votes = []
        for r in refs:
            good = 0
            if des is not None and r is not None and len(r) >= 2:
                for pair in matcher.knnMatch(des, r, k=2):
                    if len(pair) == 2 and pair[0].distance < RATIO * pair[1].distance:
                        good += 1
            votes.append(good)
        query_ms.append(1e3 * (time.perf_counter() - t0))
        top = max(range(len(votes)), key=lambda i: votes[i]) if votes else -1
        best.append(top if top >= 0 and votes[top] > 0 else -1)
    median = lambda v: sorted(v)[len(v) // 2] if v else 0.0
    print(json.dumps({
        "opencv_version": cv2.__version__,
        "best": best,
        "features_per_frame": median(per_frame),
        "feature_ms": median(feature_ms),
        "query_ms": median(query_ms),
    }))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])

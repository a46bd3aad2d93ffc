#!/usr/bin/env python3
"""The best tip detector a user could write with OpenCV, measured on our renders.

Usage: opencv_baseline.py DIR   (DIR from `cargo run -p tcpcal-vision --release --example
export_renders -- DIR`: PGM renders plus truth.json).

Method: Otsu threshold, external contours, the largest contour touching the border is the
tool; its tip is the contour point farthest from the border contact's centroid. Near the tip
the contour is split into the two flanks (points within 3..L px of the tip along the contour,
L = 1/3 of the contour length up to 300 px), each fitted with cv2.fitLine (DIST_HUBER), and
the tip is their intersection; when the lines are (nearly) parallel (flat ends), the tip is
the farthest contour point. Prints per family: mean / max error px and ms/image.
Needs: opencv-python-headless, numpy.
"""

import json
import os
import sys
import time

import cv2
import numpy as np


def detect(gray):
    _, binary = cv2.threshold(gray, 0, 255, cv2.THRESH_BINARY_INV + cv2.THRESH_OTSU)
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    h, w = gray.shape
    best = None
    for c in contours:
        pts = c[:, 0, :]
        on_border = (pts[:, 0] <= 0) | (pts[:, 1] <= 0) | (pts[:, 0] >= w - 1) | (pts[:, 1] >= h - 1)
        if on_border.any() and (best is None or len(c) > len(best[0])):
            best = (pts, on_border)
    if best is None:
        return None
    pts, on_border = best
    contact = pts[on_border].mean(axis=0)
    d2 = ((pts - contact) ** 2).sum(axis=1)
    k = int(np.argmax(d2))
    n = len(pts)
    span = int(min(300, n // 3))
    lo, hi = 3, max(span, 8)
    a = np.array([pts[(k - i) % n] for i in range(lo, hi)], dtype=np.float32)
    b = np.array([pts[(k + i) % n] for i in range(lo, hi)], dtype=np.float32)
    # Pixel centres: contour points are integer pixel indices, centre at +0.5.
    la = cv2.fitLine(a + 0.5, cv2.DIST_HUBER, 0, 0.01, 0.01).ravel()
    lb = cv2.fitLine(b + 0.5, cv2.DIST_HUBER, 0, 0.01, 0.01).ravel()
    (vx1, vy1, x1, y1), (vx2, vy2, x2, y2) = la, lb
    det = vx1 * (-vy2) - vy1 * (-vx2)
    if abs(det) < 0.05:
        return float(pts[k][0]) + 0.5, float(pts[k][1]) + 0.5
    t = ((x2 - x1) * (-vy2) - (y2 - y1) * (-vx2)) / det
    return float(x1 + t * vx1), float(y1 + t * vy1)


def main():
    if len(sys.argv) < 2:
        print(__doc__)
        return 2
    d = sys.argv[1]
    cv2.setNumThreads(1)
    truth = json.load(open(os.path.join(d, "truth.json")))
    fams = {}
    for rec in truth:
        img = cv2.imread(os.path.join(d, rec["file"]), cv2.IMREAD_GRAYSCALE)
        t0 = time.perf_counter()
        for _ in range(3):
            tip = detect(img)
        ms = (time.perf_counter() - t0) * 1000.0 / 3
        f = fams.setdefault(rec["family"], {"err": [], "ms": [], "fail": 0})
        f["ms"].append(ms)
        if tip is None:
            f["fail"] += 1
        else:
            f["err"].append(float(np.hypot(tip[0] - rec["u"], tip[1] - rec["v"])))
    print(f"opencv {cv2.__version__}, threads {cv2.getNumThreads()}")
    print("family   n  cv_mean_px  cv_median_px  cv_max_px  within_1px  cv_ms  failures")
    for name, f in fams.items():
        e = f["err"] or [float("nan")]
        near = sum(1 for x in f["err"] if x <= 1.0)
        print(f"{name:8} {len(f['ms']):2} {np.mean(e):10.4f} {np.median(e):12.4f} {np.max(e):10.4f} {near:6}/{len(f['ms']):<4} {np.mean(f['ms']):6.2f}  {f['fail']}")
    all_ms = [m for f in fams.values() for m in f["ms"]]
    print(f"opencv flank fit: {np.mean(all_ms):.2f} ms/image ({len(all_ms)} images)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""OpenCV's usual line detection on the detection benchmark frame, for comparison: Canny, then
HoughLinesP at 1 px and 0.1 degree resolution, 2 threads. The frame is the 12 MP street view that
`examples/detect_timing.rs` renders; write it first:

    SAVE=/tmp/street12mp.png cargo run --release --example detect_timing
    python3 benches/opencv_detect_baseline.py /tmp/street12mp.png
"""
import sys
import time

import cv2
import numpy as np

cv2.setNumThreads(2)
img = cv2.imread(sys.argv[1] if len(sys.argv) > 1 else "/tmp/street12mp.png", cv2.IMREAD_GRAYSCALE)
runs = []
for _ in range(5):
    t0 = time.perf_counter()
    edges = cv2.Canny(img, 50, 150)
    t1 = time.perf_counter()
    lines = cv2.HoughLinesP(edges, 1, np.pi / 1800, 100, minLineLength=200, maxLineGap=5)
    t2 = time.perf_counter()
    runs.append((t1 - t0, t2 - t1))
tot = sorted(a + b for a, b in runs)
print(
    f"opencv {cv2.__version__} threads {cv2.getNumThreads()} on {img.shape[1]}x{img.shape[0]}: "
    f"Canny {min(r[0] for r in runs) * 1e3:.1f} ms, HoughLinesP {min(r[1] for r in runs) * 1e3:.1f} ms, "
    f"total median {tot[len(tot) // 2] * 1e3:.1f} ms ({0 if lines is None else len(lines)} segments)"
)

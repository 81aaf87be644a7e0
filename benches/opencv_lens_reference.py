#!/usr/bin/env python3
"""Writes tests/data/opencv_lens_reference.json: for a wide lens of each distortion model, the raw
pixels OpenCV's projectPoints (radtan, 4/5/8 coefficients) and fisheye.projectPoints (equidistant)
give for the rays of a grid of output pixels of a tilted levelling, which `tests/warp.rs`
(`the_warp_sources_agree_with_opencv_for_every_model`) compares with the warp's source coordinates
on the CPU and the GPU. Rerun after changing a case: `python3 benches/opencv_lens_reference.py`.
"""
import json
import math
import os

import cv2
import numpy as np

W, H = 640, 480
STEP = 12  # output pixels between grid points

CASES = [
    # name, fx, fy, cx, cy, model, coefficients
    ("radtan4", 480.0, 480.5, 321.5, 238.25, "radtan", [-0.28, 0.09, 0.0012, -0.0008]),
    ("radtan5_left_yml", 536.07343317891571, 536.01634142171145, 342.37047325936447,
     235.53687503804318, "radtan",
     [-0.26509009, -0.046744420000000002, 0.00183303, -0.00031469000000000001, 0.25231619999999999]),
    ("radtan8", 480.0, 480.5, 321.5, 238.25, "radtan",
     [2.1, 0.45, 0.0011, -0.0007, 0.012, 2.45, 1.05, 0.06]),
    ("equidistant", 300.0, 300.2, 320.5, 239.5, "equidistant", [-0.013, 0.021, -0.011, 0.0023]),
]


def rotation(theta_deg, phi_deg):
    t, p = math.radians(theta_deg), math.radians(phi_deg)
    rx = np.array([[1, 0, 0], [0, math.cos(t), -math.sin(t)], [0, math.sin(t), math.cos(t)]])
    rz = np.array([[math.cos(p), -math.sin(p), 0], [math.sin(p), math.cos(p), 0], [0, 0, 1]])
    return rz @ rx


def main():
    out = []
    for name, fx, fy, cx, cy, model, coef in CASES:
        k = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
        # A levelling of a view pitched 6 and rolled 4 degrees: H12 = K R K^-1 (undistorted input
        # pixel -> output pixel).
        r = rotation(6.0, 4.0)
        h12 = k @ r @ np.linalg.inv(k)
        hinv = np.linalg.inv(h12)
        pts, rays = [], []
        for y in range(0, H, STEP):
            for x in range(0, W, STEP):
                q = hinv @ np.array([x, y, 1.0])
                if q[2] <= 0:
                    continue
                u = q[:2] / q[2]
                ray = np.array([(u[0] - cx) / fx, (u[1] - cy) / fy, 1.0])
                pts.append((x, y))
                rays.append(ray)
        rays = np.array(rays, dtype=np.float64).reshape(-1, 1, 3)
        if model == "equidistant":
            proj, _ = cv2.fisheye.projectPoints(rays, np.zeros(3), np.zeros(3), k, np.array(coef))
        else:
            proj, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), k, np.array(coef))
        proj = proj.reshape(-1, 2)
        samples = []
        for (x, y), s in zip(pts, proj):
            # Only sources inside the image (and comfortably inside the model's domain).
            if 0.01 <= s[0] <= W - 1.01 and 0.01 <= s[1] <= H - 1.01:
                samples.append([x, y, round(float(s[0]), 7), round(float(s[1]), 7)])
        out.append({
            "name": name,
            "camera": {"width": W, "height": H, "fx": fx, "fy": fy, "cx": cx, "cy": cy,
                       "distortion": {"model": model, "coefficients": coef}},
            "H": h12.tolist(),
            "samples": samples,
        })
        print(f"{name}: {len(samples)} samples")
    path = os.path.join(os.path.dirname(__file__), "..", "tests", "data", "opencv_lens_reference.json")
    with open(path, "w") as f:
        json.dump({"opencv": cv2.__version__, "cases": out}, f)
        f.write("\n")


if __name__ == "__main__":
    main()

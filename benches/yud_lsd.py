#!/usr/bin/env python3
"""OpenCV LSD baseline on the York Urban training half, scored like `examples/yud_eval.rs`.

usage: yud_lsd.py [YUD_DIR]   (default: $PLUMBLINE_YUD_DIR or ../shared/data/yud-train beside the crate)

The folder's README.md defines the scoring: LSD segments of at least MIN_LEN_PX; a labelled vertical
segment (>= MIN_LABEL_PX) is found when a segment has both endpoints within LINE_TOL_PX of its line and
overlaps at least half of the shorter; a segment is plumb when its interpretation plane
(n = K^-1 p1 x K^-1 p2) contains up_cam within PLANE_TOL_DEG. Reported for all LSD segments, for the
near-vertical ones (within BAND_DEG of the image vertical) and after a true-vertical filter (the plumb
ones: an oracle that uses the ground truth). VERBOSE=1 prints a row per photo.
"""
import json
import os
import sys

import cv2
import numpy as np

MIN_LEN_PX = 30.0
MIN_LABEL_PX = 40.0
LINE_TOL_PX = float(os.environ.get("LINE_TOL_PX", "2"))  # the README's 2 px; override for a sensitivity check
PLANE_TOL_DEG = 1.0
BAND_DEG = 20.0


def lengths(segs):
    return np.hypot(segs[:, 2] - segs[:, 0], segs[:, 3] - segs[:, 1])


def matches(l, d):
    length = np.hypot(l[2] - l[0], l[3] - l[1])
    u = np.array([l[2] - l[0], l[3] - l[1]]) / length
    a = np.array(l[:2])
    p, q = np.array(d[:2]) - a, np.array(d[2:]) - a
    if max(abs(p[0] * u[1] - p[1] * u[0]), abs(q[0] * u[1] - q[1] * u[0])) > LINE_TOL_PX:
        return False
    t0, t1 = sorted((p @ u, q @ u))
    overlap = min(t1, length) - max(t0, 0.0)
    return overlap >= 0.5 * min(length, np.hypot(*(q - p)))


def plane_deg(k_inv, up, segs):
    ones = np.ones((len(segs), 1))
    m1 = np.hstack([segs[:, :2], ones]) @ k_inv.T
    m2 = np.hstack([segs[:, 2:], ones]) @ k_inv.T
    n = np.cross(m1, m2)
    return np.degrees(np.arcsin(np.clip(np.abs(n @ up) / np.linalg.norm(n, axis=1), 0, 1)))


def score(labels, segs, k_inv, up):
    long = [l for l in labels if np.hypot(l[2] - l[0], l[3] - l[1]) >= MIN_LABEL_PX]
    found = sum(any(matches(l, d) for d in segs) for l in long)
    plumb = int((plane_deg(k_inv, up, segs) <= PLANE_TOL_DEG).sum()) if len(segs) else 0
    return np.array([len(long), found, len(segs), plumb])


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    default = os.environ.get("PLUMBLINE_YUD_DIR", os.path.join(here, "..", "..", "shared", "data", "yud-train"))
    root = sys.argv[1] if len(sys.argv) > 1 else default
    verbose = os.environ.get("VERBOSE", "0") != "0"
    data = json.load(open(os.path.join(root, "yud.json")))
    k_inv = np.linalg.inv(np.array(data["K"], dtype=float))
    lsd = cv2.createLineSegmentDetector()
    totals = {name: np.zeros(4, dtype=int) for name in ("all", "near-vertical", "true-vertical")}
    for im in data["images"]:
        gray = cv2.imread(os.path.join(root, "images", im["name"] + ".jpg"), cv2.IMREAD_GRAYSCALE)
        raw = lsd.detect(gray)[0]
        segs = (raw.reshape(-1, 4) if raw is not None else np.zeros((0, 4))).astype(float)
        segs = segs[lengths(segs) >= MIN_LEN_PX]
        up = np.array(im["up_cam"], dtype=float)
        up /= np.linalg.norm(up)
        tilt = np.degrees(np.arctan2(np.abs(segs[:, 2] - segs[:, 0]), np.abs(segs[:, 3] - segs[:, 1])))
        sets = {
            "all": segs,
            "near-vertical": segs[tilt <= BAND_DEG],
            "true-vertical": segs[plane_deg(k_inv, up, segs) <= PLANE_TOL_DEG] if len(segs) else segs,
        }
        row = []
        for name, s in sets.items():
            sc = score(im["vertical_segments"], s, k_inv, up)
            totals[name] += sc
            row.append(f"{sc[2]:5} {sc[1] / max(sc[0], 1):6.3f} {sc[3] / max(sc[2], 1):6.3f}")
        if verbose:
            print(f"{im['name']:10} {len(im['vertical_segments']):6} | " + " | ".join(row))
    n = totals["all"][0]
    print(f"{len(data['images'])} photos, {n} labelled vertical segments >= {MIN_LABEL_PX:.0f} px; "
          f"OpenCV {cv2.__version__} LSD, segments >= {MIN_LEN_PX:.0f} px")
    for name, (labels, found, segs, plumb) in totals.items():
        print(f"LSD ({name}){' ' * (15 - len(name))} recall {found / max(labels, 1):.3f} ({found}/{labels})  "
              f"precision {plumb / max(segs, 1):.3f} ({plumb}/{segs})  segments {segs}")


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Compares plumbline's plumb-line detection with OpenCV's LSD on a real photo (no ground truth).

usage: lsd_compare.py IMAGE OBSERVATIONS.json MIN_LENGTH_PX [BAND_DEG]

Both detectors' near-vertical segments (within BAND_DEG of the image vertical, at least MIN_LENGTH_PX
long) are scored against the scene's vertical vanishing point, estimated by RANSAC from the union of
both sets: a segment is "plumb-consistent" when both endpoints lie within TOL_PX of the line from its
midpoint to that point. Reported per detector: segments, plumb-consistent segments and their total
length, precision (consistent / all), and how much of the other detector's consistent length it
covers (within COVER_PX, overlapping). The image is assumed free of lens distortion.
"""
import json
import sys

import cv2
import numpy as np

TOL_PX = 1.5
COVER_PX = 2.0


def near_vertical(segs, min_len, band):
    out = []
    for x1, y1, x2, y2 in segs:
        dx, dy = x2 - x1, y2 - y1
        length = np.hypot(dx, dy)
        if length >= min_len and abs(np.degrees(np.arctan2(abs(dx), abs(dy)))) <= band:
            out.append((x1, y1, x2, y2))
    return np.array(out, dtype=float).reshape(-1, 4)


def residual(seg, v):
    a, b = seg[:2], seg[2:]
    m = np.append((a + b) / 2, 1.0)
    line = np.cross(m, v)
    n = np.hypot(line[0], line[1])
    if n == 0:
        return 0.0
    return max(abs(line @ np.append(a, 1)), abs(line @ np.append(b, 1))) / n


def hom(seg):
    return np.cross(np.append(seg[:2], 1.0), np.append(seg[2:], 1.0))


def ransac_vp(segs):
    rng = np.random.default_rng(1)
    best, best_score = None, -1
    lengths = np.hypot(segs[:, 2] - segs[:, 0], segs[:, 3] - segs[:, 1])
    for _ in range(3000):
        i, j = rng.choice(len(segs), 2, replace=False)
        v = np.cross(hom(segs[i]), hom(segs[j]))
        if not np.all(np.isfinite(v)) or np.linalg.norm(v) == 0:
            continue
        score = sum(l for s, l in zip(segs, lengths) if residual(s, v) <= TOL_PX)
        if score > best_score:
            best, best_score = v, score
    return best


def covered(segs, other):
    """Length of `other` covered by segments of `segs`."""
    total = 0.0
    for o in other:
        a, b = o[:2], o[2:]
        d = (b - a) / np.linalg.norm(b - a)
        spans = []
        for s in segs:
            p, q = s[:2], s[2:]
            perp = lambda x: abs((x - a)[0] * d[1] - (x - a)[1] * d[0])
            if max(perp(p), perp(q)) > COVER_PX:
                continue
            t0, t1 = sorted(((p - a) @ d, (q - a) @ d))
            t0, t1 = max(t0, 0.0), min(t1, np.linalg.norm(b - a))
            if t1 > t0:
                spans.append((t0, t1))
        spans.sort()
        end = -1e9
        for t0, t1 in spans:
            t0 = max(t0, end)
            if t1 > t0:
                total += t1 - t0
            end = max(end, t1)
    return total


def main():
    image, obs_path, min_len = sys.argv[1], sys.argv[2], float(sys.argv[3])
    band = float(sys.argv[4]) if len(sys.argv) > 4 else 20.0
    gray = cv2.imread(image, cv2.IMREAD_GRAYSCALE)
    lsd = cv2.createLineSegmentDetector()
    raw = lsd.detect(gray)[0]
    lsd_segs = near_vertical(raw.reshape(-1, 4) if raw is not None else [], min_len, band)
    obs = json.load(open(obs_path))["images"][0]
    ours_all = np.array(obs["lines"] + obs.get("rejected_lines", []), dtype=float).reshape(-1, 4)
    ours = near_vertical(ours_all, min_len, band)
    v = ransac_vp(np.vstack([lsd_segs, ours]))
    rows = {}
    for name, segs in (("LSD", lsd_segs), ("plumbline", ours)):
        ok = np.array([residual(s, v) <= TOL_PX for s in segs], dtype=bool)
        lengths = np.hypot(segs[:, 2] - segs[:, 0], segs[:, 3] - segs[:, 1])
        rows[name] = (segs, ok, lengths)
    for name, other in (("LSD", "plumbline"), ("plumbline", "LSD")):
        segs, ok, lengths = rows[name]
        osegs, ook, olengths = rows[other]
        cover = covered(segs, osegs[ook]) / max(olengths[ook].sum(), 1e-9)
        print(
            f"{name:10} segments {len(segs):4}  plumb-consistent {ok.sum():4} "
            f"({lengths[ok].sum():7.0f} px)  precision {ok.mean() if len(ok) else 0:.3f}  "
            f"covers {cover:.3f} of {other}'s consistent length"
        )
    # plumbline's own kept lines only
    kept = near_vertical(np.array(obs["lines"], dtype=float).reshape(-1, 4), min_len, band)
    ok = np.array([residual(s, v) <= TOL_PX for s in kept], dtype=bool)
    klen = np.hypot(kept[:, 2] - kept[:, 0], kept[:, 3] - kept[:, 1])
    lsd_segs, lsd_ok, lsd_len = rows["LSD"]
    cover = covered(kept[ok], lsd_segs[lsd_ok]) / max(lsd_len[lsd_ok].sum(), 1e-9)
    print(
        f"plumbline kept lines only: {len(kept)}, plumb-consistent {ok.sum()} ({klen[ok].sum():.0f} px, "
        f"precision {ok.mean() if len(ok) else 0:.3f}), covering {cover:.3f} of LSD's consistent length"
    )


if __name__ == "__main__":
    main()

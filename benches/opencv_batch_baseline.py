"""OpenCV's batch levelling of 12 MP frames, the baseline of `plumbline correct` on a folder (issue 14).

What an OpenCV user writes to level a folder of tilted frames from System 1's camera (4090 x 3072 RGB8,
division distortion lambda = -0.0994): undistortion maps computed once (the division model's map, in
CV_16SC2 fixed point), then per frame `imread`, `remap`, `warpPerspective` (bilinear, the levelling
homography of Table 3a's third reading) and `imwrite`, one frame after the other, on 2 threads
(`cv2.setNumThreads(2)`). It prints the whole-process wall time and the median per-frame decode, remap,
warpPerspective, encode and write times.

    python3 benches/opencv_batch_baseline.py --make DIR [--frames 6]
        writes DIR/ppm/frameNNN.ppm and DIR/jpg/frameNNN.jpg (the same frames; JPEG quality 95, 4:2:0),
        DIR/ppm/readings.csv and DIR/jpg/readings.csv (every frame's reading, each naming its own
        files), DIR/camera.json and DIR/calib.json for plumbline.
    python3 benches/opencv_batch_baseline.py --run DIR --format ppm|jpg [--out OUTDIR]
        the OpenCV batch on DIR/FORMAT/ into OUTDIR (default DIR/out-opencv-FORMAT), same format out.
    python3 benches/opencv_batch_baseline.py --compare DIR --format ppm|jpg --plumbline BIN [--repeat 3]
        runs the OpenCV batch and `BIN correct --backend cpu ...` on the same files alternately, each as its
        own process, and prints both wall times, their ratio and each one's peak RSS.

The plumbline command it runs (and that can be run by hand) is
    BIN correct --backend cpu --camera DIR/camera.json --calib DIR/calib.json \\
        --readings DIR/FORMAT/readings.csv --input DIR/FORMAT --output DIR/out-plumbline-FORMAT
Needs numpy and opencv-python(-headless). JPEG output is --jpeg-quality 75 and --jpeg-sampling 444 by default,
what plumbline writes (OpenCV's own default is 95 and 4:2:0); `plumbline` writes each file through a synced
temporary, so --fsync makes OpenCV do the same.
"""
import argparse
import json
import os
import resource
import subprocess
import sys
import time

T_START = time.perf_counter()

import cv2  # noqa: E402
import numpy as np  # noqa: E402

W, H = 4090, 3072
FX, FY, CX, CY = 6428.2619, 6425.1360, 2061.0438, 1546.1847
LAMBDA = -0.0994
# System 1's mount (src/synth.rs `system1_r_ic`, before orthonormalisation; plumbline orthonormalises it).
R_IC = [[0.9996, -0.0014, 0.0297], [-0.0296, 0.0127, 0.9995], [-0.0017, -0.9999, 0.0127]]
# Table 3a's third reading (theta, phi), the one every generated frame carries.
READING = ("-5°36'24\"", "-6°37'34\"")
# Undistorted input pixel -> output pixel for that reading with this camera and mount, as plumbline
# writes it (`correct --tilt "-5°36'24\",-6°37'34\"" ... --homography-out H.json`); --homography takes
# such a file instead.
H_READING = [[0.9920634650429644, -0.13028826076831126, 206.26215337259805],
             [0.09345396756666847, 0.9644412768119454, 532.822106065784],
             [-1.5866079244196774e-6, -0.000016373731498726613, 1.0229852984192525]]
INPUT_JPEG_QUALITY = 95
SEED = 14


def frame(index):
    """A 12 MP RGB8 frame that codes like a photo: smooth shading, vertical edges (facade-like bands),
    a few horizontal ones, and sensor noise (sigma 3); `index` shifts the pattern so frames differ."""
    rng = np.random.default_rng(SEED + index)
    y, x = np.mgrid[0:H, 0:W].astype(np.float32)
    x += 37.0 * index
    shade = 0.5 + 0.25 * np.sin(x / 410.0) * np.cos(y / 290.0)
    bands = ((x // 173).astype(np.int32) * 97 + (y // 611).astype(np.int32) * 31) % 7 / 7.0
    img = np.empty((H, W, 3), np.float32)
    for c, (a, b) in enumerate([(150, 70), (120, 90), (90, 110)]):
        img[..., c] = a * shade + b * bands + 20.0 * np.sin(x / (60.0 + 15 * c))
    img += rng.normal(0.0, 3.0, size=img.shape).astype(np.float32)
    return np.clip(img, 0, 255).astype(np.uint8)


def make(root, frames):
    for fmt in ("ppm", "jpg"):
        os.makedirs(os.path.join(root, fmt), exist_ok=True)
    names = [f"frame{i:03d}" for i in range(frames)]
    for i, name in enumerate(names):
        bgr = cv2.cvtColor(frame(i), cv2.COLOR_RGB2BGR)
        cv2.imwrite(os.path.join(root, "ppm", name + ".ppm"), bgr)
        cv2.imwrite(os.path.join(root, "jpg", name + ".jpg"), bgr,
                    [cv2.IMWRITE_JPEG_QUALITY, INPUT_JPEG_QUALITY])
    for fmt in ("ppm", "jpg"):
        with open(os.path.join(root, fmt, "readings.csv"), "w", encoding="utf-8") as f:
            f.write("image,theta,phi\n")
            for name in names:
                f.write(f"{name}.{fmt},{READING[0]},{READING[1]}\n")
    camera = {"width": W, "height": H, "fx": FX, "fy": FY, "cx": CX, "cy": CY,
              "distortion": {"model": "division", "lambda": LAMBDA}}
    with open(os.path.join(root, "camera.json"), "w", encoding="utf-8") as f:
        json.dump(camera, f, indent=2)
    with open(os.path.join(root, "calib.json"), "w", encoding="utf-8") as f:
        json.dump({"R_ic": R_IC}, f, indent=2)
    print(f"wrote {frames} frames of {W}x{H} RGB8 to {root}/ppm and {root}/jpg (JPEG quality "
          f"{INPUT_JPEG_QUALITY}), readings.csv in each, camera.json and calib.json")


def undistortion_maps():
    """For each undistorted pixel, the distorted source pixel (the division model's closed form)."""
    xs, ys = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
    nx = (xs - CX) / FX
    ny = (ys - CY) / FY
    k = 2.0 / (1.0 + np.sqrt(1.0 - 4.0 * LAMBDA * (nx * nx + ny * ny)))
    mx = nx * k * FX + CX
    my = ny * k * FY + CY
    return cv2.convertMaps(mx, my, cv2.CV_16SC2)


def run(root, fmt, out, threads, quality, sampling, homography, fsync):
    cv2.setNumThreads(threads)
    src = os.path.join(root, fmt)
    os.makedirs(out, exist_ok=True)
    hm = np.array(H_READING, dtype=np.float64)
    if homography:
        with open(homography, encoding="utf-8") as f:
            hm = np.array(json.load(f)["H"], dtype=np.float64)
    t0 = time.perf_counter()
    m1, m2 = undistortion_maps()
    t_maps = time.perf_counter() - t0
    factor = {"444": cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444, "420": cv2.IMWRITE_JPEG_SAMPLING_FACTOR_420}
    params = ([cv2.IMWRITE_JPEG_QUALITY, quality, cv2.IMWRITE_JPEG_SAMPLING_FACTOR, factor[sampling]]
              if fmt == "jpg" else [])
    names = sorted(n for n in os.listdir(src) if n.endswith("." + fmt))
    stages = {"decode": [], "remap": [], "warpPerspective": [], "encode": [], "write": []}
    t_loop = time.perf_counter()
    for name in names:
        t = [time.perf_counter()]
        img = cv2.imread(os.path.join(src, name), cv2.IMREAD_UNCHANGED)
        if img is None:
            sys.exit(f"{name}: cannot decode")
        t.append(time.perf_counter())
        und = cv2.remap(img, m1, m2, cv2.INTER_LINEAR)
        t.append(time.perf_counter())
        lev = cv2.warpPerspective(und, hm, (W, H), flags=cv2.INTER_LINEAR)
        t.append(time.perf_counter())
        ok, buf = cv2.imencode("." + fmt, lev, params)
        if not ok:
            sys.exit(f"{name}: cannot encode")
        t.append(time.perf_counter())
        with open(os.path.join(out, name), "wb") as f:
            f.write(buf)
            if fsync:
                f.flush()
                os.fsync(f.fileno())
        t.append(time.perf_counter())
        for k, key in enumerate(stages):
            stages[key].append(t[k + 1] - t[k])
    end = time.perf_counter()
    median = {k: sorted(v)[len(v) // 2] * 1e3 for k, v in stages.items()}
    print(f"opencv {cv2.__version__}, {cv2.getNumThreads()} threads, {len(names)} frames {fmt} in and out: "
          f"whole process {end - T_START:.2f} s (import {t0 - T_START:.2f} s, maps {t_maps:.2f} s, frames "
          f"{end - t_loop:.2f} s, {(end - t_loop) / max(len(names), 1) * 1e3:.0f} ms per frame)")
    print("median per frame: " + ", ".join(f"{k} {v:.1f} ms" for k, v in median.items()))


def timed(cmd):
    """Runs `cmd`; returns (wall seconds, peak RSS in MB, stdout)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    text = proc.stdout.read().decode(errors="replace")
    proc.stdout.close()
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{text}")
    return wall, usage.ru_maxrss / 1024.0, text


def compare(root, fmt, plumbline, repeat, threads, quality, sampling, fsync):
    ocv = [sys.executable, os.path.abspath(__file__), "--run", root, "--format", fmt,
           "--out", os.path.join(root, f"out-opencv-{fmt}"), "--threads", str(threads),
           "--jpeg-quality", str(quality), "--jpeg-sampling", sampling] + (["--fsync"] if fsync else [])
    pl = [plumbline, "correct", "--backend", "cpu", "--camera", os.path.join(root, "camera.json"),
          "--calib", os.path.join(root, "calib.json"),
          "--readings", os.path.join(root, fmt, "readings.csv"),
          "--input", os.path.join(root, fmt), "--output", os.path.join(root, f"out-plumbline-{fmt}")]
    print("plumbline: " + " ".join(pl))
    results = {"opencv": [], "plumbline": []}
    for r in range(repeat):
        for name, cmd in (("opencv", ocv), ("plumbline", pl)):
            wall, rss, text = timed(cmd)
            results[name].append((wall, rss))
            print(f"run {r + 1} {name}: {wall:.2f} s, peak RSS {rss:.0f} MB")
            if name == "opencv" and r == 0:
                print("  " + text.strip().replace("\n", "\n  "))
    best = {k: min(w for w, _ in v) for k, v in results.items()}
    med = {k: sorted(w for w, _ in v)[len(v) // 2] for k, v in results.items()}
    print(f"{fmt}: plumbline / opencv = {med['plumbline'] / med['opencv']:.2f} (medians "
          f"{med['plumbline']:.2f} / {med['opencv']:.2f} s), best {best['plumbline'] / best['opencv']:.2f}")


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    mode = p.add_mutually_exclusive_group(required=True)
    mode.add_argument("--make", metavar="DIR", help="write the frames, readings, camera and calibration")
    mode.add_argument("--run", metavar="DIR", help="run the OpenCV batch on DIR/FORMAT")
    mode.add_argument("--compare", metavar="DIR", help="OpenCV batch and plumbline alternately")
    p.add_argument("--frames", type=int, default=6)
    p.add_argument("--format", choices=["ppm", "jpg"], default="ppm")
    p.add_argument("--out", metavar="OUTDIR")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--jpeg-quality", type=int, default=75)
    p.add_argument("--jpeg-sampling", choices=["444", "420"], default="444")
    p.add_argument("--homography", metavar="H.json", help="plumbline's --homography-out file")
    p.add_argument("--fsync", action="store_true", help="sync each output before the next frame")
    p.add_argument("--plumbline", metavar="BIN", default="target/release/plumbline")
    p.add_argument("--repeat", type=int, default=3)
    a = p.parse_args()
    if a.make:
        make(a.make, a.frames)
    elif a.run:
        run(a.run, a.format, a.out or os.path.join(a.run, f"out-opencv-{a.format}"), a.threads,
            a.jpeg_quality, a.jpeg_sampling, a.homography, a.fsync)
    else:
        compare(a.compare, a.format, a.plumbline, a.repeat, a.threads, a.jpeg_quality, a.jpeg_sampling,
                a.fsync)


if __name__ == "__main__":
    main()

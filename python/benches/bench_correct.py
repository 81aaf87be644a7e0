"""Corrector.correct from Python beside the Rust API and OpenCV, on one 12 MP RGB8 frame.

    python python/benches/bench_correct.py [--backends cpu,gpu] [--runs 7]

The frame, camera (System 1, division lambda = -0.0994), mount and reading are those of
benches/opencv_batch_baseline.py. Per backend it prints the median milliseconds of
`Corrector.correct(frame, theta, phi, out=out)` (a reused output) and of `Corrector.correct(frame,
theta, phi)` (a new array), and the same two of the Rust API (`examples/correct_timing`, run as its own
process on the same frame file, built by `cargo build --release --example correct_timing`), then
OpenCV's `cv2.remap` + `cv2.warpPerspective` of the same frame (2 threads, maps made once; skipped
when cv2 is not installed).
"""

import argparse
import json
import pathlib
import subprocess
import sys
import tempfile
import time

import numpy as np

import plumbline

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benches"))
import opencv_batch_baseline as base  # noqa: E402

THETA, PHI = -(5 + 36 / 60 + 24 / 3600), -(6 + 37 / 60 + 34 / 3600)


def median_ms(fn, runs):
    fn()
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t) * 1e3)
    return float(np.median(times))


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--backends", default="cpu,gpu")
    p.add_argument("--runs", type=int, default=7)
    a = p.parse_args()
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="plumbline-bench-"))
    camera = {"width": base.W, "height": base.H, "fx": base.FX, "fy": base.FY, "cx": base.CX,
              "cy": base.CY, "distortion": {"model": "division", "lambda": base.LAMBDA}}
    (tmp / "camera.json").write_text(json.dumps(camera))
    (tmp / "calib.json").write_text(json.dumps({"R_ic": base.R_IC}))
    frame = base.frame(0)
    plumbline.write_image(tmp / "frame.ppm", frame)
    cam = plumbline.Camera.load(tmp / "camera.json")
    cal = plumbline.Calibration.load(tmp / "calib.json")
    timing = ROOT / "target" / "release" / "examples" / "correct_timing"
    print(f"12 MP RGB8 frame {base.W}x{base.H}, medians of {a.runs}")
    for backend in a.backends.split(","):
        try:
            c = plumbline.Corrector(cam, cal, backend=backend)
        except RuntimeError as e:
            print(f"{backend}: not available ({e})")
            continue
        out = c.correct(frame, THETA, PHI)
        py_into = median_ms(lambda: c.correct(frame, THETA, PHI, out=out), a.runs)
        py_new = median_ms(lambda: c.correct(frame, THETA, PHI), a.runs)
        del c
        rust = json.loads(subprocess.run(
            [str(timing), tmp / "camera.json", tmp / "calib.json", tmp / "frame.ppm", str(THETA),
             str(PHI), backend, str(a.runs)], check=True, capture_output=True, text=True).stdout)
        print(f"{backend} ({rust['engine']}): python out= {py_into:.1f} ms, rust correct_into "
              f"{rust['into_ms']:.1f} ms, ratio {py_into / rust['into_ms']:.3f}; python new array "
              f"{py_new:.1f} ms, rust correct {rust['new_ms']:.1f} ms, ratio {py_new / rust['new_ms']:.3f}")
    try:
        import cv2
    except ImportError:
        print("opencv: cv2 not installed")
        return
    cv2.setNumThreads(2)
    m1, m2 = base.undistortion_maps()
    hm = np.array(base.H_READING)
    remap = median_ms(lambda: cv2.remap(frame, m1, m2, cv2.INTER_LINEAR), a.runs)
    und = cv2.remap(frame, m1, m2, cv2.INTER_LINEAR)
    warp = median_ms(lambda: cv2.warpPerspective(und, hm, (base.W, base.H), flags=cv2.INTER_LINEAR), a.runs)
    print(f"opencv {cv2.__version__}: remap {remap:.1f} ms + warpPerspective {warp:.1f} ms = {remap + warp:.1f} ms")


if __name__ == "__main__":
    main()

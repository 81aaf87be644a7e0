"""OpenCV's calibrations of the sample chessboard views, the reference for `calibrate-camera --model`.

For each corner set: `cv2.calibrateCamera` with its default five coefficients (k1, k2, p1, p2, k3) and
with `CALIB_RATIONAL_MODEL` (eight), and `cv2.fisheye.calibrate` (equidistant, k1..k4, with
`CALIB_RECOMPUTE_EXTRINSIC | CALIB_FIX_SKEW`). Three corner sets per side:

* `plumbline`: the corners plumbline finds, written by the `board_corners` example, so both tools fit
  exactly the same points;
* `opencv`: OpenCV's own `findChessboardCorners` + `cornerSubPix` (`winSize` (11, 11), a 23 x 23 px
  window, 30 iterations or 0.001 px), as in assets/opencv/README.md and OpenCV's samples;
* `opencv5`: the same with `winSize` (5, 5) (11 x 11 px). The larger window reaches past the nearest
  corners where the board is small in the frame (left02, left13, right02, right05, right13: some
  corners move 3 to 6 px off the saddle), which biases OpenCV's own figures; with the smaller one
  OpenCV's corners agree with plumbline's to 0.03-0.05 px RMS per view.

RMS is over all points, sqrt(sum |e_i|^2 / N), recomputed with `projectPoints` (the statistic
`calibrateCamera` returns and `calibrate-camera` writes as `rms_reprojection_px`).

Run (needs opencv-python and numpy):

    cargo build --release --example board_corners
    for s in left right; do
      target/release/examples/board_corners 9x6 0.025 assets/chessboard/$s*.jpg > /tmp/corners-$s.json
    done
    python3 benches/opencv_calibrate.py /tmp/corners-left.json /tmp/corners-right.json
"""
import glob, json, os, sys

import cv2
import numpy as np

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
SUBPIX = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.001)


def opencv_corners(names, cols, rows, square, window):
    """OpenCV's own corners of the named views, `cornerSubPix` with half-window `window`."""
    obj, img = [], []
    board = np.array([[(k % cols) * square, (k // cols) * square, 0.0] for k in range(cols * rows)])
    for n in names:
        g = cv2.imread(os.path.join(ROOT, "assets", "chessboard", n), cv2.IMREAD_GRAYSCALE)
        ok, c = cv2.findChessboardCorners(g, (cols, rows))
        if not ok:
            print(f"  opencv: no board in {n}", file=sys.stderr)
            continue
        c = cv2.cornerSubPix(g, c, (window, window), (-1, -1), SUBPIX)
        obj.append(board.astype(np.float32))
        img.append(c.reshape(-1, 2).astype(np.float32))
    return obj, img


def rms(errors):
    e = np.concatenate(errors)
    return float(np.sqrt((e ** 2).sum() / len(e)))


def standard(obj, img, size, flags):
    # float64 throughout: float32 corners would round them by up to 3e-5 px (RMS 4e-7 px higher).
    o = [x.reshape(-1, 1, 3).astype(np.float64) for x in obj]
    i = [x.reshape(-1, 1, 2).astype(np.float64) for x in img]
    ret, k, d, rv, tv = cv2.calibrateCamera(o, i, size, None, None, flags=flags)
    errs = [(cv2.projectPoints(a, r, t, k, d)[0].reshape(-1, 2) - b.reshape(-1, 2)) for a, b, r, t in zip(o, i, rv, tv)]
    return ret, rms(errs), k, d.ravel()


def fisheye(obj, img, size):
    o = [x.reshape(-1, 1, 3).astype(np.float64) for x in obj]
    i = [x.reshape(-1, 1, 2).astype(np.float64) for x in img]
    flags = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    ret, k, d, rv, tv = cv2.fisheye.calibrate(o, i, size, None, None, flags=flags, criteria=crit)
    errs = [(cv2.fisheye.projectPoints(a, r, t, k, d)[0].reshape(-1, 2) - b.reshape(-1, 2)) for a, b, r, t in zip(o, i, rv, tv)]
    return ret, rms(errs), k, d.ravel()


def main():
    print(f"opencv {cv2.__version__}")
    out = {}
    for path in sys.argv[1:]:
        data = json.load(open(path))
        size = (data["width"], data["height"])
        side = os.path.basename(path).replace("corners-", "").replace(".json", "")
        names = [v["name"] for v in data["views"]]
        sets = {
            "plumbline": (
                [np.array([[x, y, 0.0] for x, y in v["board"]]) for v in data["views"]],
                [np.array(v["pixels"]) for v in data["views"]],
            ),
            "opencv": opencv_corners(names, data["cols"], data["rows"], data["square_m"], 11),
            "opencv5": opencv_corners(names, data["cols"], data["rows"], data["square_m"], 5),
        }
        for corners, (obj, img) in sets.items():
            for model, fit in [
                ("radtan", lambda: standard(obj, img, size, 0)),
                ("radtan8", lambda: standard(obj, img, size, cv2.CALIB_RATIONAL_MODEL)),
                ("equidistant", lambda: fisheye(obj, img, size)),
            ]:
                ret, r, k, d = fit()
                row = {"views": len(obj), "returned_rms": ret, "rms": r, "fx": k[0, 0], "fy": k[1, 1],
                       "cx": k[0, 2], "cy": k[1, 2], "coefficients": [float(x) for x in d]}
                out[f"{side}/{corners}/{model}"] = row
                print(f"{side:5} corners {corners:9} {model:11} views {len(obj)} rms {r:.4f} (returned {ret:.4f}) "
                      f"fx {k[0,0]:.4f} fy {k[1,1]:.4f} cx {k[0,2]:.4f} cy {k[1,2]:.4f} "
                      f"d [{', '.join(f'{x:.5f}' for x in d)}]")
    json.dump(out, open(os.environ.get("OUT_JSON", "/dev/null"), "w"), indent=1, default=float)


if __name__ == "__main__":
    main()

"""OpenCV reads back what `plumbline export-camera` writes, number for number.

For each calibration fixture in assets/opencv/ (OpenCV, ROS and Kalibr files of every model) and the
division camera of assets/scene/ (exported with --fit radtan), this imports it with
`plumbline import-camera`, exports the camera file with `plumbline export-camera --opencv` (as YAML,
XML and JSON), opens each with cv2.FileStorage and checks that image_width, image_height, camera_matrix,
distortion_coefficients and distortion_model are exactly those of the camera file (float equality,
no tolerance). Exits non-zero on the first difference.

Run from the repository root after `cargo build --release`:
    python3 tests/data/opencv_readback.py [path/to/plumbline]
(needs opencv-python and numpy).
"""
import json, os, subprocess, sys, tempfile

import cv2
import numpy as np

target = os.environ.get("CARGO_TARGET_DIR", "target")
binary = sys.argv[1] if len(sys.argv) > 1 else os.path.join(target, "release", "plumbline")
if not os.path.isfile(binary):
    sys.exit(f"error: {binary}: no plumbline binary there; run `cargo build --release` first, or give its path")
imports = [
    ("--opencv", "assets/opencv/left.yml", []),
    ("--opencv", "assets/opencv/left.json", []),
    ("--opencv", "assets/opencv/opencv_rational.yml", []),
    ("--opencv", "assets/opencv/opencv_fisheye.yml", []),
    ("--ros", "assets/opencv/ros_plumb_bob.yaml", []),
    ("--ros", "assets/opencv/ros_rational_polynomial.yaml", []),
    ("--ros", "assets/opencv/ros_equidistant.yaml", []),
    ("--kalibr", "assets/opencv/kalibr_radtan.yaml", []),
    ("--kalibr", "assets/opencv/kalibr_radtan.yaml", ["--camera-name", "cam1"]),
    ("--kalibr", "assets/opencv/kalibr_equidistant.yaml", []),
]


def run(*args):
    done = subprocess.run([binary, *args], capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit(f"plumbline {' '.join(args)}: {done.stderr.strip()}")
    return done.stdout.strip()


def check(cam_path, yml_path, label):
    cam = json.load(open(cam_path))
    fs = cv2.FileStorage(yml_path, cv2.FILE_STORAGE_READ)
    if not fs.isOpened():
        sys.exit(f"{label}: cv2.FileStorage cannot open {yml_path}")
    size = (int(fs.getNode("image_width").real()), int(fs.getNode("image_height").real()))
    k = fs.getNode("camera_matrix").mat()
    d = fs.getNode("distortion_coefficients").mat().ravel()
    model = fs.getNode("distortion_model").string()
    fs.release()
    want_k = np.array([[cam["fx"], 0, cam["cx"]], [0, cam["fy"], cam["cy"]], [0, 0, 1]], dtype=np.float64)
    dist = cam["distortion"]
    want_d = np.array(dist.get("coefficients", [0.0] * 5), dtype=np.float64)
    want_model = "fisheye" if dist["model"] == "equidistant" else "radtan"
    problems = []
    if size != (cam["width"], cam["height"]):
        problems.append(f"size {size} != {(cam['width'], cam['height'])}")
    if k is None or k.dtype != np.float64 or not np.array_equal(k, want_k):
        problems.append(f"camera_matrix {k} != {want_k}")
    if d.dtype != np.float64 or not np.array_equal(d, want_d):
        problems.append(f"distortion_coefficients {d.tolist()} != {want_d.tolist()}")
    if model != want_model:
        problems.append(f"distortion_model {model!r} != {want_model!r}")
    if problems:
        sys.exit(f"{label}: " + "; ".join(problems))
    print(f"ok  {label}: cv2 {cv2.__version__} read {size[0]}x{size[1]}, K exact, "
          f"{d.size} coefficients exact, distortion_model {model}")


with tempfile.TemporaryDirectory() as tmp:
    for i, (flag, path, extra) in enumerate(imports):
        cam = os.path.join(tmp, f"cam{i}.json")
        yml = os.path.join(tmp, f"cam{i}.yml")
        run("import-camera", flag, path, *extra, "--output", cam)
        run("export-camera", "--camera", cam, "--opencv", yml)
        check(cam, yml, f"{flag} {path} {' '.join(extra)}".strip())
        xml = os.path.join(tmp, f"cam{i}.xml")
        run("export-camera", "--camera", cam, "--opencv", xml)
        check(cam, xml, f"{flag} {path} {' '.join(extra)}".strip() + " as XML")
        js = os.path.join(tmp, f"cam{i}_opencv.json")
        run("export-camera", "--camera", cam, "--opencv", js)
        check(cam, js, f"{flag} {path} {' '.join(extra)}".strip() + " as JSON")
    # The division camera of the scene assets, exported with a fitted radtan model.
    yml = os.path.join(tmp, "scene.yml")
    said = run("export-camera", "--camera", "assets/scene/camera.json", "--opencv", yml, "--fit", "radtan")
    back = os.path.join(tmp, "scene.json")
    run("import-camera", "--opencv", yml, "--output", back)
    check(back, yml, "assets/scene/camera.json --fit radtan")
    print(f"    ({said})")

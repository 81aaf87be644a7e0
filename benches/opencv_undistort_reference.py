#!/usr/bin/env python3
"""Writes assets/opencv/left01_undistorted_opencv.png: `assets/chessboard/left01.jpg` undistorted by
OpenCV with the calibration of `assets/opencv/left.yml` and the same K (`initUndistortRectifyMap`
with CV_32FC1 maps, then `remap` with INTER_LINEAR and a constant 0 border), decoded as 8-bit gray.
`tests/warp.rs` (`undistorting_with_the_imported_left_camera_matches_opencv`) compares plumbline's
warp of the same frame with an identity levelling against it. Rerun: `python3
benches/opencv_undistort_reference.py`.
"""
import os

import cv2

ROOT = os.path.join(os.path.dirname(__file__), "..")


def main():
    fs = cv2.FileStorage(os.path.join(ROOT, "assets", "opencv", "left.yml"), cv2.FILE_STORAGE_READ)
    k = fs.getNode("camera_matrix").mat()
    d = fs.getNode("distortion_coefficients").mat()
    img = cv2.imread(os.path.join(ROOT, "assets", "chessboard", "left01.jpg"), cv2.IMREAD_GRAYSCALE)
    h, w = img.shape
    mx, my = cv2.initUndistortRectifyMap(k, d, None, k, (w, h), cv2.CV_32FC1)
    out = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    path = os.path.join(ROOT, "assets", "opencv", "left01_undistorted_opencv.png")
    cv2.imwrite(path, out)
    print(f"opencv {cv2.__version__}: wrote {path} ({w}x{h})")


if __name__ == "__main__":
    main()

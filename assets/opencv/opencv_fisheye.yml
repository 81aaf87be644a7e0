%YAML:1.0
---
image_width: 848
image_height: 800
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 4.5231689453125000e+02, 0., 4.3013049316406250e+02, 0.,
       4.5242071533203125e+02, 3.9774649047851562e+02, 0., 0., 1. ]
distortion_model: fisheye
distortion_coefficients: !!opencv-matrix
   rows: 4
   cols: 1
   dt: d
   data: [ -6.9040398113429546e-03, 4.3188303709030151e-02,
       -4.1431948542594910e-02, 7.6442401856184006e-03 ]

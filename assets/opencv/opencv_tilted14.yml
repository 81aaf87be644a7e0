%YAML:1.0
---
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 536.07343317891571, 0., 342.37047325936447, 0.,
       536.01634142171145, 235.53687503804318, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 14
   dt: d
   data: [ -0.26509009, -0.04674442, 0.00183303, -0.00031469, 0.2523162,
       0., 0., 0., 0.0012, -0.0003, 0.0007, 0.0001, 0.002, -0.001 ]

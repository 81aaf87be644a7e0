image_width: 848
image_height: 800
camera_name: fisheye1
camera_matrix:
  rows: 3
  cols: 3
  data: [452.31689453125, 0, 430.1304931640625, 0, 452.42071533203125, 397.7464904785156, 0, 0, 1]
distortion_model: equidistant
distortion_coefficients:
  rows: 1
  cols: 4
  data: [-0.006904039811342955, 0.04318830370903015, -0.04143194854259491, 0.007644240185618401]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [452.31689453125, 0, 430.1304931640625, 0, 0, 452.42071533203125, 397.7464904785156, 0, 0, 0, 1, 0]

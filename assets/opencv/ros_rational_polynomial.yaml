# ROS camera_info with the rational model (camera_calibration's 8-coefficient output).
image_width: 1280
image_height: 720
camera_name: wide
camera_matrix:
  rows: 3
  cols: 3
  data: [702.4125, 0, 641.8333, 0, 701.9576, 362.2710, 0, 0, 1]
distortion_model: rational_polynomial
distortion_coefficients:
  rows: 1
  cols: 8
  data: [0.41503, -0.02147, 0.00021, -0.00047, -0.00283, 0.75162, 0.00935, -0.00731]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [702.4125, 0, 641.8333, 0, 0, 701.9576, 362.2710, 0, 0, 0, 1, 0]

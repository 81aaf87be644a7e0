image_width: 640
image_height: 480
camera_name: narrow_stereo/left
camera_matrix:
  rows: 3
  cols: 3
  data: [536.07343317891571, 0, 342.37047325936447, 0, 536.01634142171145, 235.53687503804318, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.26509009, -0.046744420000000002, 0.00183303, -0.00031469000000000001, 0.25231619999999999]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [536.07343317891571, 0, 342.37047325936447, 0, 0, 536.01634142171145, 235.53687503804318, 0, 0, 0, 1, 0]

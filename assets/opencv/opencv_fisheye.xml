<?xml version="1.0"?>
<opencv_storage>
<image_width>848</image_width>
<image_height>800</image_height>
<camera_matrix type_id="opencv-matrix">
  <rows>3</rows>
  <cols>3</cols>
  <dt>d</dt>
  <data>
    452.31689453125 0. 430.1304931640625 0. 452.42071533203125
    397.74649047851562 0. 0. 1.</data></camera_matrix>
<distortion_model>fisheye</distortion_model>
<distortion_coefficients type_id="opencv-matrix">
  <rows>4</rows>
  <cols>1</cols>
  <dt>d</dt>
  <data>
    -0.0069040398113429545 0.043188303709030151 -0.04143194854259491
    0.0076442401856184009</data></distortion_coefficients>
</opencv_storage>

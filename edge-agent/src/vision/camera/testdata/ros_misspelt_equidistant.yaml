# The cycloid-ceiling camera (shared/data/cycloid-ceiling/README), with the misspelt key that
# older camera_calibration releases wrote.
image_width: 640
image_height: 480
camera_name: ceiling_fisheye
camera_matrix:
  rows: 3
  cols: 3
  data: [188.88888888888889, 0.0, 316.04938271604937, 0.0, 188.88888888888889, 227.16049382716048, 0.0, 0.0, 1.0]
distortion_model: equidistant
distortion_coefficents:
  rows: 1
  cols: 4
  data: [0.015, 0.0, 0.0, 0.0]

%YAML:1.0
---
calibration_time: "Tue 03 Mar 2026 10:12:44 CET"
nr_of_frames: 25
image_width: 1280
image_height: 720
board_width: 9
board_height: 6
square_size: 2.5e-02
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 9.1250000000000000e+02, 0., 6.4025000000000000e+02, 0.,
       9.1175000000000000e+02, 3.6050000000000000e+02, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ 1.1000000000000000e-01, -2.3000000000000001e-01,
       1.0000000000000000e-03, -2.0000000000000000e-03,
       5.0000000000000003e-02 ]
avg_reprojection_error: 2.1e-01

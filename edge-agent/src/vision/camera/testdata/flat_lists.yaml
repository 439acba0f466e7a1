image_width: 752
image_height: 480
camera_matrix: [600.0, 0.0, 376.0, 0.0, 601.5, 240.0, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients: [-0.1, 0.01, 0.0, 0.0]

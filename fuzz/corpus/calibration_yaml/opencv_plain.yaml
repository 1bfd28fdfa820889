# cv::fisheye calibration written without FileStorage: no %YAML header, no opencv-matrix tags.
camera_name: cam0
image_size: [640, 400]
camera_matrix:
  - [281.36, 0.0, 318.67]
  - [0.0, 281.12, 201.54]
  - [0.0, 0.0, 1.0]
distortion_coefficients: [-0.0112, 0.0043, -0.0021, 0.00031]

image_width: 640
image_height: 400
camera_name: glasses_left
camera_matrix:
  rows: 3
  cols: 3
  data: [281.36, 0.0, 318.67, 0.0, 281.12, 201.54, 0.0, 0.0, 1.0]
distortion_model: equidistant
distortion_coefficients:
  rows: 1
  cols: 4
  data: [-0.0112, 0.0043, -0.0021, 0.00031]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [281.36, 0.0, 318.67, 0.0, 0.0, 281.12, 201.54, 0.0, 0.0, 0.0, 1.0, 0.0]

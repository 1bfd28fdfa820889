# General sensor definitions.
sensor_type: camera
comment: evaluation golden camera

T_BS:
  cols: 4
  rows: 4
  data: [1.0, 0.0, 0.0, 0.0,
         0.0, 1.0, 0.0, 0.0,
         0.0, 0.0, 1.0, 0.0,
         0.0, 0.0, 0.0, 1.0]

rate_hz: 30
resolution: [8, 6]
camera_model: pinhole
intrinsics: [4.0, 4.0, 3.5, 2.5]
distortion_model: equidistant
distortion_coefficients: [0.0, 0.0, 0.0, 0.0]

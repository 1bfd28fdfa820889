# General sensor definitions.
sensor_type: camera
comment: the camera the shipped students were trained on (fisheye-depth synth's built-in cam0)

# Sensor extrinsics wrt. the body-frame.
T_BS:
  cols: 4
  rows: 4
  data: [1.0, 0.0, 0.0, 0.0,
         0.0, 1.0, 0.0, 0.0,
         0.0, 0.0, 1.0, 0.0,
         0.0, 0.0, 0.0, 1.0]

# Camera specific definitions.
rate_hz: 30
resolution: [640, 400]
camera_model: pinhole
intrinsics: [294.0, 294.0, 319.2, 200.4]
distortion_model: equidistant
distortion_coefficients: [-0.013, 0.0021, -0.0005, 3e-5]

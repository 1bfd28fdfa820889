# Kalibr camchain-imucam of a stereo pair of 640x400 fisheye cameras on AR glasses
# (pinhole + equidistant = Kannala-Brandt). The same rig as glasses.toml.
cam0:
  T_cam_imu:
  - [0.9848077530122082, 0.0, 0.17364817766693036, 0.03151384809639066]
  - [0.0, 1.0, 0.0, 0.0]
  - [-0.17364817766693036, 0.0, 0.9848077530122081, -0.0055567416853417725]
  - [0.0, 0.0, 0.0, 1.0]
  cam_overlaps: [1]
  camera_model: pinhole
  distortion_coeffs: [-0.0112, 0.0043, -0.0021, 0.00031]
  distortion_model: equidistant
  intrinsics: [281.36, 281.12, 318.67, 201.54]
  resolution: [640, 400]
  rostopic: /glasses/cam0/image_raw
  timeshift_cam_imu: 0.0
cam1:
  T_cam_imu:
  - [0.9848077530122082, 0.0, -0.17364817766693036, -0.03151384809639066]
  - [0.0, 1.0, 0.0, 0.0]
  - [0.17364817766693036, 0.0, 0.9848077530122081, -0.0055567416853417725]
  - [0.0, 0.0, 0.0, 1.0]
  cam_overlaps: [0]
  camera_model: pinhole
  distortion_coeffs: [-0.0109, 0.0039, -0.0019, 0.00028]
  distortion_model: equidistant
  intrinsics: [280.94, 280.81, 321.08, 198.87]
  resolution: [640, 400]
  rostopic: /glasses/cam1/image_raw
  T_cn_cnm1:
  - [0.9396926207859085, 0.0, -0.34202014332566877, -0.06302769619278133]
  - [0.0, 1.0, 0.0, 0.0]
  - [0.3420201433256687, 0.0, 0.9396926207859084, -0.011113483370683543]
  - [0.0, 0.0, 0.0, 1.0]
  timeshift_cam_imu: 0.0

%YAML:1.0
---
calibration_time: "Sun Dec 13 15:00:00 2026"
image_width: 640
image_height: 400
flags: 14
K: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 281.36000000000001, 0., 318.67000000000002, 0., 281.12,
       201.53999999999999, 0., 0., 1. ]
D: !!opencv-matrix
   rows: 4
   cols: 1
   dt: d
   data: [ -0.0112, 0.0043, -0.0020999999999999999, 0.00031 ]
avg_reprojection_error: 0.21340000000000001

setup: eye_to_hand
T_base_camera:
- [0.0, -0.9848077530122081, 0.17364817766693025, 0.39357536617329125]
- [-1.0, 0.0, 0.0, 0.0]
- [-0.0, -0.17364817766693025, -0.984807753012208, 0.36]
- [0.0, 0.0, 0.0, 1.0]
method: synthetic ground truth (the demo renderer's camera pose)
date: '2026-12-12'
camera: synthetic D415, 640x480

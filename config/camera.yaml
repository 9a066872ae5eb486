# The thesis's camera (DESIGN.md): 640 x 480, 5.6 um pixels, calibrated focal 5.42 mm
# -> fx = fy = 5.4208e-3 / 5.6e-6 = 968.0 px. Replace with `avloc calibrate chessboard`.
camera:
  fx: 968.0
  fy: 968.0
  cx: 319.5
  cy: 239.5
  width: 640
  height: 480
  distortion: [0.0, 0.0, 0.0, 0.0, 0.0]   # k1, k2, p1, p2, k3 (OpenCV order)
  pixel_pitch_m: 5.6e-6

# Camera offset from the GPS antenna in the body frame (x forward, y left, z up), metres,
# and its attitude on the robot: yaw is added to the heading (clockwise positive),
# pitch is positive up, roll positive right side down. The thesis's camera sat on a
# mast about 1.5 m up.
mount:
  forward_m: 0.0
  left_m: 0.0
  up_m: 1.5
  yaw_deg: 0.0
  pitch_deg: 0.0
  roll_deg: 0.0

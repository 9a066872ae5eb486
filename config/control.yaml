# Waypoint controller (nav/control.py, eqs. 3.11-3.16) and the open-loop manoeuvre (6.1).
# Efforts are normalised wheel commands in [-1, 1]; headings clockwise from north.
control:
  gain_per_deg: 0.01            # differential effort per degree of heading error (3.16)
  drive_effort: 0.6             # "Drive Speed" (3.14-3.15)
  min_drive_effort: 0.15        # floor while slowing down near a waypoint
  arrival_radius_m: 1.0         # thesis: 1 m
  slow_radius_m: 2.0
  turn_in_place_deg: 60.0       # heading error above which the robot turns on the spot
  resume_drive_deg: 20.0        # ... and drives again below this (hysteresis)
  min_turn_effort: 0.08
  max_differential: 0.5           # caps the turn rate (about 95 deg/s on the sim robot)
  finish_line: true             # crossing the line through the waypoint also arrives
  finish_line_half_width_m: 5.0
  max_pose_age_s: 0.5           # stop when the pose is older than this
manoeuvre:
  turn_deg: 90.0                # clockwise positive
  distance_m: 5.0
  turn_back_deg: null           # null: back to the starting heading
  gain_per_deg: 0.01
  turn_effort: 0.3
  min_turn_effort: 0.05
  drive_effort: 0.4
  min_drive_effort: 0.08
  slow_distance_m: 0.5
  heading_tolerance_deg: 1.0
  settle_s: 0.5
  max_pose_age_s: 0.5

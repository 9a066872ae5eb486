# The mission of `avloc run` (robot/mission_config.py). Every field has this default, so
# `avloc run --sim` needs no file. Metres in the local ENU frame from where the robot starts;
# headings clockwise from north; seconds.
mission:
  mode: closed_loop             # closed_loop (GPS+compass/EKF waypoints) | open_loop (encoders)
  tolerance_m: 2.5              # stop when the 95 % ellipse's semi-major axis is within this
  max_views: 4                  # view budget (>= 2)
  control_rate_hz: 50.0
  view_sigma: nav               # each view's noise for locate: nav (pose covariance) | sensors
  start:                        # start once the navigation pose is this good
    max_sigma_position_m: 3.0
    max_sigma_heading_deg: 5.0
  search:                       # view 1: turn in place in steps until the target is in view
    step_deg: 30.0              # under the camera's field of view (36.6 deg at fx 968, 640 px)
    max_turn_deg: 360.0
    reacquire_steps: 2          # a later view that misses: look this many steps either side
  baseline:
    mode: auto                  # auto (minimise the predicted covariance) | waypoints
    waypoints: []               # for mode waypoints: [[east, north], ...] from the start
    max_leg_m: 15.0             # distance budget of one drive
    min_leg_m: 2.0
    min_standoff_m: 5.0         # never plan a viewpoint closer to the target
    fov_margin_deg: 4.0         # the predicted target stays this far inside the field of view
    max_view_angle_deg: 50.0    # angle at the target between views (a flat target's obliquity)
    min_view_angle_deg: 20.0    # ... and at least this (nearer collinear the bound is optimistic)
    range_prior_sigma_fraction: 0.1   # known-size ranging: 1-sigma of the apparent diameter
    grid_step_m: 1.0            # candidate viewpoints: a polar grid about the robot
    grid_step_deg: 10.0
  settle:                       # before each capture
    min_s: 0.6
    window_s: 0.4
    heading_tolerance_deg: 1.0
    max_s: 5.0
    face_tolerance_deg: 1.5     # turning to face the predicted target
  failsafe:                     # each stops the motors and ends the mission
    gps_timeout_s: 2.5
    compass_timeout_s: 1.0
    encoders_timeout_s: 0.5
    camera_timeout_s: 5.0
    pose_timeout_s: 1.0
    geofence_radius_m: 60.0     # from the start
    startup_timeout_s: 60.0     # for the first fix and heading
    max_mission_s: 900.0
    max_path_m: 120.0           # distance budget of the whole mission
    max_drive_s: 120.0          # one leg
  simulation:                   # the scene of `avloc run --sim`
    target_east_m: 5.0
    target_north_m: 20.0
    target_center_up_m: 0.75
    target_facing_offset_deg: 0.0   # the target faces the start, turned by this
    jpeg_quality: 90
    image_noise_sigma_dn: 2.0
  ground_gate:                  # a detection too small for where it is seen (a speck below the
    enabled: true               # horizon, where a disc of the target's size would be near and
    tilt_margin_deg: 3.0        # large) is not the target; allow the robot's pitch / mount error
    size_fraction: 0.5          # and this fraction of that least size
  report:
    plot: true
    annotate: true

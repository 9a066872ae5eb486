# Navigation: which source drives the robot, odometry geometry and noise, the EKF.
# Every noise is a 1-sigma value (DESIGN.md); headings in degrees, clockwise from north.
nav:
  source: ekf                     # encoders | gps_compass | ekf
  odometry:
    wheel_diameter_m: 0.30        # the thesis does not give it: measure yours
    counts_per_rev: 16000         # encoder counts per motor revolution (thesis)
    gear_ratio: 10.0              # motor revolutions per wheel revolution (thesis 10:1)
    track_width_m: 0.60           # between the wheels' contact lines: measure yours
    counter_bits: 32              # counter roll-over width; null if it never rolls over
    max_wheel_speed_m_s: 5.0      # a faster-looking jump is a counter reset
    sigma_wheel_per_sqrt_m: 0.01  # per wheel, grows with sqrt(distance)
    sigma_slip: 0.055             # terrain slip, fraction of a wheel's travel (grass with bumps)
    sigma_scrub: 0.03             # skid-steer scrub, fraction of a turn in place
    slip_tau_s: 1.0               # how long slip and scrub stay alike (nav/odometry.py)
  ekf:
    gps_update: kalman            # kalman | blend (the thesis's fixed weights, eqs. 3.25-3.27)
    declination_deg: -7.5         # at the site, east positive (-7.5: the simulator's site)
    sigma_compass_deg: 0.25       # thesis compass 0.5 deg is a 2-sigma figure
    max_predict_step_s: 0.05
    max_sample_lag_s: 0.05
    initial_sigma_position_m: 10.0
    initial_sigma_heading_deg: 180.0
    initial_sigma_speed_m_s: 0.5
    initial_sigma_turn_rate_deg_s: 10.0
    initial_sigma_turn_accel_deg_s2: 20.0
    initial_sigma_accel_m_s2: 1.0
    odometry_in_update: true
    sigma_odometry_scale: 0.03    # encoders read (1 + k) x true travel / turn; k learnt
    sigma_odometry_scale_drift_per_sqrt_s: 0.002
    process:
      sigma_heading_jerk_rad_s3: 10.0  # turn-in-place starts and stops within ~0.15 s
      sigma_path_jerk_m_s3: 5.0
      sigma_lateral_m_per_sqrt_s: 0.02
    gps:
      sigma_default_m: 0.44       # thesis OmniSTAR at rest: 0.438 m east, 0.385 m north
      min_sigma_m: 0.01
      bias_variance_fraction: 0.6 # share of a fix's variance that is a slowly wandering bias
      bias_tau_s: 60.0            # its correlation time
      uere_by_quality_m: {1: 1.8, 2: 0.5, 3: 1.8, 4: 0.02, 5: 0.3, 6: 5.0, 8: 1.8, 9: 0.5}
    gate:
      enabled: true
      probability: 0.999          # chi-square acceptance probability
      gps_reset_after_s: 5.0      # only rejections for this long -> reset to GPS
      gps_reset_radius_m: 50.0    # two consecutive fixes this far off -> reset now
      compass_reset_after_s: 3.0
      reset_inflation: 4.0        # sigma multiplier after a reset
      reset_clear_accepts: 3      # accepts in a row that end a run of rejections
      rate_reset_probability: 0.999999999  # encoder turns beyond this -> heading rates reset
      rate_reset_window_steps: 8  # encoder steps in that test (0.16 s at 50 Hz); 0 = off
      path_reset_window_steps: 2  # encoder steps in the speed reset's test; 0 = off
    blend:
      psi_pos: 0.3                # the thesis gives no values for its weights
      psi_head: 0.3
      compass_max_age_s: 0.5

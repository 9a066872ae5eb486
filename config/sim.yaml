# The simulated robot (robot/sim.py). Schema: config/sim_config.py. Noises are 1-sigma.
sim:
  seed: 0
  integration_dt_s: 0.005        # internal kinematics step; sensors fire on this grid
  origin:                        # local ENU anchor; its UTM zone is kept for the run
    lat_deg: 42.6675
    lon_deg: -83.2180
  initial:
    x_m: 0.0
    y_m: 0.0
    heading_deg: 0.0             # clockwise from grid north
  robot:
    wheel_diameter_m: 0.30
    track_width_m: 0.60
    counts_per_rev: 16000        # thesis: 16000 pulses/rev on the motor shaft
    gear_ratio: 10.0             # ... behind a 10:1 gear head
    counter_bits: 32
    counter_signed: true
    initial_counts_left: 0
    initial_counts_right: 0
    max_wheel_speed_mps: 1.0
    motor_time_constant_s: 0.15
  encoders:
    rate_hz: 50.0
  gps:
    preset: omnistar             # omnistar (0.438 m E / 0.385 m N) | single_point (1.8 m) | custom
    rate_hz: 2.0
    bias_variance_fraction: 0.6  # share of the variance in the slowly wandering bias
    bias_tau_s: 60.0
    report_sigma: true
    num_satellites: 9
    dropouts: []                 # e.g. [[30.0, 40.0]]
    jumps: []                    # e.g. [{t_s: 20.0, duration_s: 1.0, d_east_m: 20.0}]
  compass:
    rate_hz: 20.0
    sigma_deg: 0.25              # 0.5 deg (2-sigma) in the thesis
    bias_deg: 0.0
    declination_deg: -7.5        # east positive; example site value
    spike_rate_hz: 0.05
    spike_sigma_deg: 30.0
  terrain:
    slip: low                    # none | low | high (grass with bumps)

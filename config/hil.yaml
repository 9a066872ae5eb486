# The hardware-in-the-loop rig (`avloc hil`, robot/hil.py). Schema: robot/hil_config.py.
# The simulated robot itself: config/sim.yaml. Fault times are simulated seconds.
hil:
  rate: 1.0                  # simulated seconds per real second (clients: scaled_clock)
  tick_hz: 200.0             # simulation steps per real second
  start:                     # stationary start; lat/lon null = sim.yaml's origin
    lat_deg: null
    lon_deg: null
    heading_deg: 0.0         # grid heading, clockwise from north
  target:                    # standing 1 m target facing the start (config/target.yaml)
    range_m: 20.0            # ahead of the start heading ...
    bearing_deg: 0.0         # ... turned by this much (clockwise)
    east_m: null             # or explicit local ENU metres of the start (both or neither)
    north_m: null
    center_up_m: 0.5
  gps:
    talker: GP
    baudrate: 4800
  compass:
    talker: HC
    sentence: HDG            # HDG | HDM (magnetic) | HDT | THS (true)
  motors:
    address: 0x80
    full_speed_duty: 32767   # duty that means effort 1.0 (M1 left, M2 right)
  mavlink:
    enabled: true            # GUIDED-mode rover on 127.0.0.1 UDP ("mavlink" in the JSON line)
  camera:
    enabled: true            # simulated camera (config/camera.yaml, mount.yaml) as HTTP MJPEG
    rate_hz: 10.0            # a 640x480 render takes ~36 ms
    jpeg_quality: 90
  utc_start: null            # ISO 8601 UTC of simulated t = 0; null = the wall clock
  faults:
    seed: 0
    gps: {garbage_rate: 0.0, bad_checksum_rate: 0.0, drop_rate: 0.0, latency_s: 0.0}
    compass: {garbage_rate: 0.0, bad_checksum_rate: 0.0, drop_rate: 0.0, latency_s: 0.0}
    gps_dropouts: []         # e.g. [{at_s: 30, for_s: 5}]: "no fix" sentences meanwhile
    gps_jumps: []            # e.g. [[20, 1, 15.0, 0.0]]: t_s, duration_s, d_east_m, d_north_m
    compass_spike_rate_hz: null   # null: sim.yaml's compass.spike_rate_hz
    unplug: []               # e.g. [{port: gps, at_s: 10, for_s: 3}]
    motors_lost_reply_rate: 0.0
    motors_bad_crc_rate: 0.0
    camera_stalls: []        # e.g. [{at_s: 15, for_s: 2}]

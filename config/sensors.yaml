# 1-sigma sensor noise used to propagate uncertainty (DESIGN.md: every noise is a 1-sigma
# `sigma_*`; a datasheet "accuracy" that is 2-sigma is halved, eq. 6.2).
# `avloc locate` fills a problem's missing `sigma` fields from here (`--sensors FILE` to
# use another file).
sensors:
  gps:
    # Thesis Table 6.3: OmniSTAR 1 m (2-sigma) -> 0.5 m, per axis (easting and northing).
    sigma_position_m: 0.5
  compass:
    # PNI compass 0.5 deg taken as 2-sigma -> 0.25 deg.
    sigma_heading_deg: 0.25
  camera:
    # Target centre in the image, per axis (u and v).
    sigma_pixel_px: 0.5
    # Focal length (fx and fy together), pixels; null = not propagated.
    sigma_focal_px: null

# Target detection (vision.detect.DetectConfig). `avloc detect --detector` overrides
# `detector`. Thesis ch. 4: pattern matching (default) or Canny + circular Hough.
detect:
  detector: pattern
  pattern:
    threshold: local         # local | otsu | fixed (eq. 4.4)
    fixed_threshold_dn: 90   # T for threshold: fixed
    local_window_frac: 0.25  # background (grey closing) window, fraction of width
    local_ratio: 0.65        # dark = below this fraction of the background
    presmooth_px: 0.0        # Gaussian sigma before the threshold (noise)
    min_diameter_px: 7.0
    max_diameter_px: 600.0
    expected_tolerance: 0.6  # accepted sizes about an expected diameter: /(1+t) .. *(1+t)
    aspect_ratio_min: 0.2    # eq. 4.6, bounding box w/h
    aspect_ratio_max: 5.0
    bbox_fill_min: 0.4       # region area / bounding-box area
    bbox_fill_max: 1.0
    min_axis_ratio: 0.25     # minor/major axis: down to ~75 degrees of obliquity (the bench
                             # scope's 60 degrees seen 13 degrees off the axis: 0.30)
    min_contrast_dn: 12.0
    ncc_cross_min: 0.7       # eq. 4.7 over the disc (the lines)
    min_rim_inliers: 0.75    # fraction of the rim's points within ~1 px of the ellipse
    max_rim_squareness: 0.055  # the rim's radius's 4th angular harmonic / the radius (a
                             # dark square's corners; discs >= 14 px; true discs <= 0.05);
                             # its least-squares form over this by 3 standard errors: a
                             # square no path takes
    ncc_rim_min: 0.6         # eq. 4.7 over the rim (the disc's outline)
    ncc_rim_min_large: 0.5   # the same for discs over 24 px, whose rim-ray fit is reliable
    max_line_angle_error_deg: 15.0  # the lines must be equally spaced seen through the ellipse
    max_line_extension: 0.25   # past the lines' ends as beside them: not line-bright (nor
                             # disc-dark beyond twice this)
    min_line_width_px: 0.4   # the narrower line's image width (0.1 of the ellipse across
                             # it) at least this, px: narrower, blurred, it is not seen
    max_wide_lines_gain: 0.08  # eq. 4.7 of lines twice the target's width (0.1 of the
                             # diameter) may beat the target's by at most this (0-0.02 on
                             # targets; a wide bright cross on a dark square: 0.18)
    camera_gamma: 2.2        # the camera response (grey = light^(1/gamma)), for the rim
    template_blur_px: 0.7
    max_candidates: 40
    refine_iterations: 5
    split_px: 2              # binary erosion parting a disc (>= 16 px) from thin dark joins
    # small discs (80-100 m at 640x480), tried when the particle analysis finds nothing:
    # local-contrast candidates and the whole target model fitted in linear light
    small_max_diameter_px: 16.0  # 0 turns the small-disc path off
    small_min_contrast_dn: 5.0   # candidates: the disc (lines eroded) darker than its 4 sides by, DN
    # the first crossing, when its disc is no darker than its sides (dark grass's blotches
    # are as dark as the disc at 80-100 m), is taken only if the whole model fits (eq. 4.7
    # over its support) and its lines end at the rim (the model with them running on leaves
    # this many times the residual): of 59 crossings in target-free frames and real photos
    # that passed the small checks none reached both; 167 of 168 dev dark-grass targets did
    small_undark_min_ncc_support: 0.91
    small_undark_min_lines_end_gain: 1.4
    small_candidates: 6          # verified per image
    small_min_share: 0.2         # candidates: the crossing's angular harmonic's share of the rings
    small_ncc_min: 0.8           # eq. 4.7 of the fitted model
    small_max_disc_ratio: 0.6    # disc light / background light
    small_min_line_ratio: 1.1    # lines' light / background light (white lines)
    small_max_corner: 0.12       # darkness just outside the rim (a dark square's corners)
    # when nothing is found: candidates from the lines' crossing (their angular harmonic),
    # not from a dark region, for discs over small_max_diameter_px up to this at 640 px of
    # the image's full width, in proportion at other widths (0 = off; 128 px at 1280 x 960,
    # whose 20 m disc is 96 px: a fixed 64 px left 3 of dev seed 111's 13 misses there).
    # On dark grass a 20-50 m disc merges with the ground and forms no region: on held-out
    # seed 21 this found 52 of 160 in-scope misses (0 of 240 hits lost), at +1 cross on a
    # dark square per 400 cluttered target-free frames and 1.26x on target-free frames
    cross_max_diameter_px: 64.0
  hough:
    method: gradient         # gradient | gradient_alt (cv2.HOUGH_GRADIENT[_ALT])
    median_blur_px: 5
    dp: 1.0
    canny_high: 100.0
    accumulator_threshold: 18.0
    min_radius_px: 4
    max_radius_px: 0         # 0 = half the image
    radius_tolerance: 0.35   # about an expected radius
    min_dist_px: 0.0         # 0 = the minimum radius
    min_edge_support: 0.0
    max_candidates: 10

# The target (vision.target.TargetSpec): the thesis's 1 m black disc with two white
# lines crossing at its centre (the IARC target, thesis Fig. 4.1).
target:
  diameter_m: 1.0
  line_count: 2          # 0 = plain disc, 1 = bar, 2 = cross, 3 = six-armed star
  line_width_m: 0.1
  line_reach: 1.0        # the lines run from rim to rim
  first_line_deg: 0.0
  disc_reflectance: 0.04
  line_reflectance: 0.85

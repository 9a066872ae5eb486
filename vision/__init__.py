"""Vision: camera model, detection, calibration, ranging, triangulation, uncertainty. Pure."""

"""Command-line entry points (`avloc ...`) and benchmarks."""

import os

# Decoded image size limit (tools/images.py). OpenCV reads it once, when cv2 is first
# imported, so it is set here, before any tool imports cv2.
MAX_IMAGE_PIXELS = 40_000_000
os.environ.setdefault("OPENCV_IO_MAX_IMAGE_PIXELS", str(MAX_IMAGE_PIXELS))

"""Suite-wide test settings.

Hypothesis runs derandomised (the same examples every run, so CI is reproducible) and
without per-example deadlines (timing belongs to the benchmarks, and the CI machine is
shared). Tests that set their own @settings inherit these for the fields they leave out.
"""

from hypothesis import settings

import tools  # noqa: F401  (sets OpenCV's decoded-image size limit before cv2 is imported)

settings.register_profile("avloc", deadline=None, derandomize=True, print_blob=True)
settings.load_profile("avloc")

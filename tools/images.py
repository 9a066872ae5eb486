"""Reading image files for the tools: bounded in bytes and in pixels, one error per file.

MAX_IMAGE_BYTES bounds the file read; MAX_IMAGE_PIXELS the decoded size (width x height),
refused before OpenCV allocates it: OpenCV reads the limit from the environment variable
OPENCV_IO_MAX_IMAGE_PIXELS when cv2 is first imported, which tools/__init__.py sets (a
20000 x 20000 PNG is 400 KB on disk and 1.2 GB decoded). Only regular files are read: a
FIFO would block for ever and a device never ends.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from config.errors import InputError
from config.loader import read_bytes
from tools import MAX_IMAGE_PIXELS

MAX_IMAGE_BYTES = 256 * 1024 * 1024

# OpenCV's own warnings (e.g. TIFF_Warning) are not for the user.
cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)


@contextlib.contextmanager
def _quiet_stderr() -> Iterator[None]:
    """File descriptor 2 sent to /dev/null: libpng and libtiff print their complaints
    about a damaged file there themselves; the user gets our one line instead."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


def read_image(path: str | Path, flags: int = cv2.IMREAD_UNCHANGED) -> np.ndarray:
    """The 8-bit image at `path` (grey, BGR or BGRA as OpenCV loads it with `flags`; 16-bit
    images scaled to 8 bits); InputError naming the file when it cannot be."""
    data = np.frombuffer(read_bytes(path, MAX_IMAGE_BYTES, regular_only=True), np.uint8)
    try:
        with _quiet_stderr():
            image = cv2.imdecode(data, flags) if data.size else None
    except cv2.error as err:
        if "MAX_IMAGE_PIXELS" in str(err):
            raise InputError(f"{path}: more than {MAX_IMAGE_PIXELS} pixels (the limit "
                             "MAX_IMAGE_PIXELS)") from None
        image = None
    if image is None or image.size == 0:
        raise InputError(f"{path}: not an image OpenCV can decode")
    if image.shape[0] * image.shape[1] > MAX_IMAGE_PIXELS:
        raise InputError(f"{path}: {image.shape[1]}x{image.shape[0]} pixels exceed the limit "
                         f"MAX_IMAGE_PIXELS = {MAX_IMAGE_PIXELS}")
    if image.dtype == np.uint16:
        image = (image / 257.0).astype(np.uint8)
    elif image.dtype != np.uint8:
        raise InputError(f"{path}: {image.dtype} pixels; avloc reads 8- and 16-bit images")
    if image.ndim == 3 and image.shape[2] not in (3, 4):
        image = image[:, :, 0]
    return image

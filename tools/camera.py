"""`avloc camera SOURCE`: check a camera: capture frames, print one JSON line per frame.

SOURCE is a device index ("0"), an http(s)/rtsp URL (e.g. an Axis camera's MJPEG stream),
a video file or a folder of images. Each line: `seq`, `t_s` (arrival on this machine's
monotonic clock), `age_ms` (arrival minus the moment the capture was asked for; a
capture never returns a frame that arrived before it), `width`, `height`, `mean_dn`.
`--save DIR` writes the frames as PNG. A camera that refuses, stalls or ends is one line
on stderr and exit 2.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import cv2

from config.errors import InputError
from robot.camera import open_camera
from tools.options import count, out_dir, positive, real


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("source", help="device index, http(s)/rtsp URL, video file or folder")
    parser.add_argument("--frames", type=count(min=1, max=1_000_000), default=5,
                        help="frames to capture (default 5)")
    parser.add_argument("--timeout", type=positive(max=3600.0), default=2.0, metavar="S",
                        help="seconds to wait for each fresh frame (default 2)")
    parser.add_argument("--interval", type=real(min=0.0, max=3600.0), default=0.0, metavar="S",
                        help="pause between captures (default 0)")
    parser.add_argument("--color", action="store_true", help="keep BGR instead of grey")
    parser.add_argument("--opencv", action="store_true",
                        help="read an http MJPEG URL with OpenCV instead of avloc's reader")
    parser.add_argument("--save", type=out_dir, metavar="DIR", default=None,
                        help="write frames as PNG here")


def run(args: argparse.Namespace) -> int:
    if args.frames < 1 or not args.timeout > 0 or args.interval < 0:
        raise InputError("camera: --frames must be >= 1, --timeout > 0, --interval >= 0")
    save = Path(args.save) if args.save else None
    if save is not None:
        save.mkdir(parents=True, exist_ok=True)
    camera = open_camera(args.source, grayscale=not args.color, timeout_s=args.timeout,
                         opencv=args.opencv)
    try:
        for i in range(args.frames):
            if i and args.interval:
                time.sleep(args.interval)
            t_request = time.monotonic()
            frame = camera.capture()
            h, w = frame.image.shape[:2]
            print(json.dumps({"seq": frame.seq, "t_s": round(frame.t_s, 6),
                              "age_ms": round((frame.t_s - t_request) * 1e3, 3),
                              "width": w, "height": h,
                              "mean_dn": round(float(frame.image.mean()), 2)}), flush=True)
            if save is not None:
                cv2.imwrite(str(save / f"frame_{frame.seq:06d}.png"), frame.image)
    finally:
        camera.close()
    return 0

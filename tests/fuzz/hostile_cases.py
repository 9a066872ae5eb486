"""The hostile inputs of issue #8 (and the ones the fuzz suite found): each a command line,
the files and standard input it needs, and the exit status the CLI's contract asks for.

`build(case, directory)` writes a case's files into `directory` and returns its argv and
stdin bytes. Kept as data so the regression test and the subprocess runner share them.
"""

from __future__ import annotations

import json
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

DEMO = {"camera": {"fx": 968.0, "fy": 968.0, "cx": 319.5, "cy": 239.5, "width": 640,
                   "height": 480, "distortion": [0, 0, 0, 0, 0]},
        "mount": {"up_m": 1.5},
        "sigma": {"position_m": 0.5, "heading_deg": 0.25, "pixel": 0.5},
        "views": [{"easting": 549793.625, "northing": 4118687.75, "heading_deg": 150.34,
                   "pixel": [235.0, 279.5]},
                  {"easting": 549801.625, "northing": 4118686.75, "heading_deg": 170.34,
                   "pixel": [191.5, 288.5]}],
        "utm": {"zone": 17, "hemisphere": "N"}}


def demo(**changes: object) -> dict:
    """The demo problem with top-level or dotted ("camera.fx") fields replaced."""
    data = json.loads(json.dumps(DEMO))
    for key, value in changes.items():
        *path, last = key.split("__")
        node = data
        for part in path:
            node = node[part]
        node[last] = value
    return data


def timed_demo(times: tuple[object, object], **sigma: object) -> dict:
    """The demo problem with each view's fix time `time_s` and `sigma` fields set."""
    data = demo()
    for view, t in zip(data["views"], times, strict=True):
        view["time_s"] = t
    data["sigma"] = {**data.get("sigma", {}), **sigma}
    return data


def js(obj: object) -> bytes:
    return json.dumps(obj).encode()


def png_header(width: int, height: int) -> bytes:
    """A PNG claiming width x height grey pixels with one (short) zlib stream of zeros:
    the decoder needs width x height bytes before it can see the data ends."""
    def chunk(kind: bytes, body: bytes) -> bytes:
        return (len(body).to_bytes(4, "big") + kind + body
                + zlib.crc32(kind + body).to_bytes(4, "big"))
    ihdr = width.to_bytes(4, "big") + height.to_bytes(4, "big") + bytes([8, 0, 0, 0, 0])
    rows = zlib.compress(b"\0" * (width + 1) * 64)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", rows) + chunk(b"IEND", b"")


def noise_png(seed: int = 0, shape: tuple[int, int] = (480, 640)) -> bytes:
    import cv2
    import numpy as np
    img = np.random.default_rng(seed).integers(0, 256, shape, dtype=np.uint8)
    return cv2.imencode(".png", img)[1].tobytes()


def nested(depth: int) -> bytes:
    return b"[" * depth + b"]" * depth


def yaml_bomb() -> bytes:
    lines = ['a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for i, name in enumerate("bcdefghi"):
        prev = "abcdefghi"[i]
        lines.append(f"{name}: &{name} [" + ",".join([f"*{prev}"] * 9) + "]")
    lines.append("sensors: {gps: {sigma_position_m: *i}}")
    return "\n".join(lines).encode()


def sensors_yaml(gps: str = "0.5") -> bytes:
    return (f"sensors:\n  gps:\n    sigma_position_m: {gps}\n  compass:\n"
            "    sigma_heading_deg: 0.25\n  camera:\n    sigma_pixel_px: 0.5\n").encode()


def dlt_csv(n: int) -> bytes:
    import numpy as np
    rng = np.random.default_rng(1)
    w = rng.uniform(-10, 10, (n, 3))
    w[:, 2] += 20
    uv = w[:, :2] / w[:, 2:3] * 500 + 320
    rows = [f"{a:.3f},{b:.3f},{c:.3f},{u:.2f},{v:.2f}"
            for (a, b, c), (u, v) in zip(w, uv, strict=True)]
    return ("x,y,z,u,v\n" + "\n".join(rows) + "\n").encode()


@dataclass(frozen=True)
class Case:
    name: str
    argv: tuple[str, ...]              # "{d}" is replaced by the case's directory
    expect: int                        # the exit status the contract asks for
    files: dict[str, bytes | Callable[[], bytes]] = field(default_factory=dict)
    stdin: bytes | None = None
    fifo: str | None = None            # a named pipe to create in the directory
    slow: bool = False                 # heavy before the fix: subprocess runner only
    json_out: bool = False             # stdout must be strict JSON


def _l(name: str, problem: object, expect: int = 2, **kw: object) -> Case:
    return Case(name, ("locate", "{d}/p.json"), expect, files={"p.json": js(problem)}, **kw)


F = 1.0e308
CASES: list[Case] = [
    # ---- locate: unbounded input
    Case("locate-nested-json-file", ("locate", "{d}/p.json"), 2,
         files={"p.json": nested(100_000)}),
    Case("locate-nested-json-stdin", ("locate", "-"), 2, stdin=nested(100_000)),
    Case("locate-nested-json-shallow", ("locate", "-"), 2, stdin=nested(200)),
    Case("locate-huge-int", ("locate", "{d}/p.json"), 2,
         files={"p.json": js(demo()).replace(b'"fx": 968.0', b'"fx": ' + b"9" * 5000)}),
    Case("locate-huge-int-batch", ("locate", "{d}/p.json"), 2,
         files={"p.json": b"[" + js(demo()).replace(b"17", b"1" * 5000) + b"]"}),
    Case("locate-1000-views", ("locate", "{d}/p.json"), 2, slow=True,
         files={"p.json": js(demo(views=DEMO["views"] * 500))}),
    Case("locate-200-views", ("locate", "{d}/p.json"), 2,
         files={"p.json": js(demo(views=DEMO["views"] * 100))}),
    Case("locate-mc-views-samples", ("locate", "{d}/p.json"), 2, slow=True,
         files={"p.json": js(demo(views=DEMO["views"] * 50,
                                  uncertainty={"method": "monte_carlo", "samples": 200000}))}),
    Case("locate-dev-zero", ("locate", "/dev/zero"), 2, slow=True),
    Case("locate-dev-zero-sensors", ("locate", "{d}/p.json", "--sensors", "/dev/zero"), 2,
         files={"p.json": js(demo())}, slow=True),
    Case("locate-5mb-string", ("locate", "{d}/p.json"), 2,
         files={"p.json": js(demo(camera__fx="9" * 5_000_000))}),
    Case("locate-5mb-key", ("locate", "{d}/p.json"), 2,
         files={"p.json": js({**demo(), "x" * 5_000_000: 1})}),
    # ---- locate: text that is not UTF-8
    Case("locate-latin1-stdin", ("locate", "-"), 2,
         stdin=js(demo(camera__fx=1.0)).replace(b"17", b"\xe917")),
    Case("locate-latin1-file", ("locate", "{d}/p.json"), 2,
         files={"p.json": b'{"camera": "\xe9"}'}),
    Case("locate-latin1-sensors", ("locate", "{d}/p.json", "--sensors", "{d}/s.yaml"), 2,
         files={"p.json": js(demo()),
                "s.yaml": sensors_yaml().replace(b"0.5\n", b"0.5 # \xe9t\xe9\n", 1)}),
    # ---- locate: numbers must be numbers
    Case("locate-fx-string", ("locate", "{d}/p.json"), 2,
         files={"p.json": js(demo(camera__fx="968"))}),
    Case("locate-fx-true", ("locate", "{d}/p.json"), 2,
         files={"p.json": js(demo(camera__fx=True))}),
    Case("locate-width-true", ("locate", "{d}/p.json"), 2,
         files={"p.json": js(demo(camera__width=True))}),
    Case("locate-distortion-string", ("locate", "{d}/p.json"), 2,
         files={"p.json": js(demo(camera__distortion=["0", 0, 0, 0, 0]))}),
    Case("locate-mount-string", ("locate", "{d}/p.json"), 2,
         files={"p.json": js(demo(mount={"up_m": "1.5"}))}),
    Case("locate-mount-bool", ("locate", "{d}/p.json"), 2,
         files={"p.json": js(demo(mount={"up_m": True}))}),
    Case("locate-threshold-string", ("locate", "{d}/p.json"), 2,
         files={"p.json": js(demo(uncertainty={"nonlinearity_threshold": "0.1"}))}),
    Case("locate-step-bool", ("locate", "{d}/p.json"), 2,
         files={"p.json": js(demo(uncertainty={"step_scale": True}))}),
    Case("locate-min-angle-string", ("locate", "{d}/p.json"), 2,
         files={"p.json": js(demo(min_angle_deg="1"))}),
    Case("locate-fx-1e308", ("locate", "{d}/p.json"), 2,
         files={"p.json": js(demo(camera__fx=F, camera__fy=F))}),
    Case("locate-sensors-yes", ("locate", "{d}/p.json", "--sensors", "{d}/s.yaml"), 2,
         files={"p.json": js(demo(sigma={})), "s.yaml": sensors_yaml("yes")}),
    Case("locate-sensors-string", ("locate", "{d}/p.json", "--sensors", "{d}/s.yaml"), 2,
         files={"p.json": js(demo(sigma={})), "s.yaml": sensors_yaml('"0.5"')}),
    Case("locate-sensors-nested", ("locate", "{d}/p.json", "--sensors", "{d}/s.yaml"), 2,
         files={"p.json": js(demo()), "s.yaml": b"sensors: " + nested(50_000)}),
    Case("locate-sensors-bomb", ("locate", "{d}/p.json", "--sensors", "{d}/s.yaml"), 2,
         files={"p.json": js(demo()), "s.yaml": yaml_bomb()}, slow=True),
    # ---- locate: failures deep inside a computation
    Case("locate-focal-sigma-large", ("locate", "{d}/p.json"), 2,
         files={"p.json": js(demo(camera__distortion=[0.1, 0, 0, 0, 0],
                                  sigma={"position_m": 0.5, "heading_deg": 0.25, "pixel": 0.5,
                                         "focal_px": 900.0}))}),
    Case("locate-focal-sigma-batch", ("locate", "{d}/p.json"), 2, json_out=True,
         files={"p.json": js([demo(), demo(camera__distortion=[0.1, 0, 0, 0, 0],
                                           sigma={"position_m": 0.5, "heading_deg": 0.25,
                                                  "pixel": 0.5, "focal_px": 900.0},
                                           uncertainty={"method": "monte_carlo"}), demo()])}),
    Case("locate-focal-sigma-045-mc", ("locate", "{d}/p.json"), 0, json_out=True,
         files={"p.json": js([demo(camera__distortion=[0.1, 0, 0, 0, 0],
                                   sigma={"position_m": 0.5, "heading_deg": 0.25, "pixel": 0.5,
                                          "focal_px": 430.0},
                                   uncertainty={"method": "monte_carlo"})])}),
    Case("locate-focal-fd-step", ("locate", "{d}/p.json"), 2, json_out=True,
         files={"p.json": js([demo(camera__distortion=[0.1, 0, 0, 0, 0],
                                   sigma={"position_m": 0.5, "heading_deg": 0.25, "pixel": 0.5,
                                          "focal_px": 968.0},
                                   uncertainty={"method": "linear", "step_scale": 1.0}),
                              demo()])}),
    Case("locate-batch-of-junk", ("locate", "{d}/p.json"), 2, json_out=True,
         files={"p.json": js([demo(), 1, "x", None, [], {}, demo(camera__fx=True)])}),
    Case("locate-huge-coordinates", ("locate", "{d}/p.json"), 2,
         files={"p.json": js(demo(camera__cx=F, camera__cy=F))}),
    # ---- locate: the views' fix times and the GPS bias model
    Case("locate-time-string", ("locate", "{d}/p.json"), 2,
         files={"p.json": js(timed_demo(("0", 10.0)))}),
    Case("locate-time-1e308", ("locate", "{d}/p.json"), 2,
         files={"p.json": js(timed_demo((0.0, F)))}),
    Case("locate-time-one-view", ("locate", "{d}/p.json"), 2,
         files={"p.json": js(timed_demo((0.0, None)))}),
    Case("locate-bias-tau-tiny", ("locate", "{d}/p.json"), 0, json_out=True,
         files={"p.json": js(timed_demo((0.0, 1e10), position_bias_fraction=1.0,
                                        position_bias_tau_s=1e-300))}),
    # ---- detect
    Case("detect-roi-nan", ("detect", "{d}/n.png", "--roi", "nan,0,10,10"), 2,
         files={"n.png": noise_png}),
    Case("detect-roi-inf", ("detect", "{d}/n.png", "--roi", "0,0,inf,inf"), 2,
         files={"n.png": noise_png}),
    Case("detect-expected-inf", ("detect", "{d}/n.png", "--expected-diameter", "inf"), 2,
         files={"n.png": noise_png}),
    Case("detect-expected-nan", ("detect", "{d}/n.png", "--expected-diameter", "nan"), 2,
         files={"n.png": noise_png}),
    Case("detect-huge-image", ("detect", "{d}/h.png"), 2,
         files={"h.png": lambda: png_header(20000, 20000)}),
    Case("detect-fifo", ("detect", "{d}/fifo"), 2, fifo="fifo"),
    Case("detect-dev-zero", ("detect", "/dev/zero"), 2, slow=True),
    Case("detect-directory", ("detect", "{d}"), 2),
    Case("detect-empty-file", ("detect", "{d}/e.png"), 2, files={"e.png": b""}),
    Case("detect-truncated", ("detect", "{d}/t.png", "--json"), 2, json_out=True,
         files={"t.png": lambda: noise_png()[:300]}),
    Case("detect-hough-noise", ("detect", "{d}/n.png", "--detector", "hough", "--json"), 0,
         json_out=True, files={"n.png": noise_png}, slow=True),
    Case("detect-config-yes", ("detect", "{d}/n.png", "--config", "{d}/d.yaml"), 2,
         files={"n.png": noise_png,
                "d.yaml": b"detect:\n  pattern:\n    min_contrast_dn: yes\n"}),
    Case("detect-target-string", ("detect", "{d}/n.png", "--target", "{d}/t.yaml"), 2,
         files={"n.png": noise_png, "t.yaml": b'target:\n  diameter_m: "1.0"\n'}),
    Case("detect-config-bomb", ("detect", "{d}/n.png", "--config", "{d}/d.yaml"), 2,
         files={"n.png": noise_png, "d.yaml": yaml_bomb().replace(b"sensors", b"detect")},
         slow=True),
    Case("detect-config-latin1", ("detect", "{d}/n.png", "--config", "{d}/d.yaml"), 2,
         files={"n.png": noise_png, "d.yaml": b"# \xe9\ndetect: {}\n"}),
    # ---- calibrate
    Case("chessboard-subpix-negative", ("calibrate", "chessboard", "{d}/n.png", "--pattern",
                                        "9x6", "--square-m", "0.025", "--subpix-window", "-3"),
         2, files={"n.png": noise_png}),
    Case("chessboard-pitch-inf", ("calibrate", "chessboard", "{d}/n.png", "--pattern", "9x6",
                                  "--square-m", "0.025", "--pixel-pitch-um", "inf"), 2,
         files={"n.png": noise_png}),
    Case("chessboard-max-rms-nan", ("calibrate", "chessboard", "{d}/n.png", "--pattern", "9x6",
                                    "--square-m", "0.025", "--max-rms-px", "nan"), 2,
         files={"n.png": noise_png}),
    Case("chessboard-min-images-negative", ("calibrate", "chessboard", "{d}/n.png",
                                            "--pattern", "9x6", "--square-m", "0.025",
                                            "--min-images", "-1"), 2,
         files={"n.png": noise_png}),
    Case("chessboard-huge-pattern", ("calibrate", "chessboard", "{d}/n.png", "--pattern",
                                     "100000x100000", "--square-m", "0.025"), 2,
         files={"n.png": noise_png}),
    Case("chessboard-huge-image", ("calibrate", "chessboard", "{d}/h.png", "--pattern", "9x6",
                                   "--square-m", "0.025"), 2,
         files={"h.png": lambda: png_header(20000, 20000)}),
    # found by the fuzz suite (tests/fuzz/test_fuzz_images.py)
    Case("chessboard-1x1-image", ("calibrate", "chessboard", "{d}/one.png", "--pattern", "4x3",
                                  "--square-m", "0.02", "--min-images", "1"), 2,
         files={"one.png": b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\x00\x00\x00\x01\x00\x00\x00"
                           b"\x01\x08\x00\x00\x00\x00:~\x9bU\x00\x00\x00\nIDAT\x08\x1dc`\x00"
                           b"\x00\x00\x02\x00\x01\xcf\xc85\xe5\x00\x00\x00\x00IEND\xaeB`\x82"}),
    Case("focal-empty-image", ("calibrate", "focal", "{d}/e.png", "--size-m", "1",
                               "--distance-m", "20"), 2, files={"e.png": b""}),
    Case("focal-huge-image", ("calibrate", "focal", "{d}/h.png", "--size-m", "1",
                              "--distance-m", "20"), 2,
         files={"h.png": lambda: png_header(20000, 20000)}),
    Case("focal-extreme-json", ("calibrate", "focal", "--size-m", "1e-300", "--distance-m",
                                "1e300", "--size-px", "1e300", "--json"), 2),
    Case("focal-sigma-inf-json", ("calibrate", "focal", "--size-m", "1", "--distance-m", "20",
                                  "--size-px", "48", "--sigma-px", "1e308", "--json"), 2),
    Case("focal-size-nan", ("calibrate", "focal", "--size-m", "nan", "--distance-m", "20",
                            "--size-px", "48"), 2),
    Case("focal-pitch-inf", ("calibrate", "focal", "--size-m", "1", "--distance-m", "20",
                             "--size-px", "48", "--pixel-pitch-um", "inf", "--json"), 2),
    Case("dlt-many-points", ("calibrate", "dlt", "{d}/p.csv"), 2, slow=True,
         files={"p.csv": lambda: dlt_csv(300_000)}),
    Case("dlt-robot-pose-1e300", ("calibrate", "dlt", "{d}/p.json"), 2,  # found by fuzzing
         files={"p.json": lambda: js({"points": [
             {"x": float(x), "y": float(y), "z": float(z), "u": 320 + 600 * x / z,
              "v": 240 + 600 * y / z} for x, y, z in
             ((-3, -2, 10), (2, -1, 12), (4, 3, 9), (-1, 4, 14), (0, 0, 11), (3, -4, 13),
              (-4, 1, 8), (1, 2, 15))], "robot_pose": {"easting_m": 1e300, "northing_m": 0.0,
                                                        "heading_deg": 0.0}})}),
    Case("dlt-max-rms-nan", ("calibrate", "dlt", "{d}/p.csv", "--max-rms-px", "nan"), 2,
         files={"p.csv": lambda: dlt_csv(12)}),
    Case("dlt-nested-json", ("calibrate", "dlt", "{d}/p.json"), 2,
         files={"p.json": nested(100_000)}),
    Case("dlt-string-number", ("calibrate", "dlt", "{d}/p.json"), 2,
         files={"p.json": js({"points": [{"x": "1", "y": 0, "z": 0, "u": 0, "v": 0}]})}),
    Case("dlt-bool-number", ("calibrate", "dlt", "{d}/p.json"), 2,
         files={"p.json": js({"points": [{"x": True, "y": 0, "z": 0, "u": 0, "v": 0}]})}),
    Case("dlt-latin1-csv", ("calibrate", "dlt", "{d}/p.csv"), 2,
         files={"p.csv": b"name,x,y,z,u,v\n\xe9,1,2,3,4,5\n"}),
    Case("dlt-huge-int-csv", ("calibrate", "dlt", "{d}/p.csv"), 2,
         files={"p.csv": b"x,y,z,u,v\n" + b"9" * 5000 + b",1,2,3,4\n"}),
    Case("dlt-camera-bomb", ("calibrate", "dlt", "{d}/p.csv", "--camera", "{d}/c.yaml"), 2,
         files={"p.csv": lambda: dlt_csv(12), "c.yaml": yaml_bomb().replace(b"sensors",
                                                                             b"camera")},
         slow=True),
    Case("dlt-dev-zero", ("calibrate", "dlt", "/dev/zero"), 2, slow=True),
    # ---- bench
    Case("bench-locate-seed-negative", ("bench", "locate", "--quick", "--seed", "-1",
                                        "--out", "{d}/o"), 2),
    Case("bench-locate-out-file", ("bench", "locate", "--quick", "--out", "{d}/f"), 2,
         files={"f": b"x"}),
    Case("bench-locate-out-unwritable", ("bench", "locate", "--quick", "--out",
                                         "/proc/avloc-out"), 2),
    Case("bench-vision-frames-negative", ("bench", "vision", "--quick", "--frames", "-1",
                                          "--out", "{d}/o"), 2),
    Case("bench-vision-seed-negative", ("bench", "vision", "--quick", "--seed", "-1",
                                        "--out", "{d}/o"), 2),
    Case("bench-vision-out-file", ("bench", "vision", "--quick", "--out", "{d}/f"), 2,
         files={"f": b"x"}),
    Case("bench-nav-seed-negative", ("bench", "nav", "--quick", "--seed", "-1", "--out",
                                     "{d}/o"), 2),
    Case("bench-nav-nees-negative", ("bench", "nav", "--quick", "--nees-runs", "-1", "--out",
                                     "{d}/o"), 2),
    Case("bench-nav-out-file", ("bench", "nav", "--quick", "--out", "{d}/f"), 2,
         files={"f": b"x"}),
]


def build(case: Case, directory: Path) -> tuple[list[str], bytes | None]:
    """Write the case's files into `directory`; its argv (with {d} filled in) and stdin."""
    import os
    for name, content in case.files.items():
        (directory / name).write_bytes(content() if callable(content) else content)
    if case.fifo:
        os.mkfifo(directory / case.fifo)
    return [a.replace("{d}", str(directory)) for a in case.argv], case.stdin

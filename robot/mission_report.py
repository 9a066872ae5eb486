"""What a finished (or stopped) mission leaves in its run folder.

- result.json: the keys of `avloc locate`'s result (when there is one) plus `views`,
  `run_dir`, `status` and `reason`, the predicted and achieved ellipse per planned view,
  and for a simulated run `truth` {easting, northing, up} and `error_m` (horizontal);
- target.geojson: the located point and its 95 % ellipse as a polygon (WGS84);
- plot.png: the path, the views, their bearing rays, the estimate, the ellipse, the truth;
- captures/: every capture, annotated with its detection.
Each is written from whatever the mission has, also after a failure.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from nav.geodesy import UtmZone, utm_to_latlon
from robot.mission import MissionOutcome
from robot.mission_core import decode_capture


def ellipse_points_en(center_en: tuple[float, float], ellipse: Mapping[str, float],
                      n: int = 72) -> np.ndarray:
    """(n + 1, 2) easting/northing of a 95 % ellipse (orientation clockwise from north),
    closed (the first point repeated)."""
    a, b = float(ellipse["semi_major_m"]), float(ellipse["semi_minor_m"])
    theta = math.radians(float(ellipse["orientation_deg"]))
    t = np.linspace(0.0, 2.0 * math.pi, n + 1)
    major = np.array([math.sin(theta), math.cos(theta)])   # heading-style direction
    minor = np.array([math.cos(theta), -math.sin(theta)])
    pts = (np.asarray(center_en, dtype=float)[None, :] + (a * np.cos(t))[:, None] * major
           + (b * np.sin(t))[:, None] * minor)
    pts[-1] = pts[0]
    return pts


def inside_ellipse(d_en: tuple[float, float], ellipse: Mapping[str, float]) -> bool:
    theta = math.radians(float(ellipse["orientation_deg"]))
    major = (math.sin(theta), math.cos(theta))
    minor = (math.cos(theta), -math.sin(theta))
    u = d_en[0] * major[0] + d_en[1] * major[1]
    v = d_en[0] * minor[0] + d_en[1] * minor[1]
    a, b = float(ellipse["semi_major_m"]), float(ellipse["semi_minor_m"])
    if a <= 0.0 or b <= 0.0:
        return False
    return (u / a) ** 2 + (v / b) ** 2 <= 1.0


def build_result(outcome: MissionOutcome, run_dir: Path,
                 truth_utm: tuple[float, float, float] | None = None) -> dict[str, Any]:
    core = outcome.core
    latest = core.latest
    out: dict[str, Any] = {}
    if latest is not None:
        out.update(latest.data)
    out["views"] = len(core.views)
    out["run_dir"] = str(run_dir)
    out["status"] = outcome.status
    out["reason"] = outcome.reason
    out["duration_s"] = outcome.duration_s
    out["path_m"] = outcome.path_m
    out["captures"] = core.captures
    out["last_command"] = list(outcome.last_command)
    if outcome.target_report is not None:
        out["target_report"] = dict(outcome.target_report)  # what the autopilot/GCS got
    out["plans"] = [{"view": p.view, "x_m": p.x_m, "y_m": p.y_m, "leg_m": p.leg_m,
                     "predicted_semi_major_m": p.predicted_semi_major_m,
                     "achieved_semi_major_m": p.achieved_semi_major_m} for p in outcome.plans]
    out["view_poses"] = [v.to_dict() for v in core.views]
    if core.frame is not None:
        out["utm"] = {"zone": core.frame.zone.zone, "hemisphere": core.frame.zone.hemisphere}
    if truth_utm is not None:
        out["truth"] = {"easting": truth_utm[0], "northing": truth_utm[1], "up": truth_utm[2]}
        if latest is not None:
            d = (out["easting"] - truth_utm[0], out["northing"] - truth_utm[1])
            out["error_m"] = math.hypot(*d)
            out["error_up_m"] = out["up"] - truth_utm[2]
            out["inside_ellipse_95"] = inside_ellipse((-d[0], -d[1]), out["ellipse_95"])
    return out


def json_ready(data: Any) -> Any:
    """Plain JSON data: numpy scalars to floats, non-finite floats to None (valid JSON)."""
    if isinstance(data, Mapping):
        return {str(k): json_ready(v) for k, v in data.items()}
    if isinstance(data, list | tuple):
        return [json_ready(v) for v in data]
    if isinstance(data, np.ndarray):
        return json_ready(data.tolist())
    if isinstance(data, np.generic):
        data = data.item()
    if isinstance(data, float) and not math.isfinite(data):
        return None
    return data


def write_json(path: Path, data: Any) -> None:
    """Write atomically (a reader never sees half a file)."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(json_ready(data), indent=1) + "\n", encoding="utf-8")
    tmp.replace(path)


def write_geojson(path: Path, result: Mapping[str, Any]) -> bool:
    """target.geojson when there is a located target (False otherwise)."""
    if "easting" not in result or "utm" not in result:
        return False
    zone = UtmZone(int(result["utm"]["zone"]), str(result["utm"]["hemisphere"]))
    lat, lon = utm_to_latlon(result["easting"], result["northing"], zone)
    ring = ellipse_points_en((result["easting"], result["northing"]), result["ellipse_95"])
    coords = [list(reversed(utm_to_latlon(float(e), float(n), zone))) for e, n in ring]
    props = {k: result[k] for k in ("easting", "northing", "up", "views", "status")
             if k in result}
    props.update({f"ellipse_95_{k}": v for k, v in result["ellipse_95"].items()})
    features = [
        {"type": "Feature", "geometry": {"type": "Point", "coordinates": [lon, lat]},
         "properties": {"name": "target", **props}},
        {"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [coords]},
         "properties": {"name": "95 % ellipse", **{f"ellipse_95_{k}": v for k, v
                                                   in result["ellipse_95"].items()}}},
    ]
    if "truth" in result:
        t = result["truth"]
        tlat, tlon = utm_to_latlon(t["easting"], t["northing"], zone)
        features.append({"type": "Feature",
                         "geometry": {"type": "Point", "coordinates": [tlon, tlat]},
                         "properties": {"name": "truth (simulator)"}})
    write_json(path, {"type": "FeatureCollection", "features": features})
    return True


def write_captures(directory: Path, outcome: MissionOutcome) -> list[Path]:
    """Each capture as a PNG with its detection drawn (rim ellipse, centre, box)."""
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    view_number = 0
    for capture, result in outcome.captures:
        image = decode_capture(capture)
        if image is None:
            continue
        bgr = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
        det = result.detection
        label = "not found"
        if det is not None:
            c = (float(det.center_px[0]), float(det.center_px[1]))
            ec = (float(det.ellipse_center_px[0]), float(det.ellipse_center_px[1]))
            cv2.ellipse(bgr, (ec, (float(det.axes_px[0]), float(det.axes_px[1])),
                              float(det.angle_deg)), (0, 255, 0), 1, cv2.LINE_AA)
            x0, y0, x1, y1 = (int(round(v)) for v in det.bbox)
            cv2.rectangle(bgr, (x0, y0), (x1, y1), (0, 200, 255), 1)
            cv2.drawMarker(bgr, (int(round(c[0])), int(round(c[1]))), (0, 0, 255),
                           cv2.MARKER_CROSS, 12, 1)
            label = f"({c[0]:.1f}, {c[1]:.1f}) d={det.diameter_px:.1f}px"
            if result.view is not None:
                view_number += 1
                label = f"view {view_number}: {label}"
        cv2.putText(bgr, f"capture {result.index} t={capture.t_s:.2f}s {label}", (6, 18),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 0), 1, cv2.LINE_AA)
        path = directory / f"capture_{result.index:03d}.png"
        cv2.imwrite(str(path), bgr)
        paths.append(path)
    return paths


def write_plot(path: Path, outcome: MissionOutcome, result: Mapping[str, Any]) -> bool:
    """plot.png in local metres about the start (matplotlib, Agg backend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    core = outcome.core
    if core.frame is None:
        return False
    e0, n0 = core.frame.origin_e_m, core.frame.origin_n_m
    fig, ax = plt.subplots(figsize=(7, 7), dpi=110)
    if outcome.path:
        p = np.array([(x, y) for _, x, y, _ in outcome.path])
        ax.plot(p[:, 0], p[:, 1], "-", color="tab:blue", lw=1.2, label="path (navigation)")
    if outcome.truth_path:
        q = np.array([(e - e0, n - n0) for _, e, n, _ in outcome.truth_path])
        ax.plot(q[:, 0], q[:, 1], ":", color="grey", lw=1.0, label="path (truth)")
    reach = 10.0
    if "local_east_m" in result:
        reach = max(reach, 1.3 * max(float(r) for r in result.get("ranges_m", [reach])))
    elif core.views:
        reach = 1.3 * max(v.range_prior_m for v in core.views)
    for i, v in enumerate(core.views):
        b = math.radians(v.bearing_deg)
        ax.plot([v.x_m, v.x_m + reach * math.sin(b)], [v.y_m, v.y_m + reach * math.cos(b)],
                "-", color="tab:orange", lw=0.8, alpha=0.8,
                label="bearing rays" if i == 0 else None)
        ax.plot(v.x_m, v.y_m, "o", color="tab:orange", ms=6)
        ax.annotate(f"view {i + 1}", (v.x_m, v.y_m), textcoords="offset points",
                    xytext=(5, -12), fontsize=8)
    for p in outcome.plans:
        ax.plot(p.x_m, p.y_m, "x", color="tab:purple", ms=7,
                label="planned viewpoints" if p is outcome.plans[0] else None)
    if "local_east_m" in result:
        cx, cy = result["local_east_m"], result["local_north_m"]
        ring = ellipse_points_en((cx, cy), result["ellipse_95"])
        ax.plot(ring[:, 0], ring[:, 1], "-", color="tab:red", lw=1.2, label="95 % ellipse")
        ax.plot(cx, cy, "+", color="tab:red", ms=12, mew=2, label="estimate")
    if "truth" in result:
        t = result["truth"]
        ax.plot(t["easting"] - e0, t["northing"] - n0, "*", color="tab:green", ms=12,
                label="truth")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east (m, from the first fix)")
    ax.set_ylabel("north (m)")
    title = f"avloc mission: {result.get('status', '?')}"
    if "error_m" in result:
        title += f", error {result['error_m']:.2f} m"
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return True


def write_report(run_dir: Path, outcome: MissionOutcome,
                 truth_utm: tuple[float, float, float] | None = None,
                 plot: bool = True, annotate: bool = True,
                 extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Write result.json, target.geojson, plot.png and captures/; return the result."""
    run_dir.mkdir(parents=True, exist_ok=True)
    result = build_result(outcome, run_dir, truth_utm)
    result.update(extra or {})
    files: dict[str, str] = {}
    if write_geojson(run_dir / "target.geojson", result):
        files["geojson"] = str(run_dir / "target.geojson")
    if annotate and outcome.captures:
        write_captures(run_dir / "captures", outcome)
        files["captures"] = str(run_dir / "captures")
    if plot and write_plot(run_dir / "plot.png", outcome, result):
        files["plot"] = str(run_dir / "plot.png")
    result["files"] = files
    write_json(run_dir / "result.json", result)
    return result

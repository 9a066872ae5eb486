"""`avloc locate FILE`: triangulate a target from two or more views (JSON in, JSON out).

FILE (or `-` for standard input) holds one problem (a JSON object) or a batch (a JSON
list of problems); the output is one result object or a list in the same order. The
problem schema and the result fields are documented in vision/locate.py and README.md.
A problem's missing `sigma` fields come from config/sensors.yaml (`--sensors` for
another file).

Exit status:
- 0: every problem located;
- 2: malformed input (bad JSON, a missing / non-numeric / NaN field, a non-positive
  focal length, a pixel far outside the image, one view only): one line on stderr that
  names the field, no traceback;
- 3: degenerate geometry (rays near parallel or meeting behind a camera, no bounded
  95 % region).
In a batch every problem is answered in place -- a failing one as {"error": "..."} --
and the results are printed; the exit status is then 0 if all succeeded, else 2 if any
problem was malformed, else 3. A summary line goes to stderr.
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import TYPE_CHECKING, Any

from config.errors import AvlocError, DegenerateGeometryError, InputError, bounded

if TYPE_CHECKING:
    from vision.locate import LocateResult

# The solver, numpy, pydantic and the JSON writer are imported once the input parses (or
# when a result is printed): a malformed file exits without loading them.


def solve(problem: Any, defaults: dict[str, Any], source: str) -> LocateResult:
    """One problem located, or an AvlocError (InputError / DegenerateGeometryError) whose
    message starts with `source`."""
    import numpy as np
    import pydantic

    from vision.locate import locate_data

    # A problem whose numbers defeat the computation itself (overflow, a singular system,
    # a model the perturbed inputs make invalid) is that problem's error, not a crash.
    numeric_failures = (ArithmeticError, ValueError, np.linalg.LinAlgError,
                        pydantic.ValidationError)
    try:
        result = locate_data(with_default_sigma(problem, defaults), source)
    except AvlocError as err:
        msg = str(err)
        if not msg.startswith(source):
            msg = f"{source}: {msg}"
        raise type(err)(msg) from None
    except numeric_failures as err:
        raise DegenerateGeometryError(
            f"{source}: cannot be computed with these numbers ({type(err).__name__}: "
            f"{bounded(str(err), 120)})") from None
    out = result.to_dict()
    if not _all_finite(out):
        raise DegenerateGeometryError(f"{source}: the result is not finite (the inputs are "
                                      "too extreme to locate the target)")
    return result


def _all_finite(data: Any) -> bool:
    if isinstance(data, float):
        return math.isfinite(data)
    if isinstance(data, dict):
        return all(_all_finite(v) for k, v in data.items() if k != "nonlinearity")
    if isinstance(data, list | tuple):
        return all(_all_finite(v) for v in data)
    return True


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE",
                        help="problem JSON (an object, or a list of objects for a batch); "
                             "'-' reads standard input")
    parser.add_argument("--format", choices=("json", "text"), default="json",
                        help="json (default) or text for a person")
    parser.add_argument("--sensors", metavar="YAML", default=None,
                        help="default sigmas for problems that omit them "
                             "(default: config/sensors.yaml)")


def read_problems(file: str) -> tuple[Any, str]:
    """Parsed JSON of FILE ('-' = stdin) and its name for messages, within the input
    limits of config/loader.py (size, nesting depth, integer digits)."""
    from config.loader import read_json

    return read_json(file)


def with_default_sigma(problem: Any, defaults: dict[str, Any]) -> Any:
    """The problem with its missing `sigma` fields taken from `defaults`."""
    if not isinstance(problem, dict):
        return problem
    sigma = problem.get("sigma")
    if sigma is None:
        return {**problem, "sigma": dict(defaults)}
    if isinstance(sigma, dict):
        return {**problem, "sigma": {**defaults, **sigma}}
    return problem          # malformed: let the schema say so


def _text(result: LocateResult, utm: Any) -> list[str]:
    zone = ""
    if isinstance(utm, dict) and "zone" in utm:
        zone = f"  (UTM {utm['zone']}{utm.get('hemisphere', 'N')})"
    e = result.ellipse_95
    lines = [f"  target     E {result.easting:.3f}  N {result.northing:.3f}  "
             f"U {result.up:.3f} m{zone}"]
    if result.latitude is not None:
        lines.append(f"             lat {result.latitude:.7f}  lon {result.longitude:.7f}")
    lines.append(f"  95 % ellipse  {e.semi_major_m:.2f} m x {e.semi_minor_m:.2f} m, "
                 f"major axis {e.orientation_deg:.1f} deg from north")
    ranges = ", ".join(f"view {i + 1} {r:.2f} +- {s:.2f} m" for i, (r, s)
                       in enumerate(zip(result.ranges_m, result.range_sigma_m, strict=True)))
    lines.append(f"  ranges     {ranges}")
    lines.append(f"  geometry   triangulation angle {result.triangulation_angle_deg:.2f} deg, "
                 f"reprojection rms {result.reprojection_rms_px:.2f} px")
    nl = "n/a" if result.nonlinearity is None else f"{result.nonlinearity:.3f}"
    lines.append(f"  covariance {result.covariance_method} (nonlinearity {nl}; headings "
                 f"{result.heading_reference})")
    return lines


def run(args: argparse.Namespace) -> int:
    data, source = read_problems(args.file)
    from config.compose import load_sensors
    from tools.jsonout import dumps

    defaults = load_sensors(args.sensors).locate_sigma()
    if isinstance(data, dict):
        result = solve(data, defaults, source)
        if args.format == "json":
            print(dumps(result.to_dict()))
        else:
            print("\n".join([f"{source}:"] + _text(result, data.get("utm"))))
        return 0
    if not isinstance(data, list):
        raise InputError(f"{source}: <top>: expected a problem object or a list of them "
                         f"(got {type(data).__name__})")
    outputs: list[dict[str, Any]] = []
    text_lines: list[str] = []
    codes: list[int] = []
    for i, item in enumerate(data):
        where = f"{source}[{i}]"
        try:
            result = solve(item, defaults, where)
        except AvlocError as err:
            msg = str(err)
            outputs.append({"error": msg})
            text_lines.append(f"problem {i}: error: {msg}")
            codes.append(err.exit_code)
            continue
        outputs.append(result.to_dict())
        text_lines += [f"problem {i}:"] + _text(result, item.get("utm"))
    if args.format == "json":
        print(dumps(outputs))
    else:
        print("\n".join(text_lines))
    if not codes:
        return 0
    print(f"avloc locate: {len(codes)} of {len(data)} problems failed "
          f"(see their \"error\" entries)", file=sys.stderr)
    return 2 if 2 in codes else max(codes)

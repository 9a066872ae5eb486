"""Run every hostile case as a subprocess and print which break the contract.

    .venv/bin/python -m tests.fuzz.run_hostile [--timeout S] [NAME-SUBSTRING...]

(The numbers of issue #8's closing note come from this: before and after the fixes.)
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from tests.fuzz.contract import run_subprocess, violations
from tests.fuzz.hostile_cases import CASES, build


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("names", nargs="*")
    parser.add_argument("--timeout", type=float, default=60.0)
    parser.add_argument("--source", type=Path, default=None,
                        help="run the avloc of this source tree (e.g. an old commit)")
    args = parser.parse_args()
    broken = 0
    cases = [c for c in CASES if not args.names or any(n in c.name for n in args.names)]
    for case in cases:
        with tempfile.TemporaryDirectory() as tmp:
            argv, stdin = build(case, Path(tmp))
            out = run_subprocess(argv, stdin, timeout_s=args.timeout,
                                 cwd=args.source)
        bad = violations(out, json_out=case.json_out, expect=case.expect)
        broken += bool(bad)
        last = (out.stderr.strip().splitlines() or [""])[-1][:150]
        print(f"{'BROKEN' if bad else 'ok    '} {case.name:34s} exit {out.code} "
              f"{out.seconds:6.1f} s  {'; '.join(bad)[:120]}  | {last}", flush=True)
    print(f"{broken} of {len(cases)} cases break the contract")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

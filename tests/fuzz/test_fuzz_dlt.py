"""Fuzz `avloc calibrate dlt`: control-point JSON mutated, CSV text mutated."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given

from tests.fuzz.conftest import fuzz_settings
from tests.fuzz.contract import run_main, violations
from tests.fuzz.hostile_cases import dlt_csv
from tests.fuzz.strategies import bytes_mutation, mutated


def _points() -> dict:
    rng = np.random.default_rng(3)
    w = rng.uniform(-5, 5, (8, 3))
    w[:, 2] += 12
    uv = w[:, :2] / w[:, 2:3] * 600 + 320
    return {"points": [{"x": a, "y": b, "z": c, "u": u, "v": v, "name": f"m{i}"}
                       for i, ((a, b, c), (u, v)) in enumerate(zip(w.tolist(), uv.tolist(),
                                                                   strict=True))],
            "robot_pose": {"easting_m": 0.0, "northing_m": 0.0, "heading_deg": 0.0}}


POINTS = _points()
CSV = dlt_csv(10)


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("dlt")


def _check(path: Path) -> None:
    out = run_main(["calibrate", "dlt", str(path), "--json"])
    assert violations(out, json_out=out.code == 0) == [], out.stderr[-400:]


@fuzz_settings(10, 0.003)
@given(mutated(POINTS))
def test_mutated_json(folder: Path, doc) -> None:
    path = folder / "p.json"
    path.write_text(json.dumps(doc))
    _check(path)


@fuzz_settings(8, 0.002)
@given(bytes_mutation(CSV))
def test_mutated_csv(folder: Path, data: bytes) -> None:
    path = folder / "p.csv"
    path.write_bytes(data)
    _check(path)

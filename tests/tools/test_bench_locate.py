"""`avloc bench locate --quick`: runs in seconds, prints and writes its table."""

from __future__ import annotations

import json

from tools import cli


def test_quick_bench_writes_report(tmp_path, capsys) -> None:
    assert cli.main(["bench", "locate", "--quick", "--json", "--out", str(tmp_path)]) == 0
    payload = json.loads(capsys.readouterr().out)
    rows = {r["scenario"]: r for r in payload["rows"]}
    assert set(rows) == {"two_view_linear", "three_view_linear", "small_angle_fallback",
                         "unequal_ranges_linear"}
    # each path is the one it claims to time
    assert rows["two_view_linear"]["methods"] == "linear 20"
    assert rows["small_angle_fallback"]["methods"] == "monte_carlo 20"
    assert rows["unequal_ranges_linear"]["methods"] == "linear 20"
    for r in rows.values():
        assert r["single_median_ms"] > 0 and r["single_p90_ms"] >= r["single_median_ms"]
        assert r["batch_n"] == 20 and r["batch_total_s"] > 0
    md = (tmp_path / "bench_locate.md").read_text()
    assert "single_median_ms" in md and "small_angle_fallback" in md
    assert json.loads((tmp_path / "bench_locate.json").read_text())["rows"] == payload["rows"]


def test_table_output(tmp_path, capsys) -> None:
    assert cli.main(["bench", "locate", "--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "| scenario" in out and "written to" in out

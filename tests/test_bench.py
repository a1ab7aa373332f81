"""The benchmark harness: ``bakekit bench --quick`` writes a table and a chart with real measurements."""
import json

from bakekit.bench import available_suites


def test_quick_bench_of_normal_writes_table_and_chart(invoke, tmp_path):
    result = invoke("bench", "normal", "--quick", "-o", tmp_path / "b", "--json")
    assert result.exit_code == 0, result.stderr
    summary = json.loads(result.stdout)
    names = sorted(o["path"].rsplit("/", 1)[1] for o in summary["outputs"])
    assert names == ["bench.csv", "bench.json", "bench.md", "bench.png"]
    data = json.loads((tmp_path / "b" / "bench.json").read_text())
    methods = {r["method"] for r in data["rows"] if r["suite"] == "normal"}
    assert {"central", "central4", "sobel", "scharr", "spectral"} <= methods
    assert "cpus" in data["machine"]
    for r in data["rows"]:
        if r["method"] == "spectral" and r.get("field") == "x":
            assert r["error"] < 1e-4  # a measurement, not a placeholder
    assert (tmp_path / "b" / "bench.png").read_bytes()[:4] == b"\x89PNG"


def test_unknown_suite_is_a_usage_error(invoke, tmp_path):
    from conftest import assert_one_line_error

    assert "normal" in available_suites()
    assert_one_line_error(invoke("bench", "nosuch", "-o", tmp_path), 2, "unknown suite 'nosuch'")

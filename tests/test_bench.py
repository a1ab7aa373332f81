"""The benchmark harness: one real quick run checked against known values, and the report's own logic.

Bench runs (timings) stay out of the unit suite; the one smoke run here is the normal suite at its quick
size, and what it checks are its measured errors against their analytic values.
"""
import json
import sys

import numpy as np
import pytest

from bakekit_cli.bench import SUITES
from bakekit_cli.bench.normal import MARGIN
from bakekit_cli.bench.atlas import crossings, curve, fails_text
from bakekit_cli.bench.report import NOISE_BAND, compare_runs, markdown, pareto_front, suite_columns


def central_mean_error_deg(cycles_per_texel: float, slope_deg: float, texels: int = 4096, margin: int = 0) -> float:
    """Mean angular error of central differences on ``h = A sin(w x)`` (steepest slope ``s = tan(slope_deg)``)
    over the texel centres ``x = c + 0.5`` (``margin`` texels left out at each end): the stencil measures the slope times sin(w)/w, so the error at
    phase ``w x`` is ``atan(s cos wx) - atan(s sin(w)/w cos wx)``."""
    w = 2 * np.pi * cycles_per_texel
    s = np.tan(np.radians(slope_deg))
    phase = w * (np.arange(margin, texels - margin) + 0.5)
    return float(np.degrees(np.abs(np.arctan(s * np.cos(phase)) - np.arctan(s * np.sin(w) / w * np.cos(phase)))).mean())


def test_quick_bench_of_normal_measures_the_known_errors(invoke, tmp_path):
    # an earlier run in which central took 100 s and erred by 1 deg: --compare must call it faster and changed
    note = "float heights, x sinusoid, 1/32 cycles per texel, steepest slope 45 deg"
    old = {"machine": {}, "rows": [{"suite": "normal", "method": "central", "size": 128, "field": "x", "note": note,
                                    "compute_s": 100.0, "mpix": 0.016384, "error": 1.0}]}
    (tmp_path / "old.json").write_text(json.dumps(old))
    result = invoke("bench", "normal", "--quick", "-o", tmp_path / "b", "--json", "--compare", tmp_path / "old.json")
    assert result.exit_code == 0, result.stderr
    summary = json.loads(result.stdout)
    names = sorted(o["path"].rsplit("/", 1)[1] for o in summary["outputs"])
    assert names == ["atlas.png", "bench-normal.png", "bench.csv", "bench.json", "bench.md"]
    data = json.loads((tmp_path / "b" / "bench.json").read_text())
    rows = {(r["method"], r.get("field")): r for r in data["rows"] if r.get("field")}
    # central differences on the 1/32-cycle x sinusoid at 45 deg: the closed form above (float32 rounding aside)
    expected = central_mean_error_deg(1 / 32, 45.0, texels=128, margin=MARGIN)
    assert rows[("central", "x")]["error"] == pytest.approx(expected, rel=2e-3)
    assert rows[("spectral", "x")]["error"] < 1e-4  # exact up to float32 on a tileable sinusoid
    assert rows[("central4", "x")]["error"] < expected / 50  # fourth order: (w^2/6)^2 against w^2/6
    # the atlas: central crosses the 0.1 deg tolerance where the closed form does, between grid points
    freq = next(c for c in data["atlas"] if c["family"] == "height methods vs frequency" and c["method"] == "central")
    lo, hi = 0.005, 0.05
    assert lo < freq["crossing"] < hi
    assert central_mean_error_deg(freq["crossing"] * 0.8, 45.0) < 0.1 < central_mean_error_deg(freq["crossing"] * 1.25, 45.0)
    text = (tmp_path / "b" / "bench.md").read_text()
    assert "## normal" in text and "## Stability atlas" in text and "fails" in text
    changes = summary["stats"]["compare"]
    assert changes["matched"] == 1 and [c["key"].split(" | ")[1] for c in changes["faster"]] == ["central"]
    assert changes["faster"][0]["ratio"] < 0.01 and changes["error_changed"][0]["new"] == pytest.approx(expected, rel=2e-3)
    assert "## Changes since the previous run" in text
    assert (tmp_path / "b" / "atlas.png").read_bytes()[:4] == b"\x89PNG"


def test_unknown_suite_is_a_usage_error(invoke, tmp_path):
    from conftest import assert_one_line_error

    assert "normal" in SUITES
    assert_one_line_error(invoke("bench", "nosuch", "-o", tmp_path), 2, "unknown suite 'nosuch'")


def test_without_matplotlib_bench_says_the_install_command(invoke, tmp_path, monkeypatch):
    from conftest import assert_one_line_error

    monkeypatch.setitem(sys.modules, "matplotlib", None)  # `import matplotlib` now raises ImportError
    assert_one_line_error(invoke("bench", "normal", "--quick", "-o", tmp_path / "b"), 2,
                          "pip install 'bakekit[bench]'")
    assert not (tmp_path / "b").exists()


def test_compare_with_a_file_that_is_not_a_bench_json(invoke, tmp_path):
    from conftest import assert_one_line_error

    (tmp_path / "old.json").write_text('{"not": "rows"}')
    assert_one_line_error(invoke("bench", "normal", "--compare", tmp_path / "old.json", "-o", tmp_path / "b"), 2,
                          "not a bench.json")
    assert not (tmp_path / "b").exists()


def _row(method, seconds, error=0.5, size=256):
    return {"suite": "normal", "method": method, "size": size, "compute_s": seconds, "encode_s": None,
            "mpix": size * size / 1e6, "error": error, "error_unit": "mean angular error, deg"}


def test_compare_flags_only_changes_beyond_the_noise_band():
    old = {"rows": [_row("a", 1.0), _row("b", 1.0), _row("c", 1.0), _row("d", 1.0, error=0.5), _row("gone", 1.0),
                    _row("tiny", 0.001), dict(_row("other suite", 1.0), suite="cubemap")],
           "path": "old.json"}
    new = [_row("a", 1.0 * NOISE_BAND * 1.1), _row("b", 1.0 / (NOISE_BAND * 1.1)), _row("c", 1.2),
           _row("d", 1.0, error=0.6), _row("added", 1.0), _row("tiny", 0.005)]
    changes = compare_runs(old, new)
    assert [c["key"].split(" | ")[1] for c in changes["slower"]] == ["a"]
    assert [c["key"].split(" | ")[1] for c in changes["faster"]] == ["b"]
    assert changes["slower"][0]["ratio"] == pytest.approx(NOISE_BAND * 1.1, rel=1e-3)
    assert [c["key"].split(" | ")[1] for c in changes["error_changed"]] == ["d"]
    assert changes["too_short_to_judge"] == 1  # 1 ms -> 5 ms: timer noise, not a change
    # only the suites this run measured are compared (cubemap was not run)
    assert changes["matched"] == 5 and changes["only_new"] == 1 and changes["only_old"] == 1


def test_pareto_front_keeps_only_points_nothing_beats():
    points = [(1.0, 5.0), (2.0, 1.0), (3.0, 2.0), (0.5, 9.0), (4.0, 0.5)]
    assert pareto_front(points) == [(0.5, 9.0), (1.0, 5.0), (2.0, 1.0), (4.0, 0.5)]


def test_atlas_crossing_of_a_power_law_is_exact_in_log_space():
    x = np.geomspace(0.01, 1.0, 9)
    c = curve("f", "normal", "m", "cycles per texel", x, 10 * x**2, "deg", tolerance=0.1)
    assert c["crossing"] == pytest.approx(0.1, rel=1e-9)  # 10 x^2 = 0.1 at x = 0.1
    assert c["fails"] == "beyond 0.1 cycles per texel"
    # failing when the condition is too small, then holding (a ray distance too short)
    assert fails_text([1, 2, 4], [1.0, 0.01, 0.01], 0.1, "units").startswith("below ")
    assert [w for _, w in crossings([1, 2, 3, 4], [1, 0.01, 0.01, 1], 0.1)] == ["down", "up"]
    assert fails_text([1, 2], [0.01, 0.02], 0.1, "units").startswith("nowhere up to 2 units")
    assert fails_text([1, 2], [1.0, 2.0], 0.1, "units").startswith("everywhere tested")


def test_each_suite_table_holds_only_its_own_columns():
    rows = [_row("a", 1.0), dict(_row("b", 1.0), p99_deg=0.9),
            {"suite": "cubemap", "method": "f", "size": 8, "compute_s": 1.0, "encode_s": None, "mpix": 1.0,
             "error": 0.1, "error_unit": "max abs", "source": "16x8"}]
    assert "source" not in suite_columns("normal", rows[:2]) and "p99_deg" in suite_columns("normal", rows[:2])
    text = markdown(rows, [], {"cpus": 2})
    normal_part = text.split("## cubemap")[0]
    assert "p99 deg" in normal_part and "source" not in normal_part


def test_absent_peers_are_skipped_with_the_install_line(monkeypatch):
    from bakekit_cli.bench import peers

    monkeypatch.setitem(sys.modules, "cv2", None)
    monkeypatch.setitem(sys.modules, "py360convert", None)
    monkeypatch.setattr(peers.shutil, "which", lambda name: None)
    rows = peers.run(quick=True)
    assert [r["method"].rsplit("(", 1)[1] for r in rows] == ["OpenCV)", "py360convert)", "Filament cmgen)"]
    assert all(r["skipped"] for r in rows)
    assert "pip install 'bakekit[bench-peers]'" in rows[0]["skipped"] and "libfilament-tools" in rows[2]["skipped"]
    text = markdown(rows, [], {"cpus": 2})
    assert text.count("pip install 'bakekit[bench-peers]'") == 2 and "| peer" not in text


def test_report_files_replace_an_earlier_report_together_or_not_at_all(tmp_path, monkeypatch):
    """A failure while the report is written (here the chart) leaves the earlier report whole: its files are
    one output set, published together, and no temporary is left."""
    pytest.importorskip("matplotlib")
    from bakekit_cli.bench import report
    from bakekit_cli.bench.harness import machine_description

    rows = [{"suite": "normal", "method": "central", "size": 64, "compute_s": 0.01, "encode_s": None, "mpix": 0.004,
             "error": 0.5, "error_unit": "deg"}]
    folder = tmp_path / "b"
    outputs, _ = report.write_report(rows, [], folder, machine_description())
    assert sorted(p.name for p in folder.iterdir()) == ["bench-normal.png", "bench.csv", "bench.json", "bench.md"]
    assert all(o["bytes"] == (folder / o["path"].rsplit("/", 1)[1]).stat().st_size for o in outputs)
    before = {p.name: p.read_bytes() for p in folder.iterdir()}

    def broken_chart(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(report, "suite_chart", broken_chart)
    rows[0]["error"] = 0.25
    with pytest.raises(Exception):
        report.write_report(rows, [], folder, machine_description())
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before

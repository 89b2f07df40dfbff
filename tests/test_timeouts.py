"""scripts/timeouts.py: where an evaluation's searches were given up, from hand-made per-world records."""

import importlib.util
import json
from pathlib import Path

_SPEC = importlib.util.spec_from_file_location("timeouts", Path(__file__).parents[1] / "scripts" / "timeouts.py")
timeouts = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(timeouts)


def _report(tmp_path):
    # Each world's step limit 175 (a start 10 m off: ceil((3 x 10 m + 20 s x 2 m/s) / 0.4 m)).
    worlds = {
        "cap": [175] * 6,
        "outcome": ["found", "found", "timed_out", "timed_out", "crashed", "found"],
        "steps": [40, 150, 175, 175, 12, 100],
        "start_distance_m": [10.0, 10.0, 10.0, 10.0, 10.0, 10.0],
        "final_distance_m": [1.0, 1.5, 30.0, 8.0, 20.0, 1.2],
        "belief_near_person": [1.0, 0.9, 0.05, 0.8, 0.3, 1.0],
        "conditions/detect_p0": [0.6, 0.7, 0.65, 0.9, 0.95, 0.8],
    }
    report = {"policies": {"infotaxis": {"per_world": worlds}}}
    path = tmp_path / "eval.json"
    path.write_text(json.dumps(report))
    return path


def test_the_timeouts_by_condition_toward_the_cap_and_whether_the_filter_held_the_person(tmp_path, capsys):
    assert timeouts.main([str(_report(tmp_path))]) == 0
    out = capsys.readouterr().out
    # p0 in three bins of 0.6-0.95: (0.6, 0.7, 0.65) with one timeout, (0.8) none, (0.9, 0.95) one.
    assert "| detect_p0 | 0.6-0.717: 0.333 (3) | 0.717-0.833: 0.000 (1) | 0.833-0.95: 0.500 (2) |" in out
    # Cap 175: by 44 steps one of six found; by 87, still one; by 131, two; by 175, three.
    assert "| infotaxis | 0.833 | 0.833 | 0.667 | 0.500 |" in out
    # Two timeouts: one with the belief lost (0.05), one held (0.8); final distances 30 and 8 m.
    assert "| infotaxis | 2 | 0.50 | 0.50 | 19.0 |" in out


def test_a_file_that_is_not_a_report_is_one_line_and_exit_2(tmp_path, capsys):
    (tmp_path / "x.json").write_text("{}")
    assert timeouts.main([str(tmp_path / "x.json")]) == 2
    assert capsys.readouterr().err.startswith("timeouts: error: ")
    assert timeouts.main([str(_report(tmp_path)), "--policies", "agent"]) == 2

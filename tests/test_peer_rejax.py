"""benchmarks/peer_rejax.py's --plot-from: a benchmark run in parts plots as one figure, and a file that is not
a saved run is refused with one line and exit code 2."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "benchmarks" / "peer_rejax.py"


@pytest.fixture(scope="module")
def peer_rejax():
    sys.path.insert(0, str(SCRIPT.parent))
    try:
        import peer_rejax

        yield peer_rejax
    finally:
        sys.path.remove(str(SCRIPT.parent))


def run(algo, settings, success):
    return {"algo": algo, "settings": settings, "curve": [{"t_s": 10.0, "success": success}]}


def saved(tmp_path, name, ours, rejax, sb3=None):
    path = tmp_path / name
    path.write_text(json.dumps({"result": {}, "ours": ours, "rejax": rejax, "sb3": sb3, "screened": []}))
    return str(path)


def test_merged_rows_take_ours_from_the_first_file_and_each_algorithm_once(peer_rejax, tmp_path):
    ours_a, ours_b = {"curve": [{"t_s": 5.0, "success": 1.0}]}, {"curve": [{"t_s": 6.0, "success": 0.9}]}
    first = saved(tmp_path, "a.json", ours_a, [run("dqn", "num_envs=64", 0.7), run("pqn", "defaults", 0.0)])
    second = saved(tmp_path, "b.json", ours_b, [run("ppo", "defaults", 0.4), run("dqn", "defaults", 0.3)],
                   sb3=run("sb3", "ours", 0.02))  # fmt: skip
    rows = peer_rejax.merged_rows([first, second])
    assert [name for name, _ in rows] == [
        "sourceseek_jax (ours)",
        "rejax dqn (num_envs=64)",
        "rejax pqn (defaults)",
        "rejax ppo (defaults)",
        "SB3 DQN (our learner's settings)",
    ]
    assert rows[0][1]["curve"][0]["t_s"] == 5.0  # the first file's ours, not the second's
    assert rows[1][1]["curve"][0]["success"] == 0.7  # the first file's dqn


@pytest.mark.parametrize("content", [None, "not json", json.dumps({"ours": {}})])
def test_plot_from_refuses_what_is_not_a_saved_run(tmp_path, content):
    path = tmp_path / "run.json"
    if content is not None:
        path.write_text(content)
    out = tmp_path / "out"
    done = subprocess.run([sys.executable, str(SCRIPT), "--plot-from", str(path), "--out", str(out)],
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert done.returncode == 2
    error = done.stderr.strip().splitlines()[-1]
    assert error.startswith("peer_rejax.py: error: --plot-from: ") and str(path) in error
    assert not out.exists()  # nothing written

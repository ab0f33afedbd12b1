"""The examples/planner air race and benchmarks/report.py, on small settings.

A small seeded course (three gates, one unknown obstacle across one of the two legs, 100 nodes per cycle):
with the PSP edge check the drone reaches the last gate without touching any obstacle; the same
planner without the check flies through the unknown obstacle. `report.py --quick` writes its files.
"""

from __future__ import annotations

import importlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PLANNER = ROOT / "examples" / "planner"


@pytest.fixture(scope="module")
def air_race():  # type: ignore[no-untyped-def]
    sys.path.insert(0, str(PLANNER))
    try:
        yield importlib.import_module("air_race")
    finally:
        sys.path.remove(str(PLANNER))


def test_small_course_psp_avoids_the_unknown_obstacle(air_race, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    assert air_race.main(["--seed", "3", "--out", str(tmp_path), "--nodes", "100", "--gates", "3",
                          "--unknown", "1", "--no-plots"]) == 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["reached_last_gate_with_psp"], m
    assert m["collisions_with_psp"] == 0, m
    assert m["collisions_without_psp"] >= 1, m
    assert m["unknown_obstacles_hit_without_psp"] >= 1, m
    assert m["edges_scored_total"] > 0 and m["edges_scored_per_second"] > 0


def test_lidar_sees_an_obstacle_and_the_classifier_learns_it(air_race) -> None:  # type: ignore[no-untyped-def]
    import numpy as np
    from belief import Classifier
    from world import lidar_scan

    obstacle = np.array([[40.0, 0.0, 10.0]])
    scan = lidar_scan(np.zeros(2), obstacle, np.random.default_rng(0))
    hits = scan.points()
    assert len(hits) > 5 and np.all(np.abs(np.hypot(*(hits - [40.0, 0.0]).T) - 10.0) < 2.0)
    clf = Classifier()
    clf.add_scan(scan, np.zeros((0, 3)))
    clf.fit(np.zeros(2), np.random.default_rng(0))
    p = clf.prob_free(np.array([[30.0, 0.0], [-40.0, 0.0], [0.0, 50.0]]))
    assert p[0] < 0.1 and p[1] > 0.9 and p[2] > 0.9


def test_report_quick_writes_its_files(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "report.py"), "--out", str(tmp_path), "--quick",
                        "--lengths", "10", "--examples", "fig1,fig2"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    for name in ("fig4.png", "fig4.md", "fig4.json"):
        assert (tmp_path / name).stat().st_size > 0
    data = json.loads((tmp_path / "fig4.json").read_text())
    assert data["results"]["fig1"]["10"]["bound_above_truth"] == 0

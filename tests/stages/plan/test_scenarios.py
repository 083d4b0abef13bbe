"""Scenario data and the on_free_path placement."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.core.arm.chain import forward_kinematics
from pipeline.core.vocabulary.errors import DataError
from pipeline.stages.plan.obstacles import min_distances
from pipeline.stages.plan.scenarios import load_scenarios, place_on_free_path
from testkit.pipeline_helpers import REPO
from testkit.planner import GEOMETRY, poses


def test_paper_tables_load() -> None:
    data = load_scenarios(REPO / "conf/plan/paper.yaml")
    assert sorted(data.poses) == ["T1", "T2", "T3", "T4"]
    np.testing.assert_allclose(data.poses["T4"][1], [0.65, -0.78, -0.12, 2.18, -1.52, 0.57, 0.59])
    assert data.obstacles["T1"][2].tolist() == [[-167, 200, 323, 40], [-89, 96, 436, 40]]
    assert data.paper["M"]["T1"]["2"] == 3


def test_placement_is_on_the_path_clear_of_start_goal_and_of_each_other() -> None:
    q0, qf = poses("T4")
    q = np.linspace(q0, qf, 80)
    pts = forward_kinematics(q, GEOMETRY).points_mm
    start, goal = pts[0], pts[-1]
    c1 = place_on_free_path(np.array([-35.0, 202, 310]), 40.0, pts, start, goal)
    c2 = place_on_free_path(np.array([-35.0, 202, 310]), 40.0, pts, start, goal, placed=np.array([[*c1, 40.0]]))
    assert min_distances(q, GEOMETRY, c1[None])[0] < 1.0 and min_distances(q, GEOMETRY, c2[None])[0] < 1.0
    assert np.linalg.norm(c1 - c2) >= 80.0 - 1e-9
    for c in (c1, c2):
        assert min_distances(q[[0, -1]], GEOMETRY, c[None])[0] > 40.0
    with pytest.raises(DataError, match="no point of the free-motion path"):
        place_on_free_path(c1, 2000.0, pts, start, goal)

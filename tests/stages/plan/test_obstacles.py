"""Eq. (18-19): segment distances, the two potential forms, analytic gradients.

The fused FK is tested in tests/core/arm/test_chain.py.
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from pipeline.core.arm.chain import forward_kinematics
from pipeline.stages.plan.obstacles import ObstacleField, potential_terms, segment_distances
from testkit.planner import GEOMETRY


def test_segment_distance_is_the_distance_to_the_segment_not_the_joints(rng) -> None:
    q = rng.uniform(-1.0, 1.0, size=(5, 7))
    pts = forward_kinematics(q, GEOMETRY).points_mm
    # A centre 20 mm off the middle of the forearm: far from every joint centre, close to the segment.
    mid = 0.5 * (pts[:, 1] + pts[:, 2])
    centres = mid[:1] + np.array([[0.0, 0.0, 20.0]])
    sd = segment_distances(pts[:1], centres)
    s = np.linspace(0, 1, 20001)[:, None]
    brute = [np.linalg.norm(pts[0, a] + s * (pts[0, a + 1] - pts[0, a]) - centres[0], axis=1).min() for a in range(3)]
    assert_allclose(sd.distance_mm[0, 0], brute, atol=1e-3)
    assert sd.distance_mm[0, 0, 1] <= 20.0 + 1e-9
    assert np.linalg.norm(pts[0] - centres[0], axis=1).min() > 100.0


@pytest.mark.parametrize("form", ["penetration", "literal"])
@pytest.mark.parametrize("tau", [2.0, 0.0])
def test_potential_gradient_matches_finite_differences(rng, form, tau) -> None:
    q = np.linspace([-0.3, -0.6, -0.8, 0.5, -1.2, 0.2, 0.6], [-0.3, 0.3, -0.4, 0.4, -0.7, 0.4, 0.2], 30)
    pts = forward_kinematics(q, GEOMETRY).points_mm
    centres = np.array([pts[15, 2] + [10.0, 0, 0], pts[5, 1] + [0, 0, 150.0]])
    field = ObstacleField(centres, np.array([50.0, 60.0]), form=form, kappa=10.0, softmin_mm=tau)
    P, g, m = field.potential(q, GEOMETRY)
    assert np.isfinite(P) and m.shape == (2,)
    for _ in range(3):
        dq = rng.normal(size=q.shape) * 1e-6
        fd = (field.potential(q + dq, GEOMETRY, gradient=False)[0]
              - field.potential(q - dq, GEOMETRY, gradient=False)[0]) / 2
        assert_allclose((g * dq).sum(), fd, rtol=1e-4, atol=1e-14)


def test_literal_form_is_flat_inside_and_penetration_form_pushes_out() -> None:
    R = np.array([50.0])
    inside = np.array([20.0])
    v_lit, g_lit = potential_terms(inside, R, "literal", 10.0)
    assert g_lit[0] == 0.0 and v_lit[0] == pytest.approx(1 / 50.0**2)
    v_pen, g_pen = potential_terms(inside, R, "penetration", 10.0)
    assert g_pen[0] < 0 and v_pen[0] > v_lit[0]  # deeper costs more, so the gradient points outwards
    # Outside, both are eq. (18)'s 1/m^2; the penetration form is C1 at the surface.
    for form in ("literal", "penetration"):
        v, g = potential_terms(np.array([80.0]), R, form, 10.0)
        assert v[0] == pytest.approx(1 / 80.0**2) and g[0] == pytest.approx(-2 / 80.0**3)
    lo = potential_terms(np.array([50.0 - 1e-7]), R, "penetration", 10.0)
    hi = potential_terms(np.array([50.0 + 1e-7]), R, "penetration", 10.0)
    assert_allclose(lo[0], hi[0], rtol=1e-6) and assert_allclose(lo[1], hi[1], rtol=1e-4)

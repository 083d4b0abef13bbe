"""The closed-form pose guess (pipeline.core.markers.chain) for supports of fewer than three markers."""

from __future__ import annotations

import numpy as np

from pipeline.core.markers.chain import MarkerChain, full_support_frames, pose_from_supports
from pipeline.core.markers.models import NOMINAL_PARAMS, RigidSupportMarkerModel
from testkit.arm_synthetic import LIMITS, trajectory

#: Plug-in Gait-like supports: two markers on the upper arm and the forearm, one on the hand (support-local mm).
SPARSE = {
    "upper_arm": np.array([[-10.0, 10.0, 5.0], [-3.0, 150.0, -16.0]]),
    "forearm": np.array([[12.0, 80.0, 30.0], [12.0, 80.0, -30.0]]),
    "hand": np.array([[15.0, 15.0, -20.0]]),
}


def test_sparse_supports_are_fitted_with_their_joint_centres(rng: np.random.Generator) -> None:
    """Two markers and the joint centre fix a segment: q1-q5 exact; one hand marker gives q6, q7 roughly."""
    model = RigidSupportMarkerModel(layouts_mm=SPARSE)
    chain = MarkerChain.from_model(model, NOMINAL_PARAMS)
    q = trajectory(rng, 200)
    markers = model.predict(q, NOMINAL_PARAMS)
    guess = pose_from_supports(markers, chain, LIMITS[:, 0], LIMITS[:, 1])
    np.testing.assert_allclose(guess[:, :5], q[:, :5], atol=1e-6)
    assert np.percentile(np.abs(guess[:, 5:] - q[:, 5:]), 90) < 0.25  # rad: the least turn, not the joints' order
    # A frame shows the hand when its one marker is seen; the forearm needs both of its two.
    markers[3, 4] = np.nan
    markers[5, 2] = np.nan
    shows = full_support_frames(markers, chain)
    assert not shows[3] and not shows[5] and shows[np.r_[0:3, 4, 6:200]].all()

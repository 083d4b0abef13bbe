"""A subject's stacked trials and the check of a trial's trunk reference (pipeline.core.markers.subject)."""

from __future__ import annotations

import numpy as np

from pipeline.core.markers.subject import absent_reference


def test_absent_reference_names_the_markers_missing_in_every_frame() -> None:
    reference = np.random.default_rng(3).normal(size=(50, 4, 3))
    names = ("STRN", "LSHO1", "RSHO1", "RSHO2")
    assert absent_reference(reference, names) == ()
    reference[:, 0] = np.nan  # the sternum gone throughout
    reference[:49, 2] = np.nan  # seen in one frame: present
    reference[:, 3, 1] = np.nan  # one coordinate missing in every frame is a missing sample too
    assert absent_reference(reference, names) == ("STRN", "RSHO2")

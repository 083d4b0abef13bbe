"""Suspect label swaps from a cluster's mutual distances (pipeline.core.markers.swaps)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pipeline.core.markers.models import HAND_LAYOUT_MM, UPPER_ARM_LAYOUT_MM
from pipeline.core.markers.swaps import describe_permutation, find_swap

#: An irregular 4-marker skin cluster, mm (no two pairs at the same distance).
CLUSTER_MM = np.array([[-20.0, 120.0, 45.0], [22.0, 125.0, 47.0], [-16.0, 180.0, 44.0], [18.0, 185.0, 50.0]])
NAMES = ("RUAR1", "RUAR2", "RUAR3", "RUAR4")


def moving(layout: np.ndarray, n: int = 300, noise_mm: float = 0.5, seed: int = 0) -> np.ndarray:
    """The layout carried through ``n`` random rigid poses, with marker noise, shape (n, m, 3)."""
    rng = np.random.default_rng(seed)
    R = Rotation.random(n, random_state=seed).as_matrix()
    return (np.einsum("nij,mj->nmi", R, layout) + rng.normal(0.0, 300.0, (n, 1, 3))
            + rng.normal(0.0, noise_mm, (n, len(layout), 3)))


def relabelled(x: np.ndarray, labels: list[int], carry: list[int], frames: slice = slice(None)) -> np.ndarray:
    """``x`` with the markers ``carry`` written under the labels ``labels`` over ``frames``."""
    y = x.copy()
    y[frames, labels] = x[frames, carry]
    return y


@pytest.mark.parametrize("layout", [CLUSTER_MM, HAND_LAYOUT_MM, UPPER_ARM_LAYOUT_MM])
def test_a_clean_cluster_raises_no_suspicion(layout: np.ndarray) -> None:
    assert find_swap(moving(layout), layout, 10.0) is None


def test_two_labels_swapped_in_part_of_a_trial_are_found() -> None:
    x = relabelled(moving(CLUSTER_MM), [0, 2], [2, 0], slice(120, None))
    found = find_swap(x, CLUSTER_MM, 10.0)
    assert found is not None and found.permutation == (2, 1, 0, 3)
    assert describe_permutation(found.permutation, NAMES) == "RUAR1<->RUAR3"
    assert (found.n_frames, found.n_frames_total) == (180, 300)
    assert found.before_mm > 20.0 and found.after_mm < 1.5


def test_four_labels_permuted_and_a_cycle_are_named() -> None:
    x = relabelled(moving(CLUSTER_MM), [0, 1, 2, 3], [1, 0, 3, 2])  # two swaps: all four markers
    found = find_swap(x, CLUSTER_MM, 10.0)
    assert found is not None and describe_permutation(found.permutation, NAMES) == "RUAR1<->RUAR2, RUAR3<->RUAR4"
    x = relabelled(moving(CLUSTER_MM), [0, 1, 3], [1, 3, 0])  # RUAR1 carries RUAR2's marker, and so on
    found = find_swap(x, CLUSTER_MM, 10.0)
    assert found is not None and describe_permutation(found.permutation, NAMES) == "RUAR1->RUAR2->RUAR4->RUAR1"


def test_a_swap_in_a_six_marker_support_with_gaps_is_found() -> None:
    names = tuple(f"upper_arm_{i}" for i in range(1, 7))
    x = relabelled(moving(UPPER_ARM_LAYOUT_MM), [1, 4], [4, 1])
    x[::7, 3] = np.nan  # one marker often occluded
    x[::11] = np.nan  # frames without the cluster
    found = find_swap(x, UPPER_ARM_LAYOUT_MM, 10.0)
    assert found is not None and describe_permutation(found.permutation, names) == "upper_arm_2<->upper_arm_5"
    assert found.n_frames_total == 300 - len(range(0, 300, 11))


def test_a_marker_that_moved_on_the_skin_is_no_swap() -> None:
    x = moving(CLUSTER_MM)
    x[100:, 1] += 25.0  # RUAR2 displaced: the distances disagree, but no relabelling explains it
    found = find_swap(x, CLUSTER_MM, 10.0)
    assert found is not None and found.permutation is None
    assert 180 <= found.n_frames <= 200 and found.after_mm > 5.0  # a few frames turn the shift along no pair


def test_a_longer_cluster_permutes_its_worst_markers() -> None:
    rng = np.random.default_rng(4)
    layout = rng.uniform(-60.0, 60.0, (8, 3))
    x = relabelled(moving(layout), [2, 6], [6, 2])
    found = find_swap(x, layout, 10.0)
    assert found is not None and found.permutation == (0, 1, 6, 3, 4, 5, 2, 7)


def test_identity_is_described_as_none() -> None:
    assert describe_permutation((0, 1, 2), ("a", "b", "c")) == "none"

"""Options of the fpca stage (per-joint functional PCA, paper eq. 5-8)."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from pipeline.config.checks import require


class Representation(StrEnum):
    """What the functional PCA of :mod:`pipeline.core.motion.functional_pca` works on."""

    grid = "grid"  # the normalised samples themselves
    bspline = "bspline"  # a cubic B-spline fit with fpca.n_basis functions


@dataclass
class FpcaConfig:
    """How each joint's functional principal components are computed.

    See :mod:`pipeline.core.motion.functional_pca`. That ``n_components`` is
    below ``normalize.n_samples`` (and ``n_basis`` not above it) is checked by
    the fpca stage's ``validate``, which sees both sections.
    """

    n_components: int = 8  # s_max: components S_1..S_smax kept per joint
    # grid: the normalised samples | bspline: cubic B-spline fit with n_basis functions
    representation: Representation = Representation.grid
    n_basis: int = 20  # bspline only: number of B-spline basis functions
    smoothing: float = 0.0  # roughness penalty: weight of the integrated squared 2nd derivative (0: none)
    figure_components: int = 4  # components drawn in the Fig. 5 figure (the paper shows fPC1-fPC4)

    def __post_init__(self) -> None:
        require(self.n_components >= 1, "fpca.n_components", self.n_components, "must be at least 1")
        if self.representation == Representation.bspline:
            require(self.n_basis > self.n_components, "fpca.n_basis", self.n_basis,
                    f"must exceed fpca.n_components={self.n_components}")
        require(self.smoothing >= 0, "fpca.smoothing", self.smoothing, "must be >= 0")
        require(self.figure_components >= 0, "fpca.figure_components", self.figure_components, "must be >= 0")

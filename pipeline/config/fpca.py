"""Options of the fpca stage (per-joint functional PCA, paper eq. 5-8)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class FpcaConfig:
    """How each joint's functional principal components are computed.

    See :mod:`pipeline.stages.fpca.functional_pca`.
    """

    n_components: int = 8  # s_max: components S_1..S_smax kept per joint
    representation: str = "grid"  # grid: the normalised samples | bspline: cubic B-spline fit with n_basis functions
    n_basis: int = 20  # bspline only: number of B-spline basis functions
    smoothing: float = 0.0  # roughness penalty: weight of the integrated squared 2nd derivative (0: none)
    figure_components: int = 4  # components drawn in the Fig. 5 figure (the paper shows fPC1-fPC4)

"""Synthetic subjects: bone lengths, shoulder offset and marker-support placement."""

from __future__ import annotations

from typing import cast

import numpy as np

from pipeline.config.synth import SubjectsConfig
from pipeline.core.markers.models import NOMINAL_PARAMS, PARAM_NAMES
from pipeline.core.vocabulary.types import FloatArray


def draw_subject_params(rng: np.random.Generator, cfg: SubjectsConfig) -> FloatArray:
    """Draw one subject's 14 model parameters (order :data:`PARAM_NAMES`).

    Bone lengths are correlated normals clipped to the adult ranges; the
    shoulder offset and each support's placement scatter around the nominal
    (first manual estimate) values.
    """
    p = NOMINAL_PARAMS.copy()
    shared = rng.normal()
    rho = cfg.length_correlation
    z_ua = rho * shared + np.sqrt(1 - rho**2) * rng.normal()
    z_fa = rho * shared + np.sqrt(1 - rho**2) * rng.normal()
    # The ranges are [low, high] lists.
    p[0] = np.clip(cfg.l_ua_mean_mm + cfg.l_ua_sd_mm * z_ua, *cast("tuple[float, float]", cfg.l_ua_range_mm))
    p[1] = np.clip(cfg.l_fa_mean_mm + cfg.l_fa_sd_mm * z_fa, *cast("tuple[float, float]", cfg.l_fa_range_mm))
    p[2:5] += rng.normal(0.0, 1.0, 3) * np.asarray(cfg.shoulder_sd_mm)
    for i in range(3):
        base = 5 + 3 * i
        p[base] += rng.normal(0.0, cfg.support_along_sd_mm)
        p[base + 1] += rng.normal(0.0, cfg.support_angle_sd_rad)
        p[base + 2] += rng.normal(0.0, cfg.support_radial_sd_mm)
    assert len(p) == len(PARAM_NAMES)
    return p

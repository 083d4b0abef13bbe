"""Array type aliases shared by the whole package (shapes and units go in docstrings)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

#: Float64 array; every length is in mm and every angle in rad unless a name says otherwise.
FloatArray = NDArray[np.float64]
#: Integer index or count array.
IntArray = NDArray[np.int64]
#: Boolean mask array.
BoolArray = NDArray[np.bool_]

__all__ = ["BoolArray", "FloatArray", "IntArray"]

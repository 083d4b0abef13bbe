"""numba's decorators with the types they have in this package (numba leaves them unannotated).

Only compiled modules import this (it imports numba): the arm's kernel, the
rigid-body fits, the chest-plate residuals and the marker chain's support
counts. The dispatchers are numba's own; the names only give mypy their types.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

from numba import njit
from numba.extending import intrinsic

_F = TypeVar("_F", bound=Callable[..., Any])

#: ``numba.njit(**options)``: a decorator whose dispatcher is called like the function it compiles.
typed_njit: Callable[..., Callable[[Callable[..., Any]], Any]] = njit
#: ``numba.extending.intrinsic``, for a three-float function callable from compiled code (the kernel's FMA).
typed_intrinsic: Callable[[Callable[..., Any]], Callable[[float, float, float], float]] = intrinsic


def cached_njit(func: _F) -> _F:
    """``numba.njit(cache=True)(func)``, typed as ``func``.

    The dispatcher compiles ``func`` on its first call (or loads it from
    numba's on-disk cache) and is called as ``func`` is, from numpy or from
    other compiled code.
    """
    return cast(_F, typed_njit(cache=True)(func))

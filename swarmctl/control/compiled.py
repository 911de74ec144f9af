"""numba as the control math uses it: each kernel compiles when its module is imported, for float64 only, from
numba's on-disk cache after the first time, so nothing compiles in flight."""

from __future__ import annotations

from collections.abc import Callable

import numba
import numpy as np

__all__ = ["ufunc"]

_vectorize: Callable[..., Callable[[Callable[..., float]], Callable[..., np.ndarray]]] = numba.vectorize


def ufunc(signature: str) -> Callable[[Callable[..., float]], Callable[..., np.ndarray]]:
    """A decorator: the scalar function as a numpy ufunc (elementwise, broadcasting) for ``signature`` only."""
    return _vectorize([signature], cache=True)

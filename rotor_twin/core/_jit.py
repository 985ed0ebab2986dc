"""The one place that sets numba's defaults for the core's kernels.

``fastmath`` stays off (reductions keep IEEE order, results match the numpy reference bit for
bit where the order is the same). Caching to disk is on unless ``ROTOR_TWIN_NUMBA_CACHE=0``.
"""
from __future__ import annotations

import os

import numba

CACHE = os.environ.get("ROTOR_TWIN_NUMBA_CACHE", "1") not in ("0", "false", "no")


# For kernels whose inner loops are dot products: allow reassociation (and fused multiply-add) so
# that LLVM can vectorise the reductions; NaN and infinity semantics stay strict, so the
# divergence checks (isfinite) still work. Results change in the last bits only.
REDUCE = {"reassoc", "contract"}


def njit(*args, **kwargs):
    """numba.njit with the project's defaults (fastmath off, cache switchable)."""
    kwargs.setdefault("fastmath", False)
    kwargs.setdefault("cache", CACHE)
    kwargs.setdefault("nogil", True)
    return numba.njit(*args, **kwargs)

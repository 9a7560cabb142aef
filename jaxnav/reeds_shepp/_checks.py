"""Validation of concrete inputs of the public functions (traced inputs are not checked):
``ValueError`` naming the field."""

from __future__ import annotations

import math
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxnav.reeds_shepp._numerics import float_dtype

# --------------------------------------------------------------------------------------
# Validation (concrete inputs only)
# --------------------------------------------------------------------------------------


def _concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def check_array(name, x, shape=None, ndim=None):
    if not _concrete(x):
        return None
    try:
        a = np.asarray(x)
    except Exception as err:  # pragma: no cover - exotic inputs
        raise ValueError(f"{name} must be an array, got {type(x).__name__}") from err
    if a.dtype.kind not in "iuf":  # bools, text, objects, complex
        raise ValueError(f"{name} must be real numbers, got dtype {a.dtype}")
    if shape is not None and a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    if ndim is not None and a.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimension(s), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a}")
    return a


def check_pose(name, p):
    check_array(name, p, shape=(3,))


def check_positive(name, v):
    a = check_array(name, v, shape=())
    if a is not None and not a > 0:
        raise ValueError(f"{name} must be > 0, got {a}")


def check_scale(start, goal, turning_radius):
    """Refuse goals so far away (in turning radii) that the word formulas would overflow.

    The formulas square the goal's coordinates in the start frame divided by ``r``; beyond
    ``sqrt(finfo.max) / 16`` (8e152 in float64, 1e18 in float32) they return NaN.
    """
    if not all(_concrete(a) for a in (start, goal, turning_radius)):
        return
    dtype = float_dtype(start, goal)
    shift = np.abs(np.asarray(goal, np.float64)[:2] - np.asarray(start, np.float64)[:2])
    with np.errstate(over="ignore", divide="ignore"):
        scale = float(np.sum(shift) / np.float64(turning_radius))
    limit = math.sqrt(float(jnp.finfo(dtype).max)) / 16
    if not scale <= limit:
        raise ValueError(
            f"turning_radius too small for the distance: |goal - start| / turning_radius = "
            f"{scale:.3g} exceeds {limit:.3g}, the limit of {np.dtype(dtype).name}"
        )


def check_path(path):
    if not isinstance(path, Sequence) or len(path) < 2:
        raise ValueError("path must be a Path or a (steer, lengths) pair")
    steer, lengths = path[0], path[1]
    s = check_array("path.steer", steer, ndim=1)
    ln = check_array("path.lengths", lengths, ndim=1)
    if s is not None and ln is not None and s.shape != ln.shape:
        raise ValueError(f"path.steer {s.shape} and path.lengths {ln.shape} must match")
    if s is not None and not np.all(np.isin(s, (-1, 0, 1))):
        raise ValueError(f"path.steer must be -1, 0 or +1, got {s}")
    return jnp.asarray(steer), jnp.asarray(lengths)


def check_int(name, n, minimum):
    if isinstance(n, bool) or not isinstance(n, int | np.integer):
        raise ValueError(f"{name} must be a Python int, got {n!r}")
    if n < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {n}")

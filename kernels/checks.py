"""The checks at the kernels' Python face: one clear ``ValueError`` naming the bad argument."""

import numpy as np

__all__ = ["real_array", "bool_mask", "triangle_indices"]


def real_array(x, name: str, shape: tuple, *, dtype=np.float64, finite: bool = True) -> np.ndarray:
    """``x`` as a contiguous ``dtype`` array of ``shape``, or ValueError.

    An axis given as ``None`` or a name (``"N"``, shown in the message) may have any size.

    Real (integer or floating) input only; with ``finite``, no NaN or infinity.
    """
    x = np.asarray(x)
    if x.ndim != len(shape) or any(isinstance(s, int) and s != d for s, d in zip(shape, x.shape)):
        want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name} must have shape {want}, got {x.shape}")
    if not (np.issubdtype(x.dtype, np.floating) or np.issubdtype(x.dtype, np.integer)):
        raise ValueError(f"{name} must be real numbers, got dtype {x.dtype}")
    if finite and not np.isfinite(x).all():
        raise ValueError(f"{name} contains NaN or infinite values")
    return np.ascontiguousarray(x, dtype)


def bool_mask(mask, name: str = "mask") -> np.ndarray:
    """A non-empty 2-D bool numpy array, or ValueError."""
    if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_:
        raise ValueError(f"{name} must be a bool numpy array, got "
                         f"{getattr(mask, 'dtype', type(mask).__name__)}")
    if mask.ndim != 2 or mask.size == 0:
        raise ValueError(f"{name} must be a non-empty 2-D (H, W) array, got shape {mask.shape}")
    return mask


def triangle_indices(triangles, n: int) -> np.ndarray:
    """int32 (T, 3) vertex indices into ``n`` vertices, or ValueError."""
    triangles = np.asarray(triangles)
    if triangles.ndim != 2 or triangles.shape[1] != 3:
        raise ValueError(f"triangles must have shape (T, 3), got {triangles.shape}")
    if triangles.size and not np.issubdtype(triangles.dtype, np.integer):
        raise ValueError(f"triangles must be integer vertex indices, got dtype {triangles.dtype}")
    if triangles.dtype == np.int32:     # one pass: as unsigned, negatives wrap past n
        outside = triangles.size and triangles.view(np.uint32).max() >= n
    else:
        outside = triangles.size and (triangles.min() < 0 or triangles.max() >= n)
    if outside:
        raise ValueError(f"triangles index vertices outside [0, {n})")
    return np.ascontiguousarray(triangles, np.int32)

"""Input validation shared by the public boundary of every module.

Each check raises a ``ValueError`` that names the argument and says what was expected, so a user
sees the mistake where they made it rather than as a shape error deep inside a solver.
"""
from __future__ import annotations

import torch

FLOAT_DTYPES = (torch.float32, torch.float64)


def as_float_tensor(name: str, x, *, dtype: torch.dtype | None = None,
                    device: torch.device | str | None = None) -> torch.Tensor:
    """Return ``x`` as a floating tensor without copying a float32/float64 tensor.

    Lists and numpy arrays become float64 tensors (or ``dtype`` when given). Integer or other
    dtypes are rejected, since silently casting them hides mistakes.
    """
    if isinstance(x, torch.Tensor):
        if x.dtype not in FLOAT_DTYPES:
            raise ValueError(f"{name}: expected a float32 or float64 tensor, got dtype {x.dtype}")
        t = x
    else:
        try:
            t = torch.as_tensor(x, dtype=dtype or torch.float64)
        except (TypeError, ValueError, RuntimeError) as exc:
            raise ValueError(f"{name}: expected a float array, could not convert it ({exc})") from None
    if dtype is not None and t.dtype != dtype:
        t = t.to(dtype)
    if device is not None:
        t = t.to(device)
    return t


def check_finite(name: str, x: torch.Tensor) -> torch.Tensor:
    """Reject NaN and Inf entries."""
    if not bool(torch.isfinite(x).all()):
        bad = int((~torch.isfinite(x)).sum())
        raise ValueError(f"{name}: expected finite values, found {bad} NaN/Inf entries")
    return x


def check_matrix(name: str, x, cols: int | None = None, *, min_rows: int = 1,
                 dtype: torch.dtype | None = None, device=None) -> torch.Tensor:
    """Validate a (rows, cols) float matrix of finite values and return it as a tensor.

    Args:
        name: argument name used in the error message.
        x: array-like of shape (rows, cols).
        cols: required number of columns, or None for any.
        min_rows: the fewest rows accepted.
    """
    t = as_float_tensor(name, x, dtype=dtype, device=device)
    if t.dim() != 2:
        want = f"(B, {cols})" if cols is not None else "a 2-D (B, n)"
        raise ValueError(f"{name}: expected shape {want}, got {tuple(t.shape)}")
    if cols is not None and t.shape[1] != cols:
        raise ValueError(f"{name}: expected {cols} columns (shape (B, {cols})), got shape {tuple(t.shape)}")
    if t.shape[0] < min_rows:
        raise ValueError(f"{name}: expected at least {min_rows} rows, got {t.shape[0]}")
    return check_finite(name, t)


def check_states(name: str, x, dim: int | None = None, *, like: torch.Tensor | None = None,
                 like_name: str = "start") -> torch.Tensor:
    """Validate a (B, D) float32/float64 tensor of finite states; one (D,) state becomes (1, D).

    Args:
        name: argument name used in the error message.
        x: the states.
        dim: the required D (a model's or a robot's state dimension), or None for any (or like's).
        like: optional (B, D) states x must match in B, D, dtype and device (a start for a goal).
        like_name: like's argument name, for the message.
    """
    if like is not None and dim is None:
        dim = like.shape[1]
    want = f"(B, {dim})" if dim is not None else "(B, D)"
    if not isinstance(x, torch.Tensor) or x.dtype not in FLOAT_DTYPES:
        raise ValueError(f"{name}: expected a float32 or float64 tensor of shape {want}")
    if x.dim() == 1:
        x = x[None]
    if x.dim() != 2 or (dim is not None and x.shape[1] != dim):
        where = f" (or ({dim},)) for a D={dim} state space" if dim is not None else ""
        raise ValueError(f"{name}: expected shape {want}{where}, got {tuple(x.shape)}")
    if like is not None:
        if x.dtype != like.dtype or x.device != like.device:
            raise ValueError(f"{name}: expected dtype {like.dtype} on {like.device} like "
                             f"{like_name}, got {x.dtype} on {x.device}")
        if x.shape[0] != like.shape[0]:
            raise ValueError(f"{name}: expected {like.shape[0]} states like {like_name}, "
                             f"got {x.shape[0]}")
    return check_finite(name, x)

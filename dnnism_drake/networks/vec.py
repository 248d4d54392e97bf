"""Column-major vectorisation and the identities the adaptation laws rely on.

The dissertation's vec stacks the COLUMNS of a matrix (Notation; Def. 3.1); numpy's
default row-major order is wrong here, so every function below says ``order="F"``.
"""

from __future__ import annotations

import numpy as np


def vec(A) -> np.ndarray:
    """vec(A): the columns of ``A`` stacked into one vector (Def. 3.1).

    Example: ``vec([[a, b, c], [d, e, f]]) = [a, d, b, e, c, f]``.
    """
    return np.asarray(A).reshape(-1, order="F")


def unvec(a, rows: int, cols: int) -> np.ndarray:
    """vec^-1(a) into a ``rows`` x ``cols`` matrix, column-major (3.13).

    (3.13) writes it as ``(vec(I_q)^T ⊗ I_p)(I_q ⊗ a)``; this is the same map.
    """
    a = np.asarray(a)
    if a.size != rows * cols:
        raise ValueError(f"unvec: a has {a.size} entries; expected rows*cols = {rows * cols}")
    return a.reshape((rows, cols), order="F")


def unvec_formula(a, rows: int, cols: int) -> np.ndarray:
    """vec^-1 computed literally as (3.13): ``(vec(I_q)^T ⊗ I_p)(I_q ⊗ a)``; for tests."""
    a = np.asarray(a, dtype=float).reshape(-1, 1)
    return np.kron(vec(np.eye(cols)).reshape(1, -1), np.eye(rows)) @ np.kron(np.eye(cols), a)


def kron_vec_identity(A, B, C) -> tuple[np.ndarray, np.ndarray]:
    """Both sides of Lemma 5.1, ``vec(A B C) = (C^T ⊗ A) vec(B)``; for tests."""
    A, B, C = (np.asarray(M, dtype=float) for M in (A, B, C))
    return vec(A @ B @ C), np.kron(C.T, A) @ vec(B)


def oriented_product(matrices) -> np.ndarray | None:
    """Def. 5.1: ``prod_{i=1}^{N} A_i = A_N A_{N-1} ... A_1`` (largest index on the left).

    Returns ``None`` for an empty list (the identity of unspecified size).
    """
    result = None
    for A in matrices:
        result = np.asarray(A) if result is None else np.asarray(A) @ result
    return result

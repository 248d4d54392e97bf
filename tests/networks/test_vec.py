"""Column-major vec / vec^-1 (Def. 3.1, (3.13)), Lemma 5.1, the oriented product (Def. 5.1), Prop. 5.1."""

import numpy as np
import pytest

from dnnism_drake.networks import kron_vec_identity, oriented_product, unvec, vec
from dnnism_drake.networks.vec import unvec_formula


def test_def_3_1_example():
    # vec([[a b c], [d e f]]) = [a d b e c f]^T
    A = np.array([["a", "b", "c"], ["d", "e", "f"]])
    assert vec(A).tolist() == ["a", "d", "b", "e", "c", "f"]


def test_3_13_example_and_formula():
    # a = [a..f], p = 3, q = 2 -> [[a d], [b e], [c f]]
    a = np.array(list("abcdef"))
    assert unvec(a, 3, 2).tolist() == [["a", "d"], ["b", "e"], ["c", "f"]]
    x = np.arange(1.0, 7.0)
    np.testing.assert_array_equal(unvec_formula(x, 3, 2), [[1, 4], [2, 5], [3, 6]])
    rng = np.random.default_rng(0)
    for p, q in ((1, 1), (2, 5), (4, 3), (7, 7)):
        v = rng.normal(size=p * q)
        np.testing.assert_allclose(unvec_formula(v, p, q), unvec(v, p, q), rtol=0, atol=0)


def test_round_trips():
    rng = np.random.default_rng(1)
    for p, q in ((3, 4), (1, 6), (5, 1)):
        A = rng.normal(size=(p, q))
        np.testing.assert_array_equal(unvec(vec(A), p, q), A)
        v = rng.normal(size=p * q)
        np.testing.assert_array_equal(vec(unvec(v, p, q)), v)
    assert not np.array_equal(vec(np.arange(6).reshape(2, 3)), np.arange(6).reshape(2, 3).reshape(-1))
    with pytest.raises(ValueError, match="rows\\*cols"):
        unvec(np.zeros(5), 2, 3)


def test_lemma_5_1_on_random_matrices():
    rng = np.random.default_rng(2)
    for _ in range(10):
        p, q, r, s = rng.integers(1, 6, size=4)
        A, B, C = rng.normal(size=(p, q)), rng.normal(size=(q, r)), rng.normal(size=(r, s))
        lhs, rhs = kron_vec_identity(A, B, C)
        np.testing.assert_allclose(lhs, rhs, rtol=1e-12, atol=1e-12)


def test_oriented_product_puts_the_largest_index_on_the_left():
    rng = np.random.default_rng(3)
    A1, A2, A3 = (rng.normal(size=(3, 3)) for _ in range(3))
    np.testing.assert_allclose(oriented_product([A1, A2, A3]), A3 @ A2 @ A1)
    np.testing.assert_array_equal(oriented_product([A1]), A1)
    assert oriented_product([]) is None  # the identity of unspecified size
    # non-square chain: A_i maps R^{n_i} to R^{n_{i+1}}
    B1, B2 = rng.normal(size=(4, 2)), rng.normal(size=(3, 4))
    assert oriented_product([B1, B2]).shape == (3, 2)


def test_prop_5_1_column_expansion():
    # A b = Σ_i A^(i) b_i, the identity behind the per-head Ψ̂ Jacobian (5.37)
    rng = np.random.default_rng(4)
    A, b = rng.normal(size=(3, 4)), rng.normal(size=4)
    np.testing.assert_allclose(A @ b, sum(A[:, i] * b[i] for i in range(4)))
    np.testing.assert_allclose(A @ b, np.kron(b, np.eye(3)) @ vec(A))  # Lemma 5.1 with C = b

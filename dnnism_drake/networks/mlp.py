"""The multilayer perceptron of Sec. 3.1.1 in the dissertation's augmented notation.

Notation (3.4)-(3.6). A network with ``k`` hidden layers has ``k + 1`` weight matrices
V_0 .. V_k. The layer sizes L_j count the constant "bias unit": L_0 = n_in + 1 and
L_j = (activations of hidden layer j) + 1. With x_h = [x; 1]::

    Φ_0 = V_0^T x_h,   Φ_j = V_j^T φ_j(Φ_{j-1}),  j = 1..k,   output Φ(x) = Φ_k

    φ_j(a) = [ς(a_1 .. a_{L_j - 1}); a_{L_j}]       (activation on all but the last entry)
    V_j ∈ R^{L_j x L_{j+1}},  V_j^T = [[W_j^T, b_j], [0^T, 1]]   for j < k
    V_k ∈ R^{L_k x n_out},    V_k^T = [W_k^T, b_k]

Parameters are one flat vector θ = [vec(V_0); ...; vec(V_k)] with the COLUMN-major vec
of the dissertation, so that θ can live in a Drake discrete state and the blocks of θ
are exactly the vectors the projection (5.50)-(5.55) acts on. Column ``c`` of V_j is the
contiguous slice ``[c L_j, (c + 1) L_j)`` of its block; an output head (3.14)-(3.16), a
group of columns of V_k, is therefore contiguous too.

Jacobians. Λ_j = ∂Φ_k/∂vec(V_j) = Ξ_j (I_{L_{j+1}} ⊗ φ_j^T) with the oriented product
Ξ_j = V_k^T φ_k' ... V_{j+1}^T φ_{j+1}' (5.26). The adaptation laws (5.45)-(5.49) need
only Λ_j^T s for one cotangent s per step; :meth:`Mlp.vjp` computes it by backprop,
``vec(φ_j δ_j^T)`` with δ_k = s and δ_{j-1} = φ_j' ⊙ (V_j δ_j), at O(Σ L_j L_{j+1}) cost.
:meth:`Mlp.jacobians` builds the explicit Λ_j with Kronecker products, as the
dissertation's complexity analysis (Sec. 5.4.1) does; it is kept for tests and for the
timing study.

The structural last column [0 ... 0 1]^T of V_j (j < k) is, by default, not adapted
(``adapt_bias_carrier=False``): the literal laws would adapt it too, turning the bias unit
into a learned linear neuron (spec P10). The ideal weights have the same fixed column, so
the Lyapunov argument is unchanged. ``adapt_bias_carrier=True`` is the literal variant.
"""

from __future__ import annotations

import dataclasses

import numpy as np

_ACTIVATIONS = ("tanh", "sigmoid")


@dataclasses.dataclass(frozen=True)
class Mlp:
    """Shape and activation of a DNN estimator; its weights are a separate flat vector.

    Args:
        n_in: input size (L_0 = n_in + 1).
        hidden: number of activations of each hidden layer, e.g. ``(16, 16, 16)`` (k = 3).
            "16 neurons" in the dissertation is read as 16 activations plus the bias unit
            (L_j = 17) [UNSURE in the text; spec-ch5 §2.4].
        n_out: output size (n for a drift network, m^2 for vec(B)).
        heads: sizes of the output heads (3.14)-(3.16), summing to ``n_out``; the
            projection treats each head as its own block. Default: one head.
        activation: ``"tanh"`` (default; C^1 and Lipschitz as Ass. 5.5 requires; the
            Ch. 5 experiments do not name one, Ch. 9 uses tanh) or ``"sigmoid"``.
        adapt_bias_carrier: adapt the structural last column of V_j, j < k (literal
            laws); default False, see the module docstring.
    """

    n_in: int
    hidden: tuple[int, ...]
    n_out: int
    heads: tuple[int, ...] | None = None
    activation: str = "tanh"
    adapt_bias_carrier: bool = False

    def __post_init__(self):
        hidden = tuple(int(h) for h in self.hidden)
        object.__setattr__(self, "hidden", hidden)
        if int(self.n_in) < 1 or int(self.n_out) < 1:
            raise ValueError(f"Mlp: n_in={self.n_in!r} and n_out={self.n_out!r} must be >= 1")
        if any(h < 1 for h in hidden):
            raise ValueError(f"Mlp: hidden={hidden!r}: every hidden layer needs >= 1 activation")
        heads = (int(self.n_out),) if self.heads is None else tuple(int(h) for h in self.heads)
        if sum(heads) != self.n_out or any(h < 1 for h in heads):
            raise ValueError(f"Mlp: heads={heads!r} must be positive and sum to n_out={self.n_out}")
        object.__setattr__(self, "heads", heads)
        if self.activation not in _ACTIVATIONS:
            raise ValueError(f"Mlp: activation={self.activation!r}; allowed: {_ACTIVATIONS}")
        L = (self.n_in + 1, *(h + 1 for h in hidden))
        cols = (*L[1:], self.n_out)
        offsets = np.cumsum([0, *(a * b for a, b in zip(L, cols))])
        object.__setattr__(self, "_L", L)
        object.__setattr__(self, "_cols", cols)
        object.__setattr__(self, "_offsets", tuple(int(o) for o in offsets))

    # ----------------------------------------------------------------- layout
    @property
    def k(self) -> int:
        """Number of hidden layers."""
        return len(self.hidden)

    @property
    def layer_sizes(self) -> tuple[int, ...]:
        """(L_0, ..., L_k), each including the bias unit."""
        return self._L

    @property
    def num_params(self) -> int:
        """Size of θ = Σ_j L_j L_{j+1} (L_{k+1} = n_out)."""
        return self._offsets[-1]

    def layer_slice(self, j: int) -> slice:
        """Slice of θ holding vec(V_j)."""
        return slice(self._offsets[j], self._offsets[j + 1])

    def head_slices(self) -> list[slice]:
        """Slices of θ holding vec(V_k^[i]) for each output head i (contiguous)."""
        start, Lk, out = self._offsets[self.k], self._L[self.k], []
        col = 0
        for h in self.heads:
            out.append(slice(start + col * Lk, start + (col + h) * Lk))
            col += h
        return out

    def projection_blocks(self) -> list[slice]:
        """The blocks of θ bounded separately by (5.50)-(5.55): each V_j (j < k) and each
        output head of V_k (the sub-blocks V^[1], V^[2] of (5.47) or U^[i] of (5.49))."""
        return [self.layer_slice(j) for j in range(self.k)] + self.head_slices()

    def weights(self, theta, j: int) -> np.ndarray:
        """V_j (L_j x L_{j+1}) as a view into θ."""
        return theta[self.layer_slice(j)].reshape(self._cols[j], self._L[j]).T

    def bias_carrier_mask(self) -> np.ndarray:
        """Boolean mask over θ, True on the structural last column of each V_j, j < k."""
        mask = np.zeros(self.num_params, dtype=bool)
        for j in range(self.k):
            s = self.layer_slice(j)
            mask[s.stop - self._L[j]: s.stop] = True
        return mask

    # ----------------------------------------------------------------- init
    def init_params(self, rng: np.random.Generator, *, std: float = 0.1,
                    output_bias=None) -> np.ndarray:
        """Random weights and biases ~ N(0, std^2); structural columns set to [0..0 1].

        Args:
            rng: the generator (seeded by the caller, so runs repeat exactly).
            std: standard deviation of every weight and bias.
            output_bias: optional value of b_k (size n_out), e.g. vec(I) for a B network
                so that B̂(t0) is well conditioned (spec P6).
        """
        theta = rng.normal(0.0, std, self.num_params)
        for j in range(self.k):
            V = self.weights(theta, j)
            V[:, -1] = 0.0
            V[-1, -1] = 1.0
        if output_bias is not None:
            b = np.asarray(output_bias, dtype=float).reshape(-1)
            if b.size != self.n_out:
                raise ValueError(f"Mlp.init_params: output_bias has size {b.size}; expected {self.n_out}")
            self.weights(theta, self.k)[-1, :] = b
        return theta

    # ----------------------------------------------------------------- forward
    def forward(self, theta, x):
        """Returns (Φ(x), cache) with cache = (φ_0 .. φ_k, φ'_1 .. φ'_k) for :meth:`vjp`."""
        L, cols, off = self._L, self._cols, self._offsets
        a = np.empty(L[0])
        a[:-1] = x
        a[-1] = 1.0
        phis = [a]
        dphis = [None]
        sigmoid = self.activation == "sigmoid"
        for j in range(self.k):
            z = theta[off[j]:off[j + 1]].reshape(cols[j], L[j]) @ a
            if sigmoid:
                a = 1.0 / (1.0 + np.exp(-z))
                d = a * (1.0 - a)
            else:
                a = np.tanh(z)
                d = 1.0 - a * a
            a[-1] = z[-1]  # identity on the bias unit (3.4)
            d[-1] = 1.0
            phis.append(a)
            dphis.append(d)
        k = self.k
        y = theta[off[k]:off[k + 1]].reshape(cols[k], L[k]) @ a
        return y, (phis, dphis)

    def __call__(self, theta, x) -> np.ndarray:
        return self.forward(theta, x)[0]

    # ----------------------------------------------------------------- VJP
    def vjp(self, theta, cache, s, out=None) -> np.ndarray:
        """Returns [Λ_0^T s; ...; Λ_k^T s] (the gradient of s^T Φ w.r.t. θ), by backprop.

        This is the direction of the adaptation laws (5.45)-(5.49): with s = C^T σ
        (or C2^T σ when f1 is known) for the drift network, and s = kron(u_n, C2^T σ)
        for the control-effectiveness network. Entries on the structural columns are
        zero unless ``adapt_bias_carrier``.
        """
        L, cols, off = self._L, self._cols, self._offsets
        phis, dphis = cache
        g = np.empty(self.num_params) if out is None else out
        delta = np.asarray(s, dtype=float)
        for j in range(self.k, -1, -1):
            gj = g[off[j]:off[j + 1]].reshape(cols[j], L[j])
            np.multiply.outer(delta, phis[j], out=gj)
            if j < self.k and not self.adapt_bias_carrier:
                gj[-1, :] = 0.0
            if j > 0:
                delta = (delta @ theta[off[j]:off[j + 1]].reshape(cols[j], L[j])) * dphis[j]
        return g

    # ----------------------------------------------------------------- explicit Λ
    def jacobians(self, theta, x) -> list[np.ndarray]:
        """The explicit Λ_j = Ξ_j (I_{L_{j+1}} ⊗ φ_j^T), j = 0..k, of (5.26)/(5.28)/(5.37).

        Λ_j has shape (n_out, L_j L_{j+1}) and is the exact Jacobian ∂Φ/∂vec(V_j). Built
        with Kronecker products and dense matrix products, as in Sec. 5.4.1: use for
        tests and the timing study, never in a controller's hot path.
        """
        _, (phis, dphis) = self.forward(theta, x)
        k = self.k
        Xi = np.eye(self.n_out)
        lams = [None] * (k + 1)
        for j in range(k, -1, -1):
            lams[j] = Xi @ np.kron(np.eye(self._cols[j]), phis[j].reshape(1, -1))
            if j > 0:
                # Ξ_{j-1} = Ξ_j V_j^T φ_j'  (oriented product, Def. 5.1)
                Xi = Xi @ self.weights(theta, j).T @ np.diag(dphis[j])
        return lams

    def explicit_vjp(self, theta, x, s, gamma_dense: list[np.ndarray] | None = None) -> np.ndarray:
        """Γ_j Λ_j^T s for every layer with explicit Λ (and optionally dense Γ_j).

        With ``gamma_dense`` (one (L_j L_{j+1})^2 matrix per layer) this is the
        computation whose O(k L^4) cost Sec. 5.4.1 analyses; used by ``dnn-timing``.
        """
        lams = self.jacobians(theta, x)
        parts = []
        for j, lam in enumerate(lams):
            v = lam.T @ s
            if gamma_dense is not None:
                v = gamma_dense[j] @ v
            parts.append(v)
        g = np.concatenate(parts)
        if not self.adapt_bias_carrier:
            g[self.bias_carrier_mask()] = 0.0
        return g


class MlpWorkspace:
    """Preallocated buffers and views for the controller hot path of one :class:`Mlp`.

    The controller step runs about 10,000 times per simulated second; at these sizes
    numpy's per-call overhead dominates, so this class precomputes every view once and
    works in place (``benchmarks/bench_networks.py`` measures the gain). It holds SCRATCH
    memory only: the caller copies θ in from the Drake Context with :meth:`load` (or
    writes ``ws.theta`` directly) and copies the updated θ back. Results equal
    :meth:`Mlp.forward` / :meth:`Mlp.vjp` exactly (tested).

    With ``adapt_bias_carrier=False`` the structural rows are skipped: each hidden layer
    computes only its L_{j+1} - 1 activations (the bias unit stays 1), and the backward
    pass carries only those entries, since the others feed only masked gradients.

    Attributes:
        theta: scratch copy of θ (size num_params).
        grad: the VJP of the last :meth:`vjp` call, same layout as θ (structural
            entries stay 0 unless ``adapt_bias_carrier``).
        y: the output Φ(x) of the last :meth:`forward` call (a view; copy to keep).
    """

    def __init__(self, net: Mlp, *, theta=None, grad=None):
        """Args:
            net: the network.
            theta, grad: optional caller-owned float64 buffers of size ``num_params`` (e.g.
                slices of one array holding several networks, so that a controller copies
                and updates them with one call); allocated here when None.
        """
        self.net = net
        L, cols, off, k = net._L, net._cols, net._offsets, net.k
        lit = net.adapt_bias_carrier
        self._literal = lit
        self._sigmoid = net.activation == "sigmoid"
        for name, buf in (("theta", theta), ("grad", grad)):
            if buf is not None and (not isinstance(buf, np.ndarray) or buf.shape != (net.num_params,)
                                    or buf.dtype != np.float64 or not buf.flags.c_contiguous):
                raise ValueError(f"MlpWorkspace: {name} must be a contiguous float64 array of shape "
                                 f"({net.num_params},)")
        self.theta = np.zeros(net.num_params) if theta is None else theta
        self.grad = np.zeros(net.num_params) if grad is None else grad
        if grad is not None:
            grad[:] = 0.0  # structural entries must read 0 (never written by vjp)
        VT = [self.theta[off[j]:off[j + 1]].reshape(cols[j], L[j]) for j in range(k + 1)]
        G = [self.grad[off[j]:off[j + 1]].reshape(cols[j], L[j]) for j in range(k + 1)]
        # rows computed per layer: every output of V_j^T, or all but the bias-unit row
        rows = [cols[j] if (lit or j == k) else cols[j] - 1 for j in range(k + 1)]
        self._VT = [VT[j][: rows[j]] for j in range(k + 1)]
        self._G = [G[j][: rows[j]] for j in range(k + 1)]
        self._a = [np.ones(L[j]) for j in range(k + 1)]          # φ_j; bias unit preset to 1
        self._a_row = [a[None, :] for a in self._a]
        nd = [L[j] if lit else L[j] - 1 for j in range(k + 1)]   # entries carrying δ
        self._a_act = [self._a[j][: nd[j]] for j in range(k + 1)]
        self._z = [np.empty(rows[j]) for j in range(k + 1)]
        self._d = [np.empty(nd[j]) for j in range(k + 1)]       # φ_j' (activation slope)
        self._delta = [np.empty(rows[j]) for j in range(k + 1)]
        self._delta_col = [dl[:, None] for dl in self._delta]
        self._back = [np.empty(L[j]) for j in range(k + 1)]
        self._back_act = [self._back[j][: nd[j]] for j in range(k + 1)]
        self.y = self._z[k]

    def load(self, theta) -> None:
        """Copies θ into the scratch buffer."""
        self.theta[:] = theta

    def forward(self, x) -> np.ndarray:
        """Computes Φ(x) with the scratch θ; returns ``self.y`` (a view)."""
        a, z, k = self._a, self._z, self.net.k
        a[0][:-1] = x
        for j in range(k):
            np.dot(self._VT[j], a[j], out=z[j])
            out = a[j + 1][: z[j].size]
            if self._sigmoid:
                np.divide(1.0, 1.0 + np.exp(-z[j]), out=out)
            else:
                np.tanh(z[j], out=out)
            if self._literal:
                out[-1] = z[j][-1]  # identity on the bias unit, (3.4)
        np.dot(self._VT[k], a[k], out=z[k])
        return z[k]

    def vjp(self, s) -> np.ndarray:
        """Writes Λ^T s (every layer, θ layout) into ``self.grad`` for the last forward."""
        k = self.net.k
        delta = self._delta
        delta[k][:] = s
        for j in range(k, -1, -1):
            np.dot(self._delta_col[j], self._a_row[j], out=self._G[j])  # φ_j δ_j^T
            if j > 0:
                dj, aj = self._d[j], self._a_act[j]
                if self._sigmoid:
                    np.subtract(1.0, aj, out=dj)
                    np.multiply(aj, dj, out=dj)
                else:
                    np.multiply(aj, aj, out=dj)
                    np.subtract(1.0, dj, out=dj)
                if self._literal:
                    dj[-1] = 1.0
                np.dot(delta[j], self._VT[j], out=self._back[j])      # V_j δ_j
                np.multiply(self._back_act[j], dj, out=delta[j - 1])  # δ_{j-1}
        return self.grad

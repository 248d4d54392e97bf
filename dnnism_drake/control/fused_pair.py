"""Phi_hat and Psi_hat evaluated as ONE block-diagonal network: the controller's hot path.

At the sizes of Ch. 5 (16 units per layer) a numpy call costs more than its arithmetic, so
the two estimators of a DNN-ISM controller, which read the same input x, are stacked into
one network with the same number of layers (pure numpy; never imports pydrake)::

    F_0 = [ W0_Phi  b0_Phi ]        F_j = [ W_j,Phi   0        b_j,Phi ]     F_k = [ V_k,Phi^T  0          b_k,Phi ]
          [ W0_Psi  b0_Psi ]              [ 0         W_j,Psi  b_j,Psi ]           [ 0          V_k,Psi^T  b_k,Psi ]

acting on a_0 = [x; 1], a_j = [s(z_Phi); s(z_Psi); 1]. The zero blocks contribute exact
zeros, so the output [Phi_hat(x); Psi_hat(x)] is that of the two :class:`Mlp` (up to the
summation order of BLAS, about 1e-16 relative). One forward pass costs k + 1 dot products
and k activations instead of twice as many, and the backprop VJP (5.45)-(5.49) likewise;
the gradient is masked to the diagonal blocks (and scaled by Ts Gamma_j) in one call.

Parameter layout ("fused"): vec_C(F_0) | vec_C(F_1) | ... | vec_C(F_k) (row-major, each F_j
contiguous). The structural column [0 .. 0 1] of each V_j, j < k (spec P10) is not stored
(the shared bias unit carries it); :meth:`FusedPair.pack` / :meth:`FusedPair.unpack` convert
from / to the two flat column-major theta of :class:`Mlp` exactly. Each projection block of
(5.50)-(5.55) (V_j per network, and each output head) is a contiguous run of rows, whose
zero-block entries add nothing to its norm; :attr:`block_struct` adds the 1^2 of the
structural column so that the block norms are those of the Mlp blocks.

Requirements: same input size, same depth k, same activation, ``adapt_bias_carrier=False``
for both (otherwise the controller uses two :class:`MlpWorkspace`).
"""

from __future__ import annotations

import numpy as np

from dnnism_drake.networks import Mlp


def can_fuse(phi: Mlp, psi: Mlp) -> bool:
    """True if the two networks can be evaluated as one block-diagonal network."""
    return (phi.n_in == psi.n_in and phi.k == psi.k and phi.activation == psi.activation
            and not phi.adapt_bias_carrier and not psi.adapt_bias_carrier)


class FusedPair:
    """Block-diagonal evaluation of two networks sharing their input (see the module docstring).

    Args:
        phi, psi: the two :class:`Mlp` (see :func:`can_fuse`).
        theta: optional caller-owned contiguous float64 buffer of size :attr:`size` for the
            parameters (e.g. a slice of the controller state, to avoid copies).

    Attributes:
        size: the number of fused parameters.
        F: the per-layer weight matrices, views into :attr:`theta` (scratch parameters).
        G: the per-layer gradients, views into :attr:`grad`.
        blocks: (start, stop) of each projection block in the fused layout, in order:
            F_0 Phi rows, F_0 Psi rows, ..., then the output heads of Phi, then of Psi.
        block_net: 0 (Phi) or 1 (Psi) for each block.
        block_struct: 1.0 for the blocks of V_j, j < k (the structural column's 1^2), 0 for heads.
        layer_of_block: the layer j of each block.
        mlp_block: the index of each block in its network's ``Mlp.projection_blocks()``.
        n_out_phi, n_out_psi: the output sizes (outputs are [Phi; Psi]).
    """

    def __init__(self, phi: Mlp, psi: Mlp, *, theta=None):
        if not can_fuse(phi, psi):
            raise ValueError("FusedPair: the networks need the same n_in, depth and activation, "
                             "and adapt_bias_carrier=False")
        self.phi, self.psi = phi, psi
        k = phi.k
        self.k = k
        hp, hs = phi.hidden, psi.hidden
        self.n_in = phi.n_in
        self.n_out_phi, self.n_out_psi = phi.n_out, psi.n_out
        self._sigmoid = phi.activation == "sigmoid"
        # fused shapes
        widths = [hp[j] + hs[j] for j in range(k)]               # activations of hidden layer j+1
        rows = widths + [phi.n_out + psi.n_out]
        cols = [self.n_in + 1] + [w + 1 for w in widths]
        self.rows, self.cols = rows, cols
        offs = np.cumsum([0] + [r * c for r, c in zip(rows, cols)])
        self.offsets = [int(o) for o in offs]
        self.size = self.offsets[-1]
        if theta is not None and (not isinstance(theta, np.ndarray) or theta.shape != (self.size,)
                                  or theta.dtype != np.float64 or not theta.flags.c_contiguous):
            raise ValueError(f"FusedPair: theta must be a contiguous float64 array of shape ({self.size},)")
        self.theta = np.zeros(self.size) if theta is None else theta
        self.grad = np.zeros(self.size)
        self.F = [self.theta[offs[j]:offs[j + 1]].reshape(rows[j], cols[j]) for j in range(k + 1)]
        self.G = [self.grad[offs[j]:offs[j + 1]].reshape(rows[j], cols[j]) for j in range(k + 1)]
        # index maps between the two Mlp theta and the fused layout
        self._build_maps()
        # activations a_j (bias unit preset to 1), in one buffer for the slope computation
        self._a0 = np.ones(self.n_in + 1)
        self._a0_x = self._a0[: self.n_in]
        self._act = np.ones(sum(w + 1 for w in widths))
        self._dact = np.zeros_like(self._act)
        self.a = [self._a0]
        self.d = [None]
        start = 0
        for w in widths:
            self.a.append(self._act[start:start + w + 1])
            self.d.append(self._dact[start:start + w])
            start += w + 1
        self._a_units = [self.a[j][: rows[j - 1]] if j > 0 else None for j in range(k + 1)]
        self._a_row = [a[None, :] for a in self.a]
        self.y = np.zeros(rows[k])
        self._delta = [np.zeros(r) for r in rows]
        self._delta_col = [d[:, None] for d in self._delta]
        self._back = [np.zeros(c) for c in cols]
        self._back_units = [b[:-1] for b in self._back]
        self._dots = [F.dot for F in self.F]
        #: the cotangent buffer [g_Phi; g_Psi]: write into it, then call :meth:`vjp` with None
        self.cotangent = self._delta[k]

    # ------------------------------------------------------------------ layout
    def _build_maps(self):
        phi, psi, k = self.phi, self.psi, self.k
        hp, hs = phi.hidden, psi.hidden
        n_phi, n_psi = phi.num_params, psi.num_params
        # fused index of every entry of theta_phi / theta_psi; -1 for structural entries
        idx_phi = np.full(n_phi, -1, dtype=np.intp)
        idx_psi = np.full(n_psi, -1, dtype=np.intp)
        blocks, block_net, block_struct, block_layer, block_mlp = [], [], [], [], []
        for j in range(k + 1):
            off, ncol = self.offsets[j], self.cols[j]
            Lp = phi.layer_sizes[j]              # rows of V_j incl. the bias unit
            Ls = psi.layer_sizes[j]
            # input-column offsets inside F_j: Phi's inputs first, then Psi's, then the bias
            if j == 0:
                cin_p = np.arange(self.n_in)
                cin_s = np.arange(self.n_in)
            else:
                cin_p = np.arange(hp[j - 1])
                cin_s = hp[j - 1] + np.arange(hs[j - 1])
            cb = ncol - 1
            if j < k:
                out_p, out_s = hp[j], hs[j]
                row0_s = out_p
            else:
                out_p, out_s = phi.n_out, psi.n_out
                row0_s = out_p
            for net, idx, Lin, cin, nout, row0 in ((phi, idx_phi, Lp, cin_p, out_p, 0),
                                                   (psi, idx_psi, Ls, cin_s, out_s, row0_s)):
                sl = net.layer_slice(j)
                # Mlp: column c of V_j (= row c of V_j^T) is theta[sl.start + c*Lin : ... + Lin]
                for c in range(nout):
                    base = sl.start + c * Lin
                    frow = off + (row0 + c) * ncol
                    idx[base + np.arange(Lin - 1)] = frow + cin
                    idx[base + Lin - 1] = frow + cb
            if j < k:
                for row0, nout, net_id in ((0, out_p, 0), (row0_s, out_s, 1)):
                    blocks.append((off + row0 * ncol, off + (row0 + nout) * ncol))
                    block_net.append(net_id)
                    block_struct.append(1.0)
                    block_layer.append(j)
                    block_mlp.append(j)
            else:
                row = 0
                for net_id, heads in ((0, phi.heads), (1, psi.heads)):
                    for i, h in enumerate(heads):
                        blocks.append((off + row * ncol, off + (row + h) * ncol))
                        block_net.append(net_id)
                        block_struct.append(0.0)
                        block_layer.append(j)
                        block_mlp.append(k + i)
                        row += h
        self.idx_phi, self.idx_psi = idx_phi, idx_psi
        self.blocks = blocks
        self.block_starts = np.array([b[0] for b in blocks], dtype=np.intp)
        self.block_net = np.array(block_net)
        self.block_struct = np.array(block_struct)
        self.layer_of_block = np.array(block_layer)
        #: index of each fused block in its network's ``Mlp.projection_blocks()``
        self.mlp_block = np.array(block_mlp)
        # diagonal-block mask per entry, and the layer of each entry
        mask = np.zeros(self.size)
        mask[idx_phi[idx_phi >= 0]] = 1.0
        mask[idx_psi[idx_psi >= 0]] = 1.0
        self.mask = mask
        net_of = np.full(self.size, -1, dtype=np.intp)
        net_of[idx_phi[idx_phi >= 0]] = 0
        net_of[idx_psi[idx_psi >= 0]] = 1
        self.net_of_entry = net_of
        layer_of = np.zeros(self.size, dtype=np.intp)
        for j in range(k + 1):
            layer_of[self.offsets[j]:self.offsets[j + 1]] = j
        self.layer_of_entry = layer_of

    def pack(self, theta_phi, theta_psi, out=None) -> np.ndarray:
        """The fused parameter vector of two Mlp theta (structural entries are dropped)."""
        out = np.zeros(self.size) if out is None else out
        out[...] = 0.0
        mp, ms = self.idx_phi >= 0, self.idx_psi >= 0
        out[self.idx_phi[mp]] = np.asarray(theta_phi)[mp]
        out[self.idx_psi[ms]] = np.asarray(theta_psi)[ms]
        return out

    def unpack(self, fused) -> tuple[np.ndarray, np.ndarray]:
        """(theta_phi, theta_psi) in the Mlp layout, structural columns [0 .. 0 1] restored."""
        fused = np.asarray(fused)
        out = []
        for net, idx in ((self.phi, self.idx_phi), (self.psi, self.idx_psi)):
            th = np.zeros(net.num_params)
            m = idx >= 0
            th[m] = fused[idx[m]]
            th[~m] = 0.0
            for j in range(net.k):  # structural column [0 .. 0 1] of V_j
                s = net.layer_slice(j)
                th[s.stop - 1] = 1.0
            out.append(th)
        return out[0], out[1]

    def scale_vector(self, gamma_phi, gamma_psi) -> np.ndarray:
        """The per-entry learning rates (0 off the diagonal blocks) from per-parameter
        vectors gamma_phi / gamma_psi in the Mlp layouts."""
        v = np.zeros(self.size)
        mp, ms = self.idx_phi >= 0, self.idx_psi >= 0
        v[self.idx_phi[mp]] = np.asarray(gamma_phi)[mp]
        v[self.idx_psi[ms]] = np.asarray(gamma_psi)[ms]
        return v

    # ------------------------------------------------------------------ compute
    def forward(self, x, out=None) -> np.ndarray:
        """[Phi_hat(x); Psi_hat(x)] with the scratch :attr:`theta` (into ``out`` if given)."""
        a, dots, k = self.a, self._dots, self.k
        units = self._a_units
        self._a0_x[:] = x
        act = np.divide if self._sigmoid else None
        for j in range(k):
            u = units[j + 1]
            dots[j](a[j], out=u)
            if act is None:
                np.tanh(u, out=u)
            else:
                np.negative(u, out=u)
                np.exp(u, out=u)
                u += 1.0
                np.divide(1.0, u, out=u)
        y = self.y if out is None else out
        dots[k](a[k], out=y)
        return y

    def vjp(self, cotangent) -> np.ndarray:
        """Writes Λ^T s for the last forward into :attr:`grad` (fused layout, unmasked:
        entries of the zero blocks are garbage and must be masked)."""
        k = self.k
        act, dact = self._act, self._dact
        if self._sigmoid:
            np.subtract(1.0, act, out=dact)
            np.multiply(act, dact, out=dact)
        else:
            np.multiply(act, act, out=dact)
            np.subtract(1.0, dact, out=dact)
        delta, dcol, arow, back, bu, d = self._delta, self._delta_col, self._a_row, self._back, self._back_units, self.d
        if cotangent is not None:
            delta[k][:] = cotangent
        for j in range(k, -1, -1):
            dcol[j].dot(arow[j], out=self.G[j])          # φ_j δ_j^T (as rows of F_j)
            if j > 0:
                delta[j].dot(self.F[j], out=back[j])      # F_j^T δ_j
                np.multiply(bu[j], d[j], out=delta[j - 1])
        return self.grad

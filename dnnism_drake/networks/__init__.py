"""The DNN core in the dissertation's notation (pure numpy; never imports pydrake).

* :mod:`~dnnism_drake.networks.vec`: column-major vec / vec^-1 (Def. 3.1, (3.13)),
  Lemma 5.1 and the oriented product (Def. 5.1).
* :mod:`~dnnism_drake.networks.mlp`: :class:`Mlp`, the bias-augmented multilayer
  perceptron (3.4)-(3.6) with multi-head outputs (3.14)-(3.16), its backprop
  vector-Jacobian products for the adaptation laws (5.45)-(5.49) and the explicit
  Jacobians Λ (5.26), (5.28), (5.37).
* :mod:`~dnnism_drake.networks.projection`: the parameter projection of App. A,
  (A.2)-(A.4) and (5.50)-(5.55), with the discrete-time re-projection.
"""

from dnnism_drake.networks.mlp import Mlp, MlpWorkspace
from dnnism_drake.networks.projection import BallProjection, reproject, smooth_projection
from dnnism_drake.networks.vec import kron_vec_identity, oriented_product, unvec, vec

__all__ = [
    "BallProjection",
    "Mlp",
    "MlpWorkspace",
    "kron_vec_identity",
    "oriented_product",
    "reproject",
    "smooth_projection",
    "unvec",
    "vec",
]

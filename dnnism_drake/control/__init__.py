"""Sliding variables, switching laws, gains, nominal laws and the DNN-ISM controllers (Ch. 5-6),
and the Ch. 10 avoidance reference (:mod:`~dnnism_drake.control.avoidance_math`: the potential
field (10.10)-(10.11), the point Jacobian (10.12)-(10.13), (10.14);
:mod:`~dnnism_drake.control.avoidance`: :class:`PotentialFieldReference`)."""

"""Human-robot interaction (Ch. 9-10): the human body in the scene.

* :mod:`~dnnism_drake.hri.human_math` (pure numpy): the primitive body, its kinematics and
  analytic point-to-body distances.
* :mod:`~dnnism_drake.hri.human` (pydrake): :class:`HumanConfig`, the :class:`HumanBody`
  SceneGraph source and :func:`add_human`.

Importing this package imports nothing heavy; import the submodules.
"""

"""Human-robot interaction (Ch. 9-10): the human body in the scene, the ergonomic handover.

* :mod:`~dnnism_drake.hri.human_math` (pure numpy): the primitive body, its kinematics and
  analytic point-to-body distances.
* :mod:`~dnnism_drake.hri.human` (pydrake): :class:`HumanConfig`, the :class:`HumanBody`
  SceneGraph source and :func:`add_human`.
* :mod:`~dnnism_drake.hri.handover_math` (pure numpy): Algorithm 4, (9.10)-(9.13), the
  integrated (CLIK) reference, the objects, the operator's IMU profile and the task logic of
  §9.2.1.
* :mod:`~dnnism_drake.hri.handover` (pydrake): :class:`SimulatedHumanImu`,
  :class:`HandOrientationFromImu`, :class:`HandoverReference`, :class:`HandoverSupervisor`,
  :class:`HandoverPayload` (the payload manager), :class:`HandoverObjectsGeometry`; the loop of
  Figs. 9.1-9.2 is :mod:`dnnism_drake.loops.handover`, the controller
  :func:`~dnnism_drake.control.dnn_ism_math.panda_handover_config`.
* :mod:`~dnnism_drake.hri.ergonomics_math`, :mod:`~dnnism_drake.hri.ergonomics`: beyond the
  dissertation, the ergonomic handover-point optimizer (a RULA-like cost on a human arm model,
  a MathematicalProgram; off by default).

* :mod:`~dnnism_drake.hri.script_math`, :mod:`~dnnism_drake.hri.script`: the scripted human
  of Ch. 10 (YAML waypoints with speeds, scenarios (a)-(d) of spec-ch10 §3.2,
  :func:`add_scripted_human`).
* :mod:`~dnnism_drake.hri.distance`: the ground-truth robot-human distance
  (:class:`HumanRobotDistance`).

Importing this package imports nothing heavy; import the submodules.
"""

"""Training of the DRL sensor-fault estimator of Sec. 8.3.1 (Alg. 3), spec-ch7-8 §5.4.

* :mod:`.trajectory_bank`: the fault-free joint trajectories simulated once by Drake (the action
  never changes the state in training, so the bank is exact).
* :mod:`.sensor_fault_env`: the gymnasium environment over the bank (reward (8.17)).
* :mod:`.training`: stable-baselines3 TD3, the supervised baseline, the export to the run-time
  ``.npz`` of :mod:`dnnism_drake.observers.drl_math` and the evaluation of returns.

The environment and the training need the ``rl`` extra (``pip install -e '.[rl]'``: torch,
gymnasium, stable-baselines3); the run-time block
:class:`~dnnism_drake.observers.drl.DrlSensorFaultEstimator` does not.
"""

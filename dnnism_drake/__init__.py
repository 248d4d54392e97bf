"""dnnism_drake: deep-neural-network integral sliding modes (DNN-ISM) as Drake systems.

The library implements the control and observation schemes of the dissertation on deep
neural networks and integral sliding modes (Sacchi, Univ. of Pavia) as pydrake
``LeafSystem`` blocks with named ports.

Subpackages, one concern each:

* ``networks``: the DNN core in the dissertation's notation (pure numpy): MLP forward
  pass, weight Jacobians Λ (5.26)-(5.37) and their backprop VJPs, projection (App. A).
* ``plants``: benchmark plants (Duffing oscillator (2.3), double tank (6.59)) and the
  project's own Franka Emika Panda model and station.
* ``control``: sliding variables, discontinuous laws, nominal laws, adaptive gains and
  the composite DNN-ISM controllers (Ch. 5-6).
* ``observers``: unknown-input observers (Ch. 7-8).
* ``hri``: human-robot interaction (Ch. 9-10): the human body in the scene, handover.
* ``vision``: the simulated RGB-D camera and point clouds (Ch. 10).
* ``analysis``: metrics, plots and replays of runs.
* ``experiments``: configs (YAML), results folders, progress bars and the registry the
  ``dnnism-drake`` command line uses.

Importing the package imports nothing heavy; pydrake is loaded by the subpackages that
need it.
"""

__version__ = "0.1.0"

"""Vision for Ch. 10: the simulated RGB-D camera and point clouds.

* :mod:`~dnnism_drake.vision.camera_math` (pure numpy): pinhole projection and
  back-projection, look-at poses, depth/label encodings for PNG.
* :mod:`~dnnism_drake.vision.camera` (pydrake): :class:`RgbdCameraConfig`,
  :func:`add_rgbd_camera` (a Kinect v1-like ``RgbdSensorDiscrete`` with a headless VTK
  renderer), :class:`DepthToPointCloud`, PNG writers and render timing.
* :mod:`~dnnism_drake.vision.scene` (pydrake): a floor slab the camera and replays see.
* :mod:`~dnnism_drake.vision.perception_math` (numpy, scipy, open3d): the Kinect v1 depth
  model, the robot's digital twin (surface samples per link), the obstacle set (10.8) with the
  workspace crop, voxels and DBSCAN, the closest robot-obstacle pair (10.9).
* :mod:`~dnnism_drake.vision.perception` (pydrake): :class:`KinectDepthNoise`,
  :class:`RobotTwinCloud`, :class:`ObstaclePointCloud`, :class:`NearestRobotObstacle`,
  :func:`add_obstacle_perception` (once per camera frame, outputs from state).
* :mod:`~dnnism_drake.vision.calibration_math` (numpy, scipy, open3d, cv2): the pieces of the
  markerless hand-eye calibration (10.4)-(10.7): the position first guess and LT_z (with the
  pinhole scale law), the ray frame of a crop, the orientation lookup table LT_R with voting,
  the mask (T0) and PCA (T1) encoders and the crop, ICP refinement, pose errors.
* :mod:`~dnnism_drake.vision.calibration_data` (pydrake, cv2): the E1 calibration scene
  (:class:`CalibrationScene`, the camera moved per sample with ``SetX_PB``; optional person,
  bench), the ``RobotDetector`` interface with the T0 oracle and T1 depth-foreground detectors,
  the seeded synthetic data set (streamed by ``iter_samples``) and the orientation sets of the
  lookup tables and the CDA (``render_orientation_set``).
* :mod:`~dnnism_drake.vision.calibration_nets` (numpy, cv2): the T2 networks' run-time forward
  passes from committed ``.npz`` weights: the YOLO-style robot detector (``CnnRobotDetector``)
  and the CDA encoder (``CdaEncoder``).
* :mod:`~dnnism_drake.vision.calibration_training` (torch CPU, the ``rl`` extra; never imported
  at run time): their training and export.
* :mod:`~dnnism_drake.vision.calibration_pipeline` (numpy, open3d): Fig. 10.1 as one object,
  ``MarkerlessCalibrator`` (detector, encoder, lookups per q_hc,i, vote, ICP), the lookup
  tables' build and files.
* :mod:`~dnnism_drake.vision.calibration` (pydrake): the blocks :class:`IcpRefinement` and
  :class:`MarkerlessCalibration` (its ``X_BC`` plugs into ``ObstaclePointCloud``), the tiers
  T0/T1/T2 (``calibration_tier``) and ``calibrate_camera_pose``.

Importing this package imports nothing heavy; import the submodules.
"""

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
  markerless hand-eye calibration (10.4)-(10.7): the position first guess and LT_z, the
  orientation lookup table LT_R with voting, the PCA encoder (tier T1) and the crop, ICP
  refinement, pose errors (part 2; the pipeline block and the trained networks are not built yet).
* :mod:`~dnnism_drake.vision.calibration_data` (pydrake, cv2): the E1 calibration scene
  (:class:`CalibrationScene`, the camera moved per sample with ``SetX_PB``), the
  ``RobotDetector`` interface with the T0 oracle and T1 depth-foreground detectors, the seeded
  synthetic dataset generator.

Importing this package imports nothing heavy; import the submodules.
"""

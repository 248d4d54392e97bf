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

Importing this package imports nothing heavy; import the submodules.
"""

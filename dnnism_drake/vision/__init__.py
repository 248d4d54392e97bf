"""Vision for Ch. 10: the simulated RGB-D camera and point clouds.

* :mod:`~dnnism_drake.vision.camera_math` (pure numpy): pinhole projection and
  back-projection, look-at poses, depth/label encodings for PNG.
* :mod:`~dnnism_drake.vision.camera` (pydrake): :class:`RgbdCameraConfig`,
  :func:`add_rgbd_camera` (a Kinect v1-like ``RgbdSensorDiscrete`` with a headless VTK
  renderer), :class:`DepthToPointCloud`, PNG writers and render timing.
* :mod:`~dnnism_drake.vision.scene` (pydrake): a floor slab the camera and replays see.

Importing this package imports nothing heavy; import the submodules.
"""

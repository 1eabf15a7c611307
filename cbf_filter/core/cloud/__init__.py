"""Obstacles from depth data, ROS-free: PointCloud2 buffers to points
(:mod:`.pointcloud`), crops and voxels (:mod:`.preprocess`), the arm's own
points removed (:mod:`.selffilter`), per-body distance bounds to the cloud
(:mod:`.clearance`), staleness margins (:mod:`.staleness`) and a pinhole
depth camera that ray-casts a scene and the arm (:mod:`.camera`).
See docs/perception.md."""

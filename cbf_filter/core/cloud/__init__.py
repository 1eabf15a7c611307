"""Obstacles from depth data, ROS-free: PointCloud2 buffers to points
(:mod:`.pointcloud`), crops and voxels (:mod:`.preprocess`), the arm's own
points removed (:mod:`.selffilter`), per-body distance bounds to the cloud
(:mod:`.clearance`), staleness margins (:mod:`.staleness`) and a pinhole
depth camera that ray-casts a scene and the arm (:mod:`.camera`).
See docs/perception.md."""


def import_preprocessing() -> None:
    """Import now what preprocessing imports on first use (scipy.spatial's KD-tree and
    hulls, scipy.ndimage: 0.3-0.5 s here), so that a node's first cloud does not pay
    for it in the thread beside the tick. Nothing else imports them at start-up: the
    robot model does not (:mod:`cbf_filter.core.urdf_facts`)."""
    import scipy.ndimage  # noqa: F401
    import scipy.spatial  # noqa: F401

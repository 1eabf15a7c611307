"""Obstacles from depth data, ROS-free: PointCloud2 buffers to points (pointcloud), crops
and voxels (preprocess), the arm's own points removed (selffilter), shadows, staleness
margins (staleness) and a pinhole depth camera that ray-casts a scene and the arm
(camera). The distance bounds to a cloud and its pairs are in core/distance/.
See docs/perception.md."""

from .arm import ArmBodies
from .camera import DepthCamera, Target, arm_targets, look_at, scene_targets
from .groundtruth import measure_self_filter
from .pipeline import CloudPipeline
from .pointcloud import CloudFormatError, Points, XYZ_FIELDS, XYZ_POINT_STEP, pack_xyz, parse_xyz
from .preprocess import (CloudConfig, CloudLimitError, VoxelCloud, VoxelGrid, check_bound,
                         crop_and_transform, import_preprocessing, voxelize)
from .selffilter import SelfFilter
from .shadow import add_shadows
from .shapes import Shape, ShapeError, exact_distances, exact_min_distance
from .staleness import age_margin, cloud_state, protective_separation

__all__ = [
    "ArmBodies",
    "DepthCamera",
    "Target",
    "arm_targets",
    "look_at",
    "scene_targets",
    "measure_self_filter",
    "CloudPipeline",
    "CloudFormatError",
    "Points",
    "XYZ_FIELDS",
    "XYZ_POINT_STEP",
    "pack_xyz",
    "parse_xyz",
    "CloudConfig",
    "CloudLimitError",
    "VoxelCloud",
    "VoxelGrid",
    "check_bound",
    "crop_and_transform",
    "import_preprocessing",
    "voxelize",
    "SelfFilter",
    "add_shadows",
    "Shape",
    "ShapeError",
    "exact_distances",
    "exact_min_distance",
    "age_margin",
    "cloud_state",
    "protective_separation",
]

"""Distances: the distance model, its pairs, lazy rows, and the cloud as pairs."""

from .cloud_clearance import FieldClearance, KDTreeClearance, REPRESENTATIONS, exact_body_distances
from .cloud_feed import CloudFeed, rebuild_snapshot
from .cloud_hulls import HullBounds, cluster_hulls, cluster_labels
from .cloud_monitor import CloudMonitor, CloudSettings, CloudSnapshot, CompactCloud, JointHistory
from .cloud_pairs import CloudPairs, arm_bodies_for
from .lazy import LazyBatch, LazyRows
from .model import DistanceModel

__all__ = [
    "FieldClearance",
    "KDTreeClearance",
    "REPRESENTATIONS",
    "exact_body_distances",
    "CloudFeed",
    "rebuild_snapshot",
    "HullBounds",
    "cluster_hulls",
    "cluster_labels",
    "CloudMonitor",
    "CloudSettings",
    "CloudSnapshot",
    "CompactCloud",
    "JointHistory",
    "CloudPairs",
    "arm_bodies_for",
    "LazyBatch",
    "LazyRows",
    "DistanceModel",
]

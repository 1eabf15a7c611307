"""The barrier methods behind the Method protocol, their configuration, construction, QPs, risk, sampling."""

from .api import FilterResult, Method, MethodOutput, StepCertifier, TickInput
from .basis import aligned_basis, contact_basis
from .checks import Check, Choice, Number
from .config import FILTER_CHECKS, FilterConfig
from .construction import BallFrame, BarrierBuilder, ConstructionConfig, ConstructionResult, Samples
from .qp import ExactBarrierQP, LinearQP, QPResult, SoftLinearQP, ellipsoid_projection, joint_bounds
from .registry import LinearizedSDF, METHOD_CLASSES
from .risk import a_posteriori_bound
from .sampled_cbf import SampledCBF
from .sampling import BallSampler, reachable_radius

__all__ = [
    "FilterResult",
    "Method",
    "MethodOutput",
    "StepCertifier",
    "TickInput",
    "aligned_basis",
    "contact_basis",
    "Check",
    "Choice",
    "Number",
    "FILTER_CHECKS",
    "FilterConfig",
    "BallFrame",
    "BarrierBuilder",
    "ConstructionConfig",
    "ConstructionResult",
    "Samples",
    "ExactBarrierQP",
    "LinearQP",
    "QPResult",
    "SoftLinearQP",
    "ellipsoid_projection",
    "joint_bounds",
    "LinearizedSDF",
    "METHOD_CLASSES",
    "a_posteriori_bound",
    "SampledCBF",
    "BallSampler",
    "reachable_radius",
]

"""Depth Likelihood Volume (GlassLoc section IV-A/IV-B, eqs. 1-6), ROS-free.

Pipeline per viewpoint: sub-pixel frequency-domain shifts of every sub-aperture (``shift``), the ray difference T
of eq. 2 summed over sub-apertures into a per-pixel, per-depth cost and its eq. 3 normalisation (``cost``); then
the world-grid fusion of eq. 1 (``fusion``) and the reflection suppression of eqs. 4-6 (``suppression``).
``builder.build_dlv`` runs it all; ``reference`` is a plain per-point implementation used to check it.
"""

from glassloc_ros.dlv.builder import DLVConfig, DLVResult, build_dlv, fuse_cost_volumes
from glassloc_ros.dlv.errors import DLVInputError, VolumeTooLargeError
from glassloc_ros.dlv.grid import DepthHypotheses, WorkspaceGrid

__all__ = [
    "DLVConfig",
    "DLVInputError",
    "DLVResult",
    "DepthHypotheses",
    "VolumeTooLargeError",
    "WorkspaceGrid",
    "build_dlv",
    "fuse_cost_volumes",
]

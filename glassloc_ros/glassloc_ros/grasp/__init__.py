"""GlassLoc grasp detection (sections IV-C to IV-E, Algorithm 1 steps 2-6), ROS-free.

``features`` (graspable cuboid, 9 channels, eqs. 7-9), ``sampling`` (candidates in a workspace box),
``classifier`` (LeNet), ``search`` (particle search), ``labels`` (geometric ground-truth labels),
``synthetic`` (shell DLVs of cups), ``detector`` (all of it on one volume), ``pictures`` (PNGs).
"""

from glassloc_ros.grasp.classifier import GraspClassifier, LeNet, TrainConfig
from glassloc_ros.grasp.detector import Detection, DetectionStatus, DetectorConfig, GraspDetector
from glassloc_ros.grasp.errors import CheckpointError, GraspInputError
from glassloc_ros.grasp.features import FeatureConfig, FeatureExtractor, extract_features
from glassloc_ros.grasp.gripper import GripperGeometry
from glassloc_ros.grasp.sampling import Workspace
from glassloc_ros.grasp.search import SearchConfig, SearchResult, SearchStatus, particle_search
from glassloc_ros.grasp.volume import LikelihoodVolume

__all__ = [
    "CheckpointError",
    "Detection",
    "DetectionStatus",
    "DetectorConfig",
    "FeatureConfig",
    "FeatureExtractor",
    "GraspClassifier",
    "GraspDetector",
    "GraspInputError",
    "GripperGeometry",
    "LeNet",
    "LikelihoodVolume",
    "SearchConfig",
    "SearchResult",
    "SearchStatus",
    "TrainConfig",
    "Workspace",
    "extract_features",
    "particle_search",
]

"""Matrix Lie groups as namespaces of batched pure functions (layer 1 of docs/design.md)."""

from .base import LieGroup
from .matrix import GL, SL, SO, MatrixGroup
from .so2 import SO2
from .so3 import SO3
from .s3 import S3, UnitQuaternion
from .se2 import SE2
from .se3 import SE3
from .se23 import SE23
from .rn import Euclidean, Rn
from .product import DirectProduct
from .semidirect import SemidirectProduct

__all__ = ["LieGroup", "MatrixGroup", "GL", "SL", "SO", "SO2", "SO3", "S3", "UnitQuaternion",
           "SE2", "SE3", "SE23", "Rn", "Euclidean", "DirectProduct", "SemidirectProduct"]

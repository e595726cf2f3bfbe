"""quadlab: the support package of a Jupyter course on NMPC for a quadcopter."""

from .params import MPCConfig, QuadParams

__all__ = ["MPCConfig", "QuadParams"]
__version__ = "0.1.0"

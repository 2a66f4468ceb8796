"""SLAM engines behind one interface (``SlamEngine``)."""

from estimation.slam.base import SlamEngine, SlamError

__all__ = ["SlamEngine", "SlamError"]

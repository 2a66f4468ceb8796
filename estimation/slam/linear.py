"""The linear reference engines for exact tests (DESIGN.md §4).

They live with the linear testbed (estimation/testbed/) whose measurement types
they consume; this module names them where DESIGN.md lists the SLAM engines.
"""

from estimation.testbed.gps_filter import GpsLagFilter
from estimation.testbed.landmark_smoother import LandmarkSmoother

__all__ = ["GpsLagFilter", "LandmarkSmoother"]

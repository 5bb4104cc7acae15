"""Fusion of learned displacements with IMU propagation: a TLIO-style stochastic-cloning EKF
(numpy only; this package never imports torch).

``ekf`` holds the filter (the one owner of its state, whose four arrays ``state`` lays out),
``runner`` drives it over an IMU stream from any ``MeasurementSource`` on the sample grid that
``schedule`` decides, ``so3`` the closed-form rotation maps of its hot path, ``kernels`` the
optional numba-compiled versions of that hot path (used when numba is installed), ``synthetic``
analytic trajectories with exact IMU for tests and benchmarks.
"""

from .ekf import CloningEkf, EkfConfig, FilterStats
from .runner import (
    FilterResult,
    GroundTruthSource,
    InitialState,
    MeasurementSource,
    Strapdown,
    UpdateLog,
    dead_reckoning,
    run_filter,
)

__all__ = ["CloningEkf", "EkfConfig", "FilterResult", "FilterStats", "GroundTruthSource", "InitialState",
           "MeasurementSource", "Strapdown", "UpdateLog", "dead_reckoning", "run_filter"]

"""xionet-sim: simulated and real IMU data, X-IONet and baselines, EKF fusion, benchmarks."""

__version__ = "0.1.0"


def __getattr__(name: str):
    """``xionet_sim.Odometer``, imported on first use (it pulls in torch)."""
    if name == "Odometer":
        from .eval.online import Odometer

        return Odometer
    raise AttributeError(f"module 'xionet_sim' has no attribute {name!r}")

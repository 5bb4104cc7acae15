"""numba's ``njit`` when numba is installed (the optional ``fast`` extra) and the environment
variable ``XIONET_SIM_NO_NUMBA`` is unset; otherwise a stand-in that leaves the functions
plain Python.

The hot loops that use it (the EKF kernels, the gait controller's legs) are written in the
subset of Python that numba compiles, so the same source runs either way: compiled with numba,
interpreted without (slower, same numbers up to the last bits of libm).
"""

from __future__ import annotations

import os

try:  # optional accelerator
    if os.environ.get("XIONET_SIM_NO_NUMBA"):
        raise ImportError("disabled by XIONET_SIM_NO_NUMBA")
    from numba import njit
    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised where numba is absent
    HAVE_NUMBA = False

    def njit(*args, **kwargs):
        """Stand-in decorator: the function stays plain Python."""
        if args and callable(args[0]):
            return args[0]
        return lambda f: f

__all__ = ["HAVE_NUMBA", "njit"]

"""A minimal outside format for registry tests: one ``*.imu.csv`` file per recording, columns
``t,gx,gy,gz,ax,ay,az`` (s, rad/s, m/s^2), no ground truth. It uses only the public contract
of :mod:`xionet_sim.data.formats`, as a plugin in another package would."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from xionet_sim.data.sequence import ImuSequence, validate
from xionet_sim.errors import DataFormatError

NAME = "fakecsv"
SUFFIX = ".imu.csv"


def detect(path) -> bool:
    path = Path(path)
    return path.name.endswith(SUFFIX) or (path.is_dir() and any(path.glob(f"*{SUFFIX}")))


def sequences(path, **options) -> list[Path]:
    path = Path(path)
    return [path] if path.is_file() else sorted(path.glob(f"*{SUFFIX}"))


def sequence_name(unit, **options) -> str:
    return Path(unit).name[: -len(SUFFIX)]


def read(path, **options) -> list[ImuSequence]:
    out = []
    for unit in sequences(path):
        data = np.loadtxt(unit, delimiter=",", skiprows=1, ndmin=2)
        if data.shape[1] != 7:
            raise DataFormatError(unit, "columns", f"expected 7 columns t,gx,gy,gz,ax,ay,az, found {data.shape[1]}")
        seq = ImuSequence(name=sequence_name(unit), t=data[:, 0], gyro=data[:, 1:4], accel=data[:, 4:7],
                          platform="pedestrian", source={"dataset": NAME, "path": str(unit)})
        validate(seq, where=str(unit))
        out.append(seq)
    return out

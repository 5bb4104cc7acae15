"""Data: the one sequence model, its on-disk store, the real datasets' readers and the windows
a network sees.

Every simulator and reader produces an :class:`~xionet_sim.data.sequence.ImuSequence` (IMU in
the sensor frame, ground truth on the IMU's timestamps, SI units, quaternions w-first); every
trainer and benchmark reads one. Public entry points:

* :mod:`.sequence`: ``ImuSequence``, ``validate`` (the contract every sequence is checked
  against), ``resample`` to the canonical 200 Hz (``CANONICAL_RATE_HZ``).
* :mod:`.store`: ``DatasetStore`` (one HDF5 file per sequence plus a JSON manifest with splits),
  ``write_sequence`` / ``read_sequence``, atomic writes.
* :mod:`.formats`: ``get_format(name)``, ``names()``, ``detect_format(path)`` over the readers of
  RoNIN, GrandTour, TLIO, Go2-style CSV, Tyrex and others.
* :mod:`.convert`: ``convert(format, src, dst, ...)``, real dataset -> store, with an explicit
  split policy (``HashSplit``, ``FixedSplit``); the ``xionet-sim data convert`` command and the
  benchmark harness both call it.
* :mod:`.windows`: ``WindowSpec``, ``make_windows`` and ``network_frame``: 1 s windows rotated
  into the gravity-aligned, yaw-free frame, with displacement targets.
* :mod:`.dataset`: ``WindowDataset``, a torch ``Dataset`` of windows served lazily from a store.
"""

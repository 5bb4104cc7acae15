"""Evaluation: running trained models through the EKF and scoring the trajectories.

This is the layer that composes data, models and filter (DESIGN.md's ``eval -> train ->
models, filter``); nothing below imports it. Public entry points:

* :mod:`.pipeline`: ``run_ekf`` (IMU -> EKF -> network-frame window -> classifier and routed
  expert, or one model -> displacement and covariance -> EKF update), ``run_network_only``,
  ``ModelSource`` / ``RoutedSource``, ``TrajectoryResult``.
* :mod:`.metrics`: ``ate``, ``rte``, ``drift_percent``, ``nees``, ``coverage`` (Euclidean
  definitions, with a RoNIN-compatible mode), ``align_positions`` / ``umeyama``.
* :mod:`.benchmark`: ``run_suite`` (data -> training -> pipeline -> metrics, cached by content
  through :mod:`.cache`) and ``Harness``; suites are :mod:`.suite`'s ``Suite``, read by
  ``load_suite`` from ``benchmarks/suites/*.toml``.
* :mod:`.report`: ``write_report`` (``results.md``, plots) from ``results.json``.
* :mod:`.online`: ``Odometer`` and ``load_models`` for sample-by-sample odometry with torch or
  ONNX models; ``export_onnx``.
* :mod:`.realism`: per-carrying-mode IMU statistics of simulated against real phones.
"""

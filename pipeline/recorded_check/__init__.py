"""Identified joint angles against a recorded database's own angle files (``python -m pipeline.recorded_check``).

The method (alignment, best-lag correlation, RMSE, range ratio, humerus
elevation) is in :mod:`pipeline.recorded_check.comparison`; the command line,
which reads a run's outputs and the database's files, in ``__main__``.
"""

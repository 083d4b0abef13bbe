"""Files: Parquet and JSON written atomically (temporary, then renamed), read with errors that name the file.

:mod:`~pipeline.core.io.files` and :mod:`~pipeline.core.io.locks` (a lock file
shared by processes). May import ``pipeline.core.vocabulary`` only; knows
no artifact, stage or model.
"""

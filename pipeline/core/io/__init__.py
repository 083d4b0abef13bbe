"""Files: Parquet and JSON written atomically (temporary, then renamed), read with errors that name the file.

:mod:`~pipeline.core.io.files`, :mod:`~pipeline.core.io.locks` (a lock file
shared by processes) and :mod:`~pipeline.core.io.checksums` (content checksums).
May import ``pipeline.core.vocabulary`` only; knows no artifact, stage or model.
"""

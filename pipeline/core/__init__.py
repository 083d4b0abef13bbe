"""The shared core under the stages: the arm, marker geometry, motion math, file contracts and run machinery.

Each sub-package holds one concern and imports only the packages beneath it
(``tests/test_layout.py`` checks this on the import graph, annotations
included, and that no module imports one that imports it back):

================= ==========================================================================
package           what lives there (may import)
================= ==========================================================================
``vocabulary``    errors, array aliases, the paper's tasks, trial keys, column names (nothing)
``arm``           the 7-DoF chain: geometry, compiled kernel, numpy face (vocabulary)
``markers``       marker sets, rigid-frame fits, marker models, chest/cluster/shoulder models,
                  functional joint centres (vocabulary, config, arm)
``motion``        trajectory model of eq. 10, functional PCA, human-likeness, the exchanged
                  records (vocabulary, config, arm)
``io``            Parquet/JSON files written atomically, lock files (vocabulary)
``artifacts``     one contract per stage output: schema, writer, reader (the above)
``runs``          keys and keyed folders, code versions, run context, parallel map,
                  tracking, Rerun logging (vocabulary, config, io, artifacts)
``subjects``      one subject's trials read for calibrate and identify, and their shared
                  per-subject stage skeleton (everything above)
================= ==========================================================================

``pipeline.config`` sits between ``vocabulary`` and the rest: it imports only
``vocabulary``. ``arm``, ``markers`` and ``motion`` are math: they read and
write no files (no ``io``, ``artifacts``, ``runs``, ``subjects``, Parquet,
Rerun or matplotlib).
"""

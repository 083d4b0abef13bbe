"""The words every other package uses: errors, array type aliases, the paper's tasks, trial keys, column names.

:mod:`~pipeline.core.vocabulary.compiled` gives numba's decorators their types for the compiled modules.

Imports nothing from ``pipeline``, so anything (config included) may import
it. Nothing here computes more than a label or a key column.
"""

"""Per-subject work shared by calibrate and identify: reading a subject's trials and the stage skeleton around it.

:mod:`~pipeline.core.subjects.loading` reads one subject's trials from the raw
dataset into the chest or trunk frame with its marker model;
:mod:`~pipeline.core.subjects.skeleton` runs a per-subject function over the
selection (checkpoints, rejections, recordings). May import every other core
package and ``pipeline.config``; never a stage.
"""

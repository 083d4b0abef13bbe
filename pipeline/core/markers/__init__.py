"""Markers on the arm and trunk: what a lab's marker set is, and how markers relate to the arm's joints.

:mod:`~pipeline.core.markers.markerset` (a lab's marker set as data),
:mod:`~pipeline.core.markers.lab_axes` (a lab's axes, the trunk's long axis, the stillest window),
:mod:`~pipeline.core.markers.rigid` (per-frame rigid fits of marker layouts,
the one place rigid-frame fitting lives), :mod:`~pipeline.core.markers.models`
(``f(q, p_G)`` of eq. 1-3: the paper's rigid supports),
:mod:`~pipeline.core.markers.clusters` (skin-marker clusters from a static
trial), :mod:`~pipeline.core.markers.chest` (arm markers in the chest-plate
frame), :mod:`~pipeline.core.markers.shoulder` (the moving shoulder),
:mod:`~pipeline.core.markers.functional_joints` (joint centres from motion),
:mod:`~pipeline.core.markers.chain` (a marker model as the compiled kernel sees
it), :mod:`~pipeline.core.markers.subject` (one subject's stacked trials) and
:mod:`~pipeline.core.markers.swaps` (suspect label swaps from a cluster's distances).
May import ``pipeline.core.vocabulary``, ``pipeline.config`` and
``pipeline.core.arm``; math, no I/O beyond parsing a marker-set YAML file.
"""

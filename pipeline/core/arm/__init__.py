"""The 7-DoF dummy-human arm of ``shared/ARM_MODEL.md``.

:mod:`~pipeline.core.arm.geometry` holds the joint convention and the segment
lengths, :mod:`~pipeline.core.arm.kernel` the one compiled (numba) chain every
hot path calls, and :mod:`~pipeline.core.arm.chain` its numpy face (forward
kinematics, joint Jacobians) for everything else. May import
``pipeline.core.vocabulary`` only; math, no I/O.
"""

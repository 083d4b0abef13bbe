"""Test support for the tests and the benchmarks (not part of the pipeline).

Builders of synthetic inputs and helpers, no pytest fixtures (those stay in
the ``conftest.py`` files under ``tests/``, which import from here):

- :mod:`testkit.arm_synthetic`: synthetic arms and marker trials from the core model;
- :mod:`testkit.protocols`: recordings in a lab's marker protocol (ISB, Plug-in Gait) from the synthetic arm,
  and any folder of C3D recordings rewritten as TRC or in another lab's axes;
- :mod:`testkit.identify_helpers`: calibrate / identify on a copy of a dataset, damaged on purpose;
- :mod:`testkit.joint_curves`: synthetic joint curves (minimum-jerk segments) and joints folders;
- :mod:`testkit.demo_basis`: a stand-in fPCA basis (no dataset needed);
- :mod:`testkit.planner`: the planner tests' arm, options, joint ranges and the paper's Table 1 poses;
- :mod:`testkit.pipeline_helpers`: the Hydra config composed in-process, stages and the CLI run for tests.
"""

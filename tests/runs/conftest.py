"""The planner's stand-in basis for the sweep test."""

from tests.plan.conftest import basis, basis_dir  # noqa: F401

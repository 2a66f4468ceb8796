"""Shared fixtures of the estimation tests."""

import pytest
from threadpoolctl import threadpool_limits


@pytest.fixture(autouse=True)
def _one_blas_thread():
    """One BLAS thread: the matrices are small, and the Monte Carlo tests run faster and
    the same on a shared 2-core machine."""
    with threadpool_limits(1):
        yield

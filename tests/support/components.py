"""Real components the tests need (a browser, a cluster): skipped with their reason when
absent, unless CI requires them."""

from __future__ import annotations

import os

import pytest


def require(condition: bool, reason: str, variable: str) -> None:
    """Skip a test whose real component is missing, with ``reason``; where the environment
    variable ``variable`` is ``1`` (``.ci/run`` sets it after installing the component) the
    component must be there, so fail instead."""
    if condition:
        return
    if os.environ.get(variable) == "1":
        pytest.fail(f"{reason} ({variable}=1 requires it: see .ci/run)")
    pytest.skip(f"{reason}; set {variable}=1 to make its absence a failure")

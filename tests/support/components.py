"""Real components the tests need (a browser, a cluster, the shared datasets)."""

from __future__ import annotations

import os

import pytest


def require(condition: bool, reason: str) -> None:
    """Skip a test whose real component is missing on a developer's machine; in CI (the
    ``CI`` variable set, as ``.ci/run`` does) that component must be there, so fail instead."""
    if condition:
        return
    if os.environ.get("CI"):
        pytest.fail(f"{reason} (CI must provide it: see .ci/run)")
    pytest.skip(reason)

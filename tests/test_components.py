"""A missing real component skips its test with the reason, unless the environment requires it
(``.ci/run`` sets DFLOG_REQUIRE_BROWSER=1 after installing Chromium)."""

from __future__ import annotations

import pytest
from support.components import require


def test_a_missing_component_skips_with_its_reason(monkeypatch):
    monkeypatch.delenv("DFLOG_REQUIRE_BROWSER", raising=False)
    monkeypatch.setenv("CI", "true")  # CI alone does not require the browser
    with pytest.raises(pytest.skip.Exception, match=r"^needs chromium; set "
                                                    r"DFLOG_REQUIRE_BROWSER=1 to make"):
        require(False, "needs chromium", "DFLOG_REQUIRE_BROWSER")
    require(True, "needs chromium", "DFLOG_REQUIRE_BROWSER")  # present: nothing happens


def test_a_required_component_that_is_missing_fails(monkeypatch):
    monkeypatch.setenv("DFLOG_REQUIRE_BROWSER", "1")
    with pytest.raises(pytest.fail.Exception, match=r"needs chromium \(DFLOG_REQUIRE_BROWSER=1 "
                                                    r"requires it"):
        require(False, "needs chromium", "DFLOG_REQUIRE_BROWSER")

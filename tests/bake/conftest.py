"""Fixtures of the bake tests: the compiled harness, once a session."""

from __future__ import annotations

import pytest

from tests.bake.cbuild import Harness, build_harness


@pytest.fixture(scope="session")
def harness(tmp_path_factory) -> Harness:
    return Harness(build_harness(tmp_path_factory.mktemp("bake_harness")))

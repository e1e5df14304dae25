"""Fixtures of the guidance tests."""

import pytest

from guidance import Puma560


@pytest.fixture(scope="module")
def robot():
    """The Puma560 with its default safe workspace and no tool."""
    return Puma560()

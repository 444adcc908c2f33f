"""Shared synthetic pairs for the matcher tests (built in layered_scene.py)."""

import pytest
from tests.match.layered_scene import make_layered_scene


@pytest.fixture(scope="session")
def scene():
    """48 x 96 pair (H != W): background at 4 px, a 24 x 32 rectangle at 12 px, an 8 px occluded band."""
    return make_layered_scene()

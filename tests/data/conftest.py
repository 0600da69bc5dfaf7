"""Fixtures of the data-layer tests (the session's probe dataset is in tests/conftest.py)."""

import shutil

import pytest


@pytest.fixture
def dataset_copy(probe_dataset, tmp_path):
    """A private copy of the session dataset that a test may damage."""
    dst = tmp_path / "copy"
    shutil.copytree(probe_dataset, dst)
    return dst

"""Fixtures of the bacal_core tests: the method test vectors (docs/method.md, appendix A)."""

import json
from pathlib import Path
from typing import Any

import pytest

VECTORS = Path(__file__).resolve().parent / 'data' / 'method_test_vectors.json'


@pytest.fixture(scope='session')
def method_vectors() -> dict[str, Any]:
    """Return the parsed method test vectors (docs/method.md, appendix A)."""
    return json.loads(VECTORS.read_text())

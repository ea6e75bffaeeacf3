"""Fixtures of the bacal_estimator tests: the shared method test vectors."""

import json
import os
from pathlib import Path
from typing import Any

import pytest

VECTORS = 'method_test_vectors.json'


def vectors_path() -> Path:
    """Locate shared/data/method_test_vectors.json (beside the clone, or $BACAL_SHARED_DIR)."""
    candidates = []
    if os.environ.get('BACAL_SHARED_DIR'):
        candidates.append(Path(os.environ['BACAL_SHARED_DIR']) / 'data' / VECTORS)
    candidates.append(Path(__file__).resolve().parents[4] / '..' / 'shared' / 'data' / VECTORS)
    for path in candidates:
        if path.is_file():
            return path
    raise FileNotFoundError(f'{VECTORS} not found in {[str(p) for p in candidates]}; '
                            'set BACAL_SHARED_DIR to the shared directory')


@pytest.fixture(scope='session')
def method_vectors() -> dict[str, Any]:
    """Return the parsed method test vectors (METHOD.md appendix A)."""
    return json.loads(vectors_path().read_text())

"""Shared fixtures: the repository's root, and the committed results."""

import json
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[3]


@pytest.fixture(scope="session")
def root():
    return ROOT


def committed(name):
    """A committed gain file of results/, as a dict."""
    return json.loads((ROOT / "results" / name).read_text())


def close(a, b, rel, path="score"):
    """Every number of `a` within `rel` (relative) of `b`'s, the same keys and
    None at the same places; returns the first difference's path, or None."""
    if isinstance(a, dict) and isinstance(b, dict):
        if a.keys() != b.keys():
            return f"{path}: keys {sorted(a)} != {sorted(b)}"
        for k in a:
            d = close(a[k], b[k], rel, f"{path}.{k}")
            if d:
                return d
        return None
    if isinstance(a, bool) or isinstance(b, bool) or a is None or b is None:
        return None if a == b else f"{path}: {a!r} != {b!r}"
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        if abs(a - b) <= rel * max(abs(a), abs(b)):
            return None
        return f"{path}: {a!r} != {b!r}"
    return None if a == b else f"{path}: {a!r} != {b!r}"

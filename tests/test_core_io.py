"""core.io: JSON-ready values (non-finite floats → null) by hand."""
from __future__ import annotations

import json

import numpy as np

from br_sdk.core.io import finite_or_none


def test_non_finite_floats_become_null_at_any_depth():
    doc = {"a": float("nan"), "b": [1.0, np.float32("inf"), (np.float64(2.0), -float("inf"))],
           "c": {"d": np.float64("nan"), "e": 3, "f": "x", "g": None, "h": True}}
    out = finite_or_none(doc)
    assert out == {"a": None, "b": [1.0, None, [2.0, None]], "c": {"d": None, "e": 3, "f": "x", "g": None, "h": True}}
    json.dumps(out, allow_nan=False, default=float)  # strict JSON
    assert finite_or_none(np.float64(1.5)) == 1.5 and finite_or_none(np.float32("nan")) is None


def test_fill_nan_interpolates_and_holds_the_ends():
    from br_sdk.core.timeseries import fill_nan

    v = np.array([np.nan, 1.0, np.nan, np.nan, 4.0, np.nan])
    np.testing.assert_allclose(fill_nan(v), [1.0, 1.0, 2.0, 3.0, 4.0, 4.0])
    np.testing.assert_array_equal(fill_nan(np.full(3, np.nan)), np.zeros(3))

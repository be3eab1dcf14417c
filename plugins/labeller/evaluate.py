"""Scoring a labelled capture against the truth, shared by the benchmarks and the tests."""

from __future__ import annotations

import numpy as np

from workbench.model.capture import true_runs


def interior_gap_errors(errors: np.ndarray, held: np.ndarray, max_gap: int = 100) -> np.ndarray:
    """The per-frame errors (`errors`: frames × markers) inside every gap of at most
    `max_gap` frames that has a held frame on both sides (`held`: frames × markers) —
    what the issue's fill figures are measured on. Concatenated; empty if none."""
    n = held.shape[0]
    out = [errors[s:e + 1, m] for m in range(held.shape[1]) for s, e in true_runs(~held[:, m])
           if s > 0 and e < n - 1 and e - s + 1 <= max_gap]
    return np.concatenate(out) if out else np.zeros(0)

"""Stage `onset_dp`: score-informed onset detection by dynamic programming (SPEC §2).

Modules: `features` (spectrogram, tuning, band rises, outside-band energy), `dp` (the
numba DP with skips and a minimum gap), `refine` (sub-frame refinement, rolled chords,
confidence), `tempo` (the timing check that re-solves events placed against their
neighbours' tempo), `stage` (the Stage: `prepare` cached, `solve` live on the noise coefficient)."""

from .stage import OnsetDP, OnsetParams, PreparedOnsets

__all__ = ["OnsetDP", "OnsetParams", "PreparedOnsets"]

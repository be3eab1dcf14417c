"""Readers and writers of the real formats. No Qt here.

Every reader raises `workbench.errors.InputError` naming the file and the problem on bad
input; every writer writes atomically.
"""

from .audio import read_audio, write_audio
from .c3d import read_c3d, write_c3d
from .capture_file import read_capture
from .qtm_tsv import read_qualisys_tsv
from .trc import read_trc, write_trc
from .markerset import read_markerset, write_markerset
from .onsets_csv import read_onsets, write_onsets
from .pig import read_pig, write_pig
from .score import read_score

__all__ = ["read_audio", "write_audio", "read_c3d", "write_c3d", "read_capture", "read_trc", "write_trc",
           "read_qualisys_tsv", "read_markerset",
           "write_markerset", "read_onsets", "write_onsets", "read_pig", "write_pig",
           "read_score"]

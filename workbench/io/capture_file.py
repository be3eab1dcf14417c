"""One reader for every capture format users have, chosen by the file's extension.

`.c3d` (any vendor: Vicon, Qualisys, Motion Analysis, Codamotion, NOKOV…), `.trc`
(OpenSim, Motion Analysis) and `.tsv` (Qualisys Track Manager 3D export). The app's
capture inputs and the `label` / `model-from` commands read through this.
"""

from __future__ import annotations

from pathlib import Path

from ..model.capture import Capture
from .c3d import read_c3d
from .qtm_tsv import read_qualisys_tsv
from .trc import read_trc

READERS = {".c3d": read_c3d, ".trc": read_trc, ".tsv": read_qualisys_tsv}


def read_capture(path: str | Path) -> Capture:
    """A capture from a C3D, TRC or Qualisys TSV file (by extension; anything else is
    read as C3D, whose header says whether it is one)."""
    path = Path(path)
    reader = READERS.get(path.suffix.lower(), read_c3d)
    return reader(path)

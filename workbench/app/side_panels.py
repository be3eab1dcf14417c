"""The right dock's other two tabs beside Problems.

* `MarkerList` — the shown capture's markers with their gaps and filled frames (the
  Labelling workspace's marker list); a click selects the marker in the 3D view.
* `OnsetTable` — every event's onset, pitches and confidence (the Onsets workspace's
  table); after a live parameter change the events that moved more than 25 ms are listed
  on top and marked, with their old and new times; a click selects the event.

Both only draw what `compute` worked out (`marker_rows`, `moved_onsets`).
"""

from __future__ import annotations

from PyQt6.QtCore import Qt, pyqtSignal
from PyQt6.QtGui import QBrush, QColor
from PyQt6.QtWidgets import QLabel, QTreeWidget, QTreeWidgetItem, QVBoxLayout, QWidget

from ..model import Capture, Onsets
from ..model.keyboard import note_name
from .compute import MovedOnset, marker_rows


class _NumItem(QTreeWidgetItem):
    """A row that sorts numeric columns by number."""

    def __lt__(self, other) -> bool:
        col = self.treeWidget().sortColumn() if self.treeWidget() else 0
        a, b = self.data(col, Qt.ItemDataRole.UserRole), other.data(col, Qt.ItemDataRole.UserRole)
        if a is not None and b is not None:
            return a < b
        return super().__lt__(other)


class MarkerList(QWidget):
    markerChosen = pyqtSignal(str)

    COLUMNS = ["Marker", "Gaps", "Missing fr", "Filled fr"]

    def __init__(self, parent=None) -> None:
        super().__init__(parent)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(2, 2, 2, 2)
        self.summary = QLabel("no labelled capture")
        lay.addWidget(self.summary)
        self.tree = QTreeWidget()
        self.tree.setRootIsDecorated(False)
        self.tree.setHeaderLabels(self.COLUMNS)
        self.tree.setSortingEnabled(True)
        self.tree.setUniformRowHeights(True)
        self.tree.itemClicked.connect(lambda it, _c: self.markerChosen.emit(it.text(0)))
        self.tree.itemActivated.connect(lambda it, _c: self.markerChosen.emit(it.text(0)))
        lay.addWidget(self.tree, 1)
        self.rows: list = []

    def set_capture(self, cap: Capture | None) -> None:
        self.tree.setSortingEnabled(False)
        self.tree.clear()
        if cap is None or cap.is_raw:
            self.rows = []
            self.summary.setText("raw capture: no marker identities" if cap is not None
                                 else "no labelled capture")
            return
        self.rows = marker_rows(cap)
        for r in self.rows:
            it = _NumItem([r.name, str(r.gaps), str(r.missing), str(r.filled)])
            for c, v in ((1, r.gaps), (2, r.missing), (3, r.filled)):
                it.setData(c, Qt.ItemDataRole.UserRole, v)
            it.setData(0, Qt.ItemDataRole.UserRole, r.name)
            if r.missing:
                it.setForeground(2, QBrush(QColor("#e07a5f")))
            self.tree.addTopLevelItem(it)
        self.tree.setSortingEnabled(True)
        self.tree.sortByColumn(2, Qt.SortOrder.DescendingOrder)
        self.tree.resizeColumnToContents(0)
        gapped = sum(1 for r in self.rows if r.gaps)
        self.summary.setText(f"{len(self.rows)} markers, {gapped} with gaps — click one to select it")


class OnsetTable(QWidget):
    eventChosen = pyqtSignal(int)

    COLUMNS = ["Event", "Time s", "Pitches", "Conf.", "Moved ms"]

    def __init__(self, parent=None) -> None:
        super().__init__(parent)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(2, 2, 2, 2)
        self.moved_label = QLabel("no onsets yet: run the onset stage")
        self.moved_label.setWordWrap(True)
        lay.addWidget(self.moved_label)
        self.tree = QTreeWidget()
        self.tree.setRootIsDecorated(False)
        self.tree.setHeaderLabels(self.COLUMNS)
        self.tree.setSortingEnabled(True)
        self.tree.setUniformRowHeights(True)
        self.tree.itemClicked.connect(self._chosen)
        self.tree.itemActivated.connect(self._chosen)
        lay.addWidget(self.tree, 1)
        self.moved: list[MovedOnset] = []

    def _chosen(self, it: QTreeWidgetItem, _c: int = 0) -> None:
        self.eventChosen.emit(int(it.data(0, Qt.ItemDataRole.UserRole)))

    def set_onsets(self, onsets: Onsets | None, moved: list[MovedOnset] | None = None,
                   what: str = "") -> None:
        """The table; `moved` lists the events a live change moved (more than the
        threshold), `what` says which change (e.g. "noise 0.40 → 0.55")."""
        self.moved = list(moved or [])
        self.tree.setSortingEnabled(False)
        self.tree.clear()
        if onsets is None:
            self.moved_label.setText("no onsets yet: run the onset stage")
            return
        by_event = {m.event: m for m in self.moved}
        for i, e in enumerate(onsets.events):
            t = float(onsets.times_s[i])
            m = by_event.get(int(e))
            pitches = " ".join(note_name(int(p)) for p in onsets.pitches[i])
            it = _NumItem([str(int(e)), "skipped" if onsets.skipped[i] else f"{t:.3f}", pitches,
                           f"{onsets.confidence[i]:.2f}", f"{m.shift_ms:+.0f}" if m else ""])
            it.setData(0, Qt.ItemDataRole.UserRole, int(e))
            it.setData(1, Qt.ItemDataRole.UserRole, t if t == t else -1.0)
            it.setData(3, Qt.ItemDataRole.UserRole, float(onsets.confidence[i]))
            it.setData(4, Qt.ItemDataRole.UserRole, abs(m.shift_ms) if m else -1.0)
            if m is not None:
                for c in range(len(self.COLUMNS)):
                    it.setBackground(c, QBrush(QColor(224, 160, 48, 70)))
            elif onsets.confidence[i] < 0.5:
                it.setForeground(3, QBrush(QColor("#e0a030")))
            self.tree.addTopLevelItem(it)
        self.tree.setSortingEnabled(True)
        self.tree.sortByColumn(4 if self.moved else 0,
                               Qt.SortOrder.DescendingOrder if self.moved else Qt.SortOrder.AscendingOrder)
        for c in range(4):
            self.tree.resizeColumnToContents(c)
        if self.moved:
            shown = ", ".join(f"{m.event} ({m.shift_ms:+.0f} ms)" for m in self.moved[:12])
            more = " …" if len(self.moved) > 12 else ""
            self.moved_label.setText(f"<b>{len(self.moved)} events moved more than 25 ms</b>"
                                     f"{' after ' + what if what else ''}: {shown}{more}")
        elif what:
            self.moved_label.setText(f"no event moved more than 25 ms after {what}")
        else:
            self.moved_label.setText(f"{len(onsets)} events; change a live parameter (⚡) to see "
                                     "which onsets move")

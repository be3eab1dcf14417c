"""File → Open batch summary: the table `pianocg batch --summary` wrote, one row per
session; a row opens its session in the main window.

The model is `workbench.batch.summary.BatchSummary` (plain data); this module only shows it.
"""

from __future__ import annotations

from PyQt6.QtCore import Qt, pyqtSignal
from PyQt6.QtGui import QColor
from PyQt6.QtWidgets import (QAbstractItemView, QDialog, QHBoxLayout, QHeaderView, QLabel,
                             QPushButton, QTableWidget, QTableWidgetItem, QVBoxLayout, QWidget)

from ..batch.summary import BatchSummary

STATUS_COLOURS = {"failed": QColor("#c0392b"), "cancelled": QColor("#b9770e"),
                  "done": QColor("#1e8449")}


class _Cell(QTableWidgetItem):
    """A cell that sorts numbers as numbers (the time and headline columns)."""

    def __lt__(self, other: QTableWidgetItem) -> bool:
        try:
            return float(self.text()) < float(other.text())
        except ValueError:
            return self.text() < other.text()


class BatchSummaryDialog(QDialog):
    """A batch's sessions: status coloured, sortable by any column, failed sessions' one-line
    errors in full as tooltips. Double-click, Enter or "Open session" opens the row's
    session (`sessionChosen`)."""

    sessionChosen = pyqtSignal(str)

    def __init__(self, summary: BatchSummary, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.summary = summary
        self.setWindowTitle(f"Batch summary — {summary.path.name}")
        self.resize(1100, 420)
        counts = summary.counts()
        text = ", ".join(f"{n} {k or '?'}" for k, n in sorted(counts.items()))
        self.header = QLabel(f"{len(summary.rows)} sessions ({text}) — double-click a row to "
                             f"open its session")
        cols = [c for c in summary.columns if c != "path"]
        self.columns = cols
        t = QTableWidget(len(summary.rows), len(cols), self)
        t.setHorizontalHeaderLabels([c.replace("_", " ") for c in cols])
        t.setEditTriggers(QAbstractItemView.EditTrigger.NoEditTriggers)
        t.setSelectionBehavior(QAbstractItemView.SelectionBehavior.SelectRows)
        t.setSelectionMode(QAbstractItemView.SelectionMode.SingleSelection)
        # failed and cancelled sessions first (what needs looking at), otherwise the file's order
        order = sorted(range(len(summary.rows)),
                       key=lambda i: (summary.rows[i].get("status") not in ("failed", "cancelled"), i))
        for k, i in enumerate(order):
            row = summary.rows[i]
            for j, c in enumerate(cols):
                item = _Cell(row.get(c, "") or "")
                item.setData(Qt.ItemDataRole.UserRole, i)
                if c == "status" and row.get(c) in STATUS_COLOURS:
                    item.setForeground(STATUS_COLOURS[row[c]])
                if c in ("error", "session"):
                    item.setToolTip(f"{row.get('error') or row.get('session')}\n{row['path']}")
                t.setItem(k, j, item)
        t.horizontalHeader().setSortIndicator(-1, Qt.SortOrder.AscendingOrder)
        t.setSortingEnabled(True)  # a click on a header sorts; nothing is sorted until then
        t.horizontalHeader().setSectionResizeMode(QHeaderView.ResizeMode.ResizeToContents)
        t.horizontalHeader().setStretchLastSection(True)
        t.cellDoubleClicked.connect(lambda r, _c: self._choose(r))
        t.itemActivated.connect(lambda it: self._choose(it.row()))
        self.table = t
        self.open_button = QPushButton("Open session")
        self.open_button.clicked.connect(lambda: self._choose(t.currentRow()))
        close = QPushButton("Close")
        close.clicked.connect(self.close)
        buttons = QHBoxLayout()
        buttons.addStretch(1)
        buttons.addWidget(self.open_button)
        buttons.addWidget(close)
        lay = QVBoxLayout(self)
        lay.addWidget(self.header)
        lay.addWidget(t, 1)
        lay.addLayout(buttons)

    def row_of(self, table_row: int) -> int:
        """The summary row shown at `table_row` (the table may be sorted)."""
        item = self.table.item(table_row, 0)
        return int(item.data(Qt.ItemDataRole.UserRole))

    def _choose(self, table_row: int) -> None:
        if table_row < 0:
            return
        self.sessionChosen.emit(str(self.summary.session_path(self.row_of(table_row))))

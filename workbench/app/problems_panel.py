"""The Problems list: every stage's findings in one table, filterable by kind and text;
activating a row asks the window to move the time, camera and selection there.

A labeller reports many findings per marker (a gap here, a fill there, low confidence
over the whole take): the list groups them, one row per stage, kind and marker (or per
stage and kind for findings about events) with a count; the row opens to the single
findings, and activating the group goes to its earliest one."""

from __future__ import annotations

from collections import Counter

from PyQt6.QtCore import Qt, pyqtSignal
from PyQt6.QtGui import QBrush, QColor
from PyQt6.QtWidgets import (QComboBox, QHBoxLayout, QLabel, QLineEdit, QTreeWidget,
                             QTreeWidgetItem, QVBoxLayout, QWidget)

from ..stages import Problem

SEVERITY_COLOURS = {"error": "#e04040", "warning": "#e0a030", "info": "#8ab4f8"}
KIND_TITLES = {"gap": "gap", "fill": "fill", "swap": "swap", "ghost": "ghost",
               "low_confidence": "low confidence", "skipped": "skipped",
               "costly_transition": "costly transition", "impossible": "impossible",
               "unreachable": "unreachable", "error": "error"}


# Triage order (worst first): a swap or a ghost corrupts the motion, an unreachable
# keystroke or a penetration makes the animation wrong, a low-confidence onset may be
# misplaced, a fill is usually right (it is listed so it can be checked).
SEVERITY_RANK = {"error": 0, "swap": 1, "ghost": 2, "unreachable": 3, "impossible": 3,
                 "penetration": 4, "low_confidence": 5, "skipped": 5, "costly_transition": 6,
                 "gap": 7, "fill": 8}


def rank(p: Problem) -> int:
    """Triage rank of a finding (0 worst); unknown kinds sit by their severity."""
    if p.kind in SEVERITY_RANK:
        return SEVERITY_RANK[p.kind]
    return {"error": 0, "warning": 5}.get(p.severity, 7)


def triage_order(problems: list[Problem], groups: list[list[int]]) -> list[list[int]]:
    """Groups worst first (by their worst member's rank), then the larger group, then time."""
    def key(ix: list[int]):
        first = problems[ix[0]]
        t = first.time_s if first.time_s is not None else (first.frame if first.frame is not None else -1.0)
        return (min(rank(problems[i]) for i in ix), -len(ix), t)
    return sorted(groups, key=key)


def where(p: Problem) -> str:
    parts = []
    if p.time_s is not None:
        parts.append(f"{p.time_s:.3f} s" + (f"–{p.end_s:.3f}" if p.end_s is not None else ""))
    if p.frame is not None:
        parts.append(f"fr {p.frame}" + (f"–{p.end_frame}" if p.end_frame is not None else ""))
    return " · ".join(parts)


WHOLE_TAKE = "whole take"


def take_ends(problems: list[Problem]) -> dict[str, float]:
    """Per stage, the last frame (or time) any finding reaches: the take's extent."""
    ends: dict[str, float] = {}
    for p in problems:
        e = p.end_frame if p.end_frame is not None else p.frame
        if e is None:
            continue
        ends[p.stage] = max(ends.get(p.stage, 0.0), float(e))
    return ends


def is_whole_take(p: Problem, ends: dict[str, float]) -> bool:
    """A finding about a marker over (almost) the whole take, e.g. "never seen"."""
    if not p.marker or p.frame is None or p.end_frame is None:
        return False
    end = ends.get(p.stage, 0.0)
    return end > 0 and p.frame <= 0.02 * end and p.end_frame >= 0.98 * end


def group_key(p: Problem, ends: dict[str, float] | None = None) -> tuple:
    """Findings with the same key share a row: stage, kind and the marker (or, for
    findings about events, stage and kind); findings over the whole take share one row
    per stage and kind whatever their marker."""
    if ends is not None and is_whole_take(p, ends):
        return (p.stage, p.kind, WHOLE_TAKE)
    return (p.stage, p.kind, p.marker or "")


def group_problems(problems: list[Problem]) -> list[list[int]]:
    """Indices of `problems` grouped by `group_key`, each group in time order, groups in
    order of their first finding."""
    groups: dict[tuple, list[int]] = {}
    ends = take_ends(problems)
    for i, p in enumerate(problems):
        groups.setdefault(group_key(p, ends), []).append(i)
    def start(i: int) -> float:
        p = problems[i]
        return p.time_s if p.time_s is not None else (p.frame if p.frame is not None else -1.0)
    out = [sorted(ix, key=start) for ix in groups.values()]
    return sorted(out, key=lambda ix: (start(ix[0]), ix[0]))


def group_where(problems: list[Problem]) -> str:
    """The span a group covers: first start to last end."""
    ts = [p.time_s for p in problems if p.time_s is not None]
    te = [p.end_s if p.end_s is not None else p.time_s for p in problems if p.time_s is not None]
    if ts:
        return f"{min(ts):.3f}–{max(te):.3f} s"
    fs = [p.frame for p in problems if p.frame is not None]
    if fs:
        fe = [p.end_frame if p.end_frame is not None else p.frame for p in problems if p.frame is not None]
        return f"fr {min(fs)}–{max(fe)}"
    return ""


def group_message(problems: list[Problem]) -> str:
    """What a group says: the single message, or the count and a frame/duration total."""
    if len(problems) == 1:
        return problems[0].message
    p = problems[0]
    markers = list(dict.fromkeys(q.marker for q in problems if q.marker))
    if len(markers) > 1:  # the whole-take group
        shown = ", ".join(markers[:10]) + (" …" if len(markers) > 10 else "")
        return (f"{len(markers)} markers with {KIND_TITLES.get(p.kind, p.kind)} over the whole take "
                f"(e.g. “{p.message}”): {shown}")
    frames = sum((q.end_frame - q.frame + 1) for q in problems
                 if q.frame is not None and q.end_frame is not None)
    subject = p.marker or ("events" if any(q.event is not None for q in problems) else "findings")
    extra = f", {frames} frames in all" if frames else ""
    events = [q.event for q in problems if q.event is not None]
    if events and not p.marker:
        shown = ", ".join(str(e) for e in events[:8]) + (" …" if len(events) > 8 else "")
        extra += f": events {shown}"
    return f"{len(problems)} × {KIND_TITLES.get(p.kind, p.kind)} of {subject}{extra}"


def what(p: Problem) -> str:
    if p.marker:
        return p.marker
    if p.event is not None:
        return f"event {p.event}"
    return ""


class _Item(QTreeWidgetItem):
    """A row that sorts the kind column by triage order and the count and the time
    columns by number."""

    ORDER = Qt.ItemDataRole.UserRole + 1

    def __lt__(self, other) -> bool:
        col = self.treeWidget().sortColumn() if self.treeWidget() else 0
        if col == 0:
            a, b = self.data(0, self.ORDER), other.data(0, self.ORDER)
            if a is not None and b is not None:
                return a < b
        if col in (1, 3):
            a = self.data(col, Qt.ItemDataRole.UserRole)
            b = other.data(col, Qt.ItemDataRole.UserRole)
            if a is not None and b is not None and a != b:
                return a < b
            return self.data(0, Qt.ItemDataRole.UserRole) < other.data(0, Qt.ItemDataRole.UserRole)
        return super().__lt__(other)


class ProblemsPanel(QWidget):
    problemActivated = pyqtSignal(object)

    COLUMNS = ["Kind", "#", "What", "Where", "Stage", "Message"]

    def __init__(self, parent=None) -> None:
        super().__init__(parent)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(2, 2, 2, 2)
        row = QHBoxLayout()
        self.kind = QComboBox()
        self.kind.setToolTip("Show one kind of problem")
        self.kind.currentIndexChanged.connect(self._filter)
        self.text = QLineEdit()
        self.text.setPlaceholderText("filter: marker, event, stage, text…")
        self.text.textChanged.connect(self._filter)
        row.addWidget(self.kind, 1)
        row.addWidget(self.text, 2)
        lay.addLayout(row)
        self.count = QLabel("")
        lay.addWidget(self.count)
        self.tree = QTreeWidget()
        self.tree.setColumnCount(len(self.COLUMNS))
        self.tree.setHeaderLabels(self.COLUMNS)
        self.tree.setRootIsDecorated(True)
        self.tree.setSortingEnabled(True)
        self.tree.setUniformRowHeights(True)
        self.tree.itemActivated.connect(self._activated)
        self.tree.itemClicked.connect(self._activated)
        lay.addWidget(self.tree, 1)
        self.problems: list[Problem] = []
        self.groups: list[list[int]] = []
        self.cursor: int | None = None  # index into the triage order of F8 / Shift+F8

    def _row(self, p: Problem, idx: int, count: int = 1, members: list[Problem] | None = None):
        members = members or [p]
        markers = {q.marker for q in members if q.marker}
        subject = what(p) if len(markers) <= 1 else f"{len(markers)} markers"
        if not subject and count == 1:  # no marker or event (a ghost): say what it is here,
            subject = p.message if len(p.message) <= 48 else p.message[:47] + "…"  # the dock is narrow
        place = where(p) if count == 1 else group_where(members)
        if len(markers) > 1:
            place = WHOLE_TAKE
        it = _Item([KIND_TITLES.get(p.kind, p.kind), str(count) if count > 1 else "", subject,
                    place, p.stage, group_message(members)])
        it.setData(0, Qt.ItemDataRole.UserRole, idx)
        # sort "where" by time and "#" by number, not text
        it.setData(1, Qt.ItemDataRole.UserRole, count)
        it.setData(3, Qt.ItemDataRole.UserRole, p.time_s if p.time_s is not None else -1.0)
        worst = max(members, key=lambda q: ("info", "warning", "error").index(q.severity)
                    if q.severity in ("info", "warning", "error") else 0)
        it.setForeground(0, QBrush(QColor(SEVERITY_COLOURS.get(worst.severity, "#ccc"))))
        for c in range(6):
            it.setToolTip(c, group_message(members))
        return it

    def set_problems(self, problems: list[Problem]) -> None:
        self.problems = list(problems)
        current = self.kind.currentData()
        counts = Counter(p.kind for p in self.problems)
        self.kind.blockSignals(True)
        self.kind.clear()
        self.kind.addItem(f"All kinds ({len(self.problems)})", None)
        for k, n in sorted(counts.items()):
            self.kind.addItem(f"{KIND_TITLES.get(k, k)} ({n})", k)
        i = self.kind.findData(current)
        self.kind.setCurrentIndex(max(i, 0))
        self.kind.blockSignals(False)
        self.tree.setSortingEnabled(False)
        self.tree.clear()
        self.cursor = None
        self.groups = triage_order(self.problems, group_problems(self.problems))
        for g, ix in enumerate(self.groups):
            members = [self.problems[i] for i in ix]
            top = self._row(members[0], ix[0], len(ix), members)
            top.setData(0, _Item.ORDER, g)
            if len(ix) > 1:
                for j, i in enumerate(ix):
                    ch = self._row(self.problems[i], i)
                    ch.setData(0, _Item.ORDER, j)
                    top.addChild(ch)
            self.tree.addTopLevelItem(top)
        self.tree.setSortingEnabled(True)
        self.tree.sortByColumn(0, Qt.SortOrder.AscendingOrder)
        for c in range(5):
            self.tree.resizeColumnToContents(c)
        # the dock is narrow: the kind needs no more than its word, the subject says what
        self.tree.setColumnWidth(0, min(self.tree.columnWidth(0), 150))
        self.tree.setColumnWidth(2, min(self.tree.columnWidth(2), 190))
        self._filter()

    def _matches(self, p: Problem, kind, text: str) -> bool:
        return (kind is None or p.kind == kind) and (
            not text or text in " ".join([p.kind, p.stage, p.message, what(p), where(p)]).lower())

    def _filter(self, *_a) -> None:
        kind = self.kind.currentData()
        text = self.text.text().strip().lower()
        shown = 0
        for i in range(self.tree.topLevelItemCount()):
            top = self.tree.topLevelItem(i)
            if top.childCount() == 0:
                ok = self._matches(self.problems[top.data(0, Qt.ItemDataRole.UserRole)], kind, text)
                top.setHidden(not ok)
                shown += ok
                continue
            any_ok = 0
            for j in range(top.childCount()):
                ch = top.child(j)
                ok = self._matches(self.problems[ch.data(0, Qt.ItemDataRole.UserRole)], kind, text)
                ch.setHidden(not ok)
                any_ok += ok
            top.setHidden(not any_ok)
            shown += any_ok
        rows = sum(not self.tree.topLevelItem(i).isHidden() for i in range(self.tree.topLevelItemCount()))
        self.count.setText(f"{shown} of {len(self.problems)} shown in {rows} rows" if self.problems
                           else "No problems reported (run the stages to find some).")

    def _visible_items(self) -> list[QTreeWidgetItem]:
        """The single findings' rows the filter shows, in the list's (triage) order."""
        out = []
        for i in range(self.tree.topLevelItemCount()):
            it = self.tree.topLevelItem(i)
            if it.isHidden():
                continue
            if it.childCount() == 0:
                out.append(it)
            for j in range(it.childCount()):
                if not it.child(j).isHidden():
                    out.append(it.child(j))
        return out

    def step(self, delta: int) -> Problem | None:
        """Next (`delta` > 0) or previous finding in the list's order (F8 / Shift+F8),
        wrapping round: selects its row, opens its group, and asks the window to go there."""
        items = self._visible_items()
        if not items:
            return None
        cur = self.tree.currentItem()
        pos = next((k for k, it in enumerate(items) if it is cur), None)
        if pos is None:
            pos = -1 if delta > 0 else 0
        pos = (pos + (1 if delta > 0 else -1)) % len(items)
        it = items[pos]
        if it.parent() is not None:
            it.parent().setExpanded(True)
        self.tree.setCurrentItem(it)
        self.tree.scrollToItem(it)
        self.cursor = pos
        p = self.problems[it.data(0, Qt.ItemDataRole.UserRole)]
        self.count.setText(f"problem {pos + 1} of {len(items)} (F8 next, Shift+F8 previous)")
        self.problemActivated.emit(p)
        return p

    def visible_problems(self) -> list[Problem]:
        """The findings shown (inside their groups), in the list's order."""
        return [self.problems[it.data(0, Qt.ItemDataRole.UserRole)] for it in self._visible_items()]

    def visible_rows(self) -> int:
        return sum(not self.tree.topLevelItem(i).isHidden() for i in range(self.tree.topLevelItemCount()))

    def _activated(self, item: QTreeWidgetItem, _col: int = 0) -> None:
        if item.childCount():  # a group: its earliest finding that the filter shows
            for j in range(item.childCount()):
                ch = item.child(j)
                if not ch.isHidden():
                    item = ch
                    break
        self.problemActivated.emit(self.problems[item.data(0, Qt.ItemDataRole.UserRole)])

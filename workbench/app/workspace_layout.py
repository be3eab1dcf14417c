"""Applying the workspaces of `workspaces` to the main window, and remembering them.

`WorkspaceSwitcher` adds View → Workspace (Ctrl+1/2/3, and Ctrl+4 for the overview),
shows and hides the views and docks a workspace declares, shares the centre's height
as declared, and keeps each workspace's layout as the user left it (dock sizes, splitter
positions) when they switch away and back. With a `QSettings` it also remembers, across
runs, the last workspace and every workspace's layout (`pianocg open` passes one; tests
and snapshots do not, so they always start from the declared layouts).
"""

from __future__ import annotations

from PyQt6.QtCore import QByteArray, QSettings, Qt, QTimer
from PyQt6.QtGui import QAction, QActionGroup, QKeySequence

from .workspaces import NAMES, WORKSPACES, Workspace, centre_rows, shows, workspace

LAYOUT_VERSION = 1


class WorkspaceSwitcher:
    """The window's current workspace and the saved layouts (see the module docstring)."""

    def __init__(self, win, settings: QSettings | None = None) -> None:
        self.win = win
        self.settings = settings
        self.current: Workspace | None = None
        self.saved: dict[str, tuple[QByteArray, QByteArray, QByteArray]] = {}
        self.actions: dict[str, QAction] = {}
        if settings is not None:
            for name in NAMES:
                v = [settings.value(f"workspaces/{name}/{part}") for part in ("window", "centre", "3d")]
                if all(isinstance(x, QByteArray) and not x.isEmpty() for x in v):
                    self.saved[name] = tuple(v)

    def build_menu(self, menu) -> None:
        group = QActionGroup(self.win)
        group.setExclusive(True)
        for w in WORKSPACES:
            a = QAction(f"Workspace: {w.title}", self.win)
            a.setCheckable(True)
            a.setShortcut(QKeySequence(w.key))
            # the window's own (two windows open must not make Ctrl+1 ambiguous)
            a.setShortcutContext(Qt.ShortcutContext.WindowShortcut)
            a.setToolTip(w.tip)
            a.setStatusTip(w.tip)
            a.triggered.connect(lambda _c=False, n=w.name: self.set(n))
            group.addAction(a)
            menu.addAction(a)
            self.actions[w.name] = a
        a = QAction("Reset the workspace's layout", self.win)
        a.triggered.connect(self.reset_current)
        menu.addAction(a)

    def initial(self) -> str:
        """The workspace to open with: the last one used (with settings), else Motion."""
        if self.settings is not None:
            name = str(self.settings.value("workspaces/current", "") or "")
            if name in NAMES:
                return name
        return "motion"

    # ------------------------------------------------------------------ switching
    def set(self, name: str, restore: bool = True) -> Workspace:
        """Switch to workspace `name` (ValueError for an unknown name)."""
        ws = workspace(name)
        if self.current is not None:
            self._save(self.current.name)
        self.current = ws
        self._apply(ws)
        if restore and ws.name in self.saved:
            w, c, t = self.saved[ws.name]
            self.win.restoreState(w, LAYOUT_VERSION)
            self.win.centre.restoreState(c)
            self.win.three_d.restoreState(t)
            self._apply_visibility(ws)  # what shows is the workspace's, only sizes are the user's
        if ws.name in self.actions:
            self.actions[ws.name].setChecked(True)
        if self.settings is not None:
            self.settings.setValue("workspaces/current", ws.name)
        self.win.workspace_changed(ws)
        return ws

    def reset_current(self) -> None:
        if self.current is not None:
            self.saved.pop(self.current.name, None)
            name, self.current = self.current.name, None
            self.set(name, restore=False)

    def _save(self, name: str) -> None:
        w = self.win
        self.saved[name] = (w.saveState(LAYOUT_VERSION), w.centre.saveState(), w.three_d.saveState())

    def store(self) -> None:
        """Write the current and every saved layout to the settings (at close)."""
        if self.current is not None:
            self._save(self.current.name)
        if self.settings is None:
            return
        for name, parts in self.saved.items():
            for part, v in zip(("window", "centre", "3d"), parts):
                self.settings.setValue(f"workspaces/{name}/{part}", v)
        if self.current is not None:
            self.settings.setValue("workspaces/current", self.current.name)
        self.settings.sync()

    # -------------------------------------------------------------------- layout
    def _apply_visibility(self, ws: Workspace) -> None:
        w = self.win
        w.spectrogram.setVisible(shows(ws, "spectrogram"))
        w.spectrogram.set_lane_only(ws.lane_only)
        w.score_view.setVisible(shows(ws, "score"))
        w.view_widget("trajectories").setVisible(shows(ws, "trajectories"))
        w.view_widget("playback").setVisible(shows(ws, "playback"))
        w.three_d.setVisible(shows(ws, "trajectories") or shows(ws, "playback"))
        w.left_dock.setVisible(ws.left)
        w.right_dock.setVisible(ws.right)
        w.transport.set_gaps_visible(ws.gaps)

    def _apply(self, ws: Workspace) -> None:
        w = self.win
        self._apply_visibility(ws)
        if ws.right and ws.tab in w.side_tab_names:
            w.side_tabs.setCurrentIndex(w.side_tab_names.index(ws.tab))
        docks, sizes = [], []
        if ws.left:
            docks.append(w.left_dock)
            sizes.append(ws.dock_px[0])
        if ws.right:
            docks.append(w.right_dock)
            sizes.append(ws.dock_px[1])
        if docks:
            w.resizeDocks(docks, sizes, Qt.Orientation.Horizontal)
        rows = dict(centre_rows(ws))
        order = ("spectrogram", "score", "3d")
        total = max(w.centre.height(), 600)
        share = sum(rows.values()) or 1
        w.centre.setSizes([int(total * rows.get(k, 0) / share) for k in order])
        for i, k in enumerate(order):
            w.centre.setStretchFactor(i, rows.get(k, 0))
        if shows(ws, "trajectories") and shows(ws, "playback"):
            w.three_d.setSizes([500, 500])
        # the docks settle their sizes once the layout has run; apply the shares again then
        QTimer.singleShot(0, lambda: self.current is ws and self._resize_rows(ws))

    def _resize_rows(self, ws: Workspace) -> None:
        w = self.win
        if ws.name in self.saved:
            return
        rows = dict(centre_rows(ws))
        order = ("spectrogram", "score", "3d")
        total = w.centre.height()
        share = sum(rows.values()) or 1
        if total > 0:
            w.centre.setSizes([int(total * rows.get(k, 0) / share) for k in order])

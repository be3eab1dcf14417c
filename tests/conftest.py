"""Shared fixtures. GUI tests run under the Xvfb display that pytest-xvfb starts."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("QT_QPA_PLATFORM", "xcb")
os.environ.setdefault("PYVISTA_OFF_SCREEN", "false")


_NULL_SINK = None


def pytest_configure(config):
    """With no sound server (CI, Xvfb), a private PulseAudio with a null sink, so
    QtMultimedia really plays and the audio clock is tested as on a desktop."""
    global _NULL_SINK
    try:
        from workbench.app.null_sink import start_null_sink

        _NULL_SINK = start_null_sink()
    except Exception:  # no PulseAudio: the audio tests then check the timer fallback
        _NULL_SINK = None


def pytest_unconfigure(config):
    if _NULL_SINK is not None:
        _NULL_SINK.stop()


@pytest.fixture
def tmp_session(tmp_path):
    """An empty session folder with a session.toml and nothing else."""
    from workbench.session import create_session

    return create_session(tmp_path / "s", {}, name="empty")


def pytest_collection_modifyitems(session, config, items):
    """GUI tests run last (the batch tests just before them): Qt and VTK objects they
    leave for the garbage collector are then never finalised in the middle of another test (a collection triggered inside,
    say, a numba compilation once crashed the interpreter)."""
    gui = [i for i in items if i.module.__name__.split(".")[-1].startswith("test_app")]
    # the batch tests leave Dask's threads and numba's thread pool running in this process,
    # after which the bone solver (rightly) no longer forks: they run after the other
    # non-GUI tests, so the fork tests see a process with one thread
    batch = [i for i in items if i.module.__name__.split(".")[-1] == "test_batch"]
    rest = [i for i in items if i not in gui and i not in batch]
    items[:] = rest + batch + gui


@pytest.fixture(autouse=True, scope="module")
def _tidy_qt_after_gui_module(request):
    """GUI test modules run with the automatic garbage collector off; afterwards every
    top-level widget is closed and garbage is collected while the QApplication and the
    display are still alive, on the main thread, with no event pending.

    Twice a fresh clone's run crashed (segmentation fault) when an automatic collection
    finalised Qt/VTK objects of an earlier GUI test at an arbitrary moment.
    """
    gui = request.module.__name__.split(".")[-1].startswith("test_app")
    import gc

    if gui:
        gc.collect()
        gc.disable()
    try:
        yield
    finally:
        if gui:
            try:
                from PyQt6.QtWidgets import QApplication

                app = QApplication.instance()
                if app is not None:
                    for w in app.topLevelWidgets():
                        w.close()
                        # only our own windows are deleted: pyqtgraph keeps parentless
                        # menus and control panels for its plots, which go with the plots;
                        # deleting them as well as a window holding those plots crashed
                        # the window's deletion (in QGraphicsScene::clear)
                        if type(w).__module__.startswith("workbench."):
                            w.deleteLater()
                    app.processEvents()
                    gc.collect()
                    app.processEvents()
            finally:
                gc.enable()

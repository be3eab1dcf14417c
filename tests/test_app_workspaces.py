"""The app for its three jobs: workspaces (Ctrl+1/2/3) whose main view dominates and that
are remembered, the playback close-up, F8 triage of problems worst first, main and
Advanced parameters, the onsets a live change moved, slowed audio that keeps its pitch,
audio really played through the (null-sink) device as the clock, and an end-to-end run
through the real window. Fixtures are built in code (tests/test_app_support.py)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from PyQt6.QtCore import QSettings, Qt, QTimer

from test_app_support import EnvelopeOnsets, GapFinder, make_motion, make_session
from workbench.app.audio import render_chunk, render_stretch
from workbench.app.compute import KeyMark, follow_track, key_marks, moved_onsets
from workbench.app.params_panel import split_main
from workbench.app.problems_panel import rank, triage_order, group_problems
from workbench.app.workspaces import NAMES, WORKSPACES, centre_rows, shows, workspace
from workbench.model import Onsets
from workbench.session import Session
from workbench.stages import Problem, Registry, param_specs

WAIT_MS = 60000


# ----------------------------------------------------------------- plain data
def test_workspaces_are_plain_data_with_distinct_keys():
    assert {"labelling", "onsets", "motion"} <= set(NAMES)
    keys = [w.key for w in WORKSPACES]
    assert len(set(keys)) == len(keys) and {"Ctrl+1", "Ctrl+2", "Ctrl+3"} <= set(keys)
    for w in WORKSPACES:
        assert shows(w, w.main)
    assert workspace(" Motion ").name == "motion"
    with pytest.raises(ValueError, match="choose labelling"):
        workspace("sculpting")
    rows = dict(centre_rows(workspace("motion")))
    assert rows["3d"] > rows["score"] > rows["spectrogram"] > 0  # the playback dominates


def test_main_parameters_first_the_rest_advanced():
    from pianocg_plugins.onset_dp.stage import OnsetParams

    main, adv = split_main(param_specs(OnsetParams))
    assert main[0] == "noise" and "noise" not in adv and len(adv) >= 5
    assert set(main) | set(adv) == {s.name for s in param_specs(OnsetParams)}
    # a stage that marks none shows every parameter as main
    from test_app_support import EnvelopeParams

    main, adv = split_main(param_specs(EnvelopeParams))
    assert main == ["noise", "hop"] and adv == []


def test_moved_onsets_over_the_threshold_largest_first():
    ev = np.arange(5)
    p = [(60,)] * 5
    a = Onsets(ev, np.array([1.0, 2.0, 3.0, 4.0, 5.0]), p)
    b = Onsets(ev, np.array([1.01, 2.03, 2.9, np.nan, 5.0]), p)
    m = moved_onsets(a, b, 0.025)
    assert [x.event for x in m] == [3, 2, 1]  # became skipped (inf), −100 ms, +30 ms
    assert m[1].shift_ms == pytest.approx(-100.0) and m[2].shift_ms == pytest.approx(30.0)
    assert moved_onsets(a, a) == [] and moved_onsets(None, b) == []


def test_keystroke_grades_and_timing_against_onsets():
    on = Onsets(np.arange(3), np.array([1.0, 2.0, 3.0]), [(60,), (62,), (64,)])
    rows = [{"time_s": 1.005, "midi": 60, "hand": "right", "finger": 1, "error_mm": 1.0},
            {"time_s": 2.020, "midi": 62, "hand": "right", "finger": 2, "error_mm": 1.0},
            {"time_s": 3.000, "midi": 64, "hand": "left", "finger": 3, "error_mm": 9.0},
            {"time_s": 3.5, "midi": 65, "hand": "left", "finger": 4, "error_mm": None}]
    m = key_marks(rows, on)
    assert [k.grade for k in m] == ["green", "amber", "red", "green"]
    assert m[0].timing_ms == pytest.approx(5.0) and m[1].timing_ms == pytest.approx(20.0)
    assert m[3].timing_ms is None and "F4" in m[3].label()
    assert "timing +20 ms" in m[1].label()
    assert "timing 0 ms" in KeyMark(0.0, 60, "right", 1, 0.5, -0.3).label()
    assert KeyMark(0.0, 60, "right", 1, 0.5, 0.0, unreachable="too far").grade == "red"


def test_the_animation_plays_where_the_audio_is():
    """The bone model animates the score's nominal times; the timeline runs on the audio:
    an event's strike shows at its detected onset, the lead-in before it runs at real time."""
    from workbench.app.compute import motion_time_map

    nominal = np.array([0.0, 0.5, 1.0, 1.5])

    class S:
        def nominal_times(self):
            return nominal

        def __len__(self):
            return 4

    on = Onsets(np.arange(4), np.array([2.0, 2.8, np.nan, 4.0]), [(60,)] * 4)
    tm = motion_time_map(S(), on, offset_s=0.5)
    assert tm.motion_time(2.8) == pytest.approx(0.5 + 0.5)  # event 1 heard at 2.8 s
    assert tm.motion_time(1.0) == pytest.approx(-1.0 + 0.5)  # the lead-in at real time
    assert float(tm.audio_time(1.5)) == pytest.approx(4.0)
    assert float(tm.audio_time(1.0)) == pytest.approx(3.4)  # the skipped event interpolated
    rows = [{"time_s": 0.5, "midi": 60, "hand": "right", "finger": 1, "error_mm": 1.0}]
    from workbench.app.data import Keystroke

    ks = [Keystroke(1, 3.0, 2.812, 2.8)]
    m = key_marks(rows, on, time_map=tm, keystrokes=ks, nominal=nominal)
    assert m[0].time_s == pytest.approx(2.8) and m[0].motion_s == pytest.approx(1.0)
    assert m[0].timing_ms == pytest.approx(12.0) and m[0].grade == "amber"


def test_close_up_follows_the_hand_that_plays():
    m = make_motion(seconds=4.0, rate=60.0)
    world = m.world_positions()
    names = list(m.skeleton.names)
    left = world.copy()
    left[..., 0] -= 600.0  # a left hand, 600 mm to the left
    both = np.concatenate([world, left], axis=1)
    names2 = names + ["L_" + n[2:] for n in names]
    marks = [KeyMark(t, 60, "right", 1, 1.0, 0.0) for t in (0.2, 0.5, 0.8)] + \
            [KeyMark(t, 40, "left", 1, 1.0, 0.0) for t in (2.5, 2.8, 3.1)]
    tr = follow_track(both, names2, 60.0, marks, smooth_s=0.2)
    wrist = names.index("R_WRIST")
    assert abs(tr[30, 0] - world[30, wrist, 0]) < abs(tr[30, 0] - left[30, wrist, 0])
    assert abs(tr[170, 0] - left[170, wrist, 0]) < abs(tr[170, 0] - world[170, wrist, 0])


def _peak_hz(y: np.ndarray, rate: float) -> float:
    spec = np.abs(np.fft.rfft(y * np.hanning(len(y))))
    return float(np.fft.rfftfreq(len(y), 1.0 / rate)[int(np.argmax(spec))])


def test_slowed_audio_keeps_its_pitch_or_plays_as_a_tape():
    rate_in, rate_out = 44100, 48000
    x = (0.5 * np.sin(2 * np.pi * 440.0 * np.arange(rate_in * 4) / rate_in)).astype(np.float32)
    kept = np.concatenate([render_stretch(x, rate_in, 0.0, 0.5, k, 4800, rate_out)
                           for k in range(0, 48000, 4800)])  # in chunks, as the feed writes
    assert abs(_peak_hz(kept, rate_out) - 440.0) < 5.0
    assert np.sqrt(np.mean(kept[2000:] ** 2)) == pytest.approx(0.5 / np.sqrt(2), rel=0.2)
    whole = render_stretch(x, rate_in, 0.0, 0.5, 0, 48000, rate_out)
    assert np.allclose(kept, whole, atol=1e-5)  # chunks join without a seam
    tape, _pos = render_chunk(x, rate_in, 0.0, 0.5, 48000, rate_out)
    assert abs(_peak_hz(tape, rate_out) - 220.0) < 5.0


def test_triage_puts_swaps_and_ghosts_before_fills():
    ps = [Problem("l", "fill", "filled", time_s=1.0, marker="A"),
          Problem("l", "fill", "filled", time_s=2.0, marker="A"),
          Problem("o", "low_confidence", "weak", time_s=0.5, event=3),
          Problem("l", "ghost", "a ghost", time_s=4.0, marker="B"),
          Problem("l", "swap", "swapped", time_s=9.0, marker="C")]
    order = triage_order(ps, group_problems(ps))
    kinds = [ps[g[0]].kind for g in order]
    assert kinds == ["swap", "ghost", "low_confidence", "fill"]
    assert [rank(ps[g[0]]) for g in order] == sorted(rank(ps[g[0]]) for g in order)


# ------------------------------------------------------------------ the window
@pytest.fixture(scope="module")
def wins(qapp, tmp_path_factory):
    """One window (opening two VTK views is the slow part) with its own settings file."""
    from pianocg_plugins.fingering import Fingering
    from workbench.app.main import MainWindow

    reg = Registry(use_entry_points=False)
    for s in (EnvelopeOnsets, GapFinder, Fingering):
        reg.register(s)
    ini = tmp_path_factory.mktemp("settings") / "workbench.ini"
    settings = QSettings(str(ini), QSettings.Format.IniFormat)
    win = MainWindow(None, dialogs=False, registry_=reg, settings=settings)
    win.resize(1600, 1000)
    win.show()
    yield win, reg, ini
    win.close()
    win.deleteLater()
    qapp.processEvents()


def activate(qtbot, win) -> None:
    """Make `win` the active window, so its shortcuts take key presses (as a user's would)."""
    from PyQt6.QtWidgets import QApplication

    win.activateWindow()
    win.raise_()
    qtbot.waitUntil(lambda: QApplication.activeWindow() is win, timeout=10000)


def opened(qtbot, wins, root):
    win, reg, _ = wins
    win.errors.clear()
    assert win.open_session(Session(root, reg))
    qtbot.waitExposed(win)
    assert win.settle(120)
    activate(qtbot, win)
    return win


def test_workspaces_switch_with_ctrl_keys_and_their_main_view_dominates(qtbot, tmp_path, wins):
    win = opened(qtbot, wins, make_session(tmp_path / "s", labelled=True))
    win.playback.set_data(make_motion(seconds=8.0, rate=60.0))
    for name, key in (("labelling", Qt.Key.Key_1), ("onsets", Qt.Key.Key_2), ("motion", Qt.Key.Key_3)):
        qtbot.keyClick(win, key, Qt.KeyboardModifier.ControlModifier)
        qtbot.wait(50)
        assert win.workspaces.current.name == name
        assert win.workspaces.actions[name].isChecked()
        assert win.main_view().isVisible()
        assert win.main_view_share() >= 0.5, (name, win.main_view_share())
        assert f"[{win.workspaces.current.title}]" in win.windowTitle()
    # Onsets: the onset stage's panel is open with the noise slider first
    win.set_workspace("onsets")
    assert win.pipeline.current_stage() == "envelope_onsets"
    assert win.side_tabs.currentWidget() is win.onset_table
    assert win.onset_table.tree.topLevelItemCount() == len(win.data.onsets)
    # Labelling: the marker list shows the capture's markers, worst gaps first
    win.set_workspace("labelling")
    ml = win.markers_list
    assert len(ml.rows) == win.trajectories.capture.n_markers
    first = ml.tree.topLevelItem(0)
    assert int(first.text(2)) == max(r.missing for r in ml.rows) > 0
    ml.tree.itemClicked.emit(first, 0)
    assert win.trajectories.selected_marker == first.text(0)
    # a layout the user changed is kept when switching away and back
    win.centre.setSizes([500, 100, 100]) if not win.spectrogram.isVisible() else None
    win.set_workspace("motion")
    sizes = win.centre.sizes()
    win.centre.setSizes([sizes[0] + 80, sizes[1], max(sizes[2] - 80, 50)])
    kept = win.centre.sizes()
    win.set_workspace("onsets")
    win.set_workspace("motion")
    assert win.centre.sizes() == kept


def test_the_last_workspace_is_remembered_across_runs(qtbot, tmp_path, wins):
    from workbench.app.main import MainWindow

    win, reg, ini = wins
    win.set_workspace("onsets")
    win.workspaces.store()
    again = MainWindow(None, dialogs=False, registry_=reg,
                       settings=QSettings(str(ini), QSettings.Format.IniFormat))
    try:
        assert again.workspaces.current.name == "onsets"
        assert "onsets" in again.workspaces.saved
    finally:
        again.close()
        again.deleteLater()


def test_f8_steps_through_problems_worst_first_moving_time_and_selection(qtbot, tmp_path, wins):
    win = opened(qtbot, wins, make_session(tmp_path / "s", labelled=True))
    win.set_workspace("labelling")
    ps = [Problem("t", "fill", "R_THUMB_NAIL filled", clock="capture", time_s=1.0, frame=120,
                  end_frame=130, marker="R_THUMB_NAIL"),
          Problem("t", "swap", "R_RING_NAIL ↔ R_LITTLE_NAIL", clock="capture", time_s=3.0,
                  frame=360, marker="R_RING_NAIL"),
          Problem("t", "ghost", "a ghost beside L_INDEX_NAIL", clock="capture", time_s=2.0,
                  frame=240, marker="L_INDEX_NAIL")]
    win.problems.set_problems(ps)
    qtbot.keyClick(win, Qt.Key.Key_F8)
    assert win.problems.tree.currentItem() is not None
    assert win.trajectories.selected_marker == "R_RING_NAIL"
    assert win.timeline.time == pytest.approx(3.0, abs=1e-6)
    qtbot.keyClick(win, Qt.Key.Key_F8)
    assert win.trajectories.selected_marker == "L_INDEX_NAIL"
    assert win.timeline.time == pytest.approx(2.0, abs=1e-6)
    qtbot.keyClick(win, Qt.Key.Key_F8, Qt.KeyboardModifier.ShiftModifier)
    assert win.trajectories.selected_marker == "R_RING_NAIL"
    assert "problem 1 of 3" in win.problems.count.text()
    win.problems.set_problems([])
    assert win.next_problem(1) is None


def test_live_noise_change_keeps_the_old_onsets_and_lists_the_moved(qtbot, tmp_path, wins):
    win = opened(qtbot, wins, make_session(tmp_path / "s", outputs=False))
    win.run_stage("envelope_onsets")
    qtbot.waitUntil(lambda: win.data.onsets is not None, timeout=WAIT_MS)
    assert win.settle(60)
    before = win.data.onsets
    win.set_workspace("onsets")
    panel = win.pipeline.panel("envelope_onsets")
    noise = panel.widgets["noise"]
    noise.slider.setValue(noise.slider.maximum() * 7 // 10)  # as a drag ends there
    qtbot.waitUntil(lambda: win.data.onsets is not before and win.spectrogram.n_previous_spots() > 0,
                    timeout=WAIT_MS)
    assert win.settle(60)
    want = moved_onsets(before, win.data.onsets, 0.025)
    assert [m.event for m in win.onset_table.moved] == [m.event for m in want]
    assert all(abs(m.shift_ms) > 25 for m in win.onset_table.moved)
    assert "noise" in win.onset_table.moved_label.text()
    n_old = sum(len(p) for t, p in zip(before.times_s, before.pitches) if np.isfinite(t))
    assert win.spectrogram.n_previous_spots() == n_old


def test_playback_close_up_marks_each_keystroke_when_it_happens(qtbot, tmp_path, wins):
    win = opened(qtbot, wins, make_session(tmp_path / "s"))
    win.set_workspace("motion")
    m = make_motion(seconds=6.0, rate=60.0)
    rows = [{"time_s": 1.0, "midi": 60, "hand": "right", "finger": 1, "error_mm": 1.0},
            {"time_s": 2.0, "midi": 64, "hand": "right", "finger": 3, "error_mm": 8.0}]
    win.playback.set_data(m, marks=key_marks(rows, None))
    win.playback.camera("close")
    assert win.playback.close_up and win.playback.track is not None
    win.timeline.set_time(1.05)
    shown = win.playback.shown_marks
    assert [k.midi for k in shown] == [60] and shown[0].grade == "green"
    assert "C4" in win.playback.mark_texts[0].GetInput()
    f1 = np.array(win.playback.plotter.camera.focal_point)
    win.timeline.set_time(2.1)
    assert [k.grade for k in win.playback.shown_marks] == ["red"]
    assert "E4" in win.playback.mark_texts[2].GetInput()
    f2 = np.array(win.playback.plotter.camera.focal_point)
    assert np.linalg.norm(f2 - f1) > 1.0  # the camera follows the hand
    win.timeline.set_time(4.0)
    assert win.playback.shown_marks == []


def test_moving_time_shows_the_small_offscreen_render_then_the_interactive_view(qtbot, tmp_path, wins):
    win = opened(qtbot, wins, make_session(tmp_path / "s"))
    win.set_workspace("motion")
    pb = win.playback
    pb.set_data(make_motion(seconds=6.0, rate=60.0))
    qtbot.wait(pb.RASTER_IDLE_MS + 100)
    n0 = pb.raster_renders
    for t in np.arange(1.0, 1.5, 1 / 30):
        win.timeline.set_time(float(t))
        qtbot.wait(5)
    assert pb.fast and pb.stack.currentWidget() is pb.raster
    assert pb.raster_renders > n0 and pb.raster.image is not None
    w, h = pb._fast_size()
    assert (pb.raster.image.width(), pb.raster.image.height()) == (w, h)
    assert w <= pb.stack.width() * pb.RASTER_SCALE + 1
    # the camera (the close-up following the hand) is the interactive one's
    assert np.allclose(pb._fast_plotter.camera.focal_point, pb.plotter.camera.focal_point)
    # the score cursor caught up with the last time
    qtbot.waitUntil(lambda: abs(win.score_view.cursor.value() - win.timeline.time) < 1e-6, timeout=2000)
    qtbot.waitUntil(lambda: not pb.fast, timeout=3000)
    assert pb.stack.currentWidget() is pb.plotter.interactor


def test_a_ghost_from_f8_is_selected_in_the_3d_view(qtbot, tmp_path, wins):
    from workbench.io import read_c3d, write_c3d

    root = make_session(tmp_path / "s", labelled=True)
    lab = read_c3d(root / "out" / "labelled.c3d")  # the labeller left one marker's point
    rate = lab.rate                                 # unlabelled around 1 s: a ghost
    lab.positions[int(0.9 * rate):int(1.2 * rate), 0] = np.nan
    write_c3d(root / "out" / "labelled.c3d", lab)
    win = opened(qtbot, wins, root)
    win.set_workspace("labelling")
    tv = win.trajectories
    win.go_to_problem(Problem("labeller", "ghost", "1 unlabelled point(s) for 36 frames", clock="capture",
                              time_s=1.0, end_s=1.1, frame=0, end_frame=10 ** 6))
    assert tv.ghost_frames == (0, 10 ** 6) and tv.selected_marker is None
    assert len(tv.unlabelled_now()) >= 1  # the ghost is there to be selected
    assert tv.l_selected.n_points == len(tv.unlabelled_now())
    win.select_marker(tv.capture.names[0])
    assert tv.ghost_frames is None


def test_audio_plays_through_the_device_and_the_playhead_follows_it(qtbot, tmp_path, wins):
    from workbench.app.audio import audio_device_status

    ok, what = audio_device_status()
    if not ok:
        pytest.skip(f"no audio output ({what}) and no PulseAudio to start a null sink")
    win = opened(qtbot, wins, make_session(tmp_path / "s", capture=False))
    clock = win.audio_clock
    win.timeline.model.set_speed(1.0)
    win.timeline.set_time(0.2)
    samples: list[tuple[float, float, float]] = []

    def painted(t: float) -> None:  # each time the views move: the playhead and the device
        if clock.sink is not None and win.timeline.model.playing:
            samples.append((time.perf_counter(), t, clock._t0 + clock.sink.processedUSecs() / 1e6))

    win.timeline.timeChanged.connect(painted)
    win.timeline.model.play()
    try:
        assert win.timeline.source == "audio", win.timeline.reason
        assert win.clock_label.text().startswith("clock: audio")
        qtbot.waitUntil(lambda: clock.sink is not None and clock.sink.processedUSecs() > 0, timeout=10000)
        samples.clear()
        qtbot.wait(3000)  # 3 s of sound
    finally:
        win.timeline.model.pause()
        win.timeline.timeChanged.disconnect(painted)
    s = np.array(samples)
    assert len(s) > 5
    wall, head, dev = s[:, 0] - s[0, 0], s[:, 1], s[:, 2]
    # the device really consumed the audio (in real time when the GUI thread keeps its
    # buffer full; a machine too busy for that plays it slower, and the playhead follows)
    assert 1.0 < dev[-1] - dev[0] <= wall[-1] + 0.1
    frame = 1.0 / 30.0  # one video frame
    lag = head - dev  # the playhead against what the device has played, at each frame
    assert np.mean(np.abs(lag) <= frame) >= 0.9, np.percentile(lag, [1, 50, 99])
    assert abs((head[-1] - head[0]) - (dev[-1] - dev[0])) <= frame  # no drift over 3 s


def test_end_to_end_open_run_tune_swap_undo_export_close(qtbot, tmp_path, wins):
    """Through the real window of its own (closing it closes its VTK views)."""
    from workbench.app.main import MainWindow
    from workbench.io import read_c3d

    _win, reg, _ = wins
    root = make_session(tmp_path / "s", outputs=False, labelled=True)
    win = MainWindow(root, dialogs=False, registry_=reg, open_after_paint=True)  # as `pianocg open`
    assert win.session is None  # the window paints first, then opens the session
    win.resize(1600, 1000)
    win.show()
    qtbot.waitExposed(win)
    qtbot.waitUntil(lambda: win.session is not None, timeout=WAIT_MS)
    assert win.settle(120) and win.errors == []
    activate(qtbot, win)
    # Run all (the Run menu's action)
    run_all = next(a for a in win.menuBar().actions() if a.text() == "&Run").menu().actions()[0]
    assert "all" in run_all.text().lower()
    run_all.trigger()
    qtbot.waitUntil(lambda: win.session_panel.states.get("onsets") == "fresh", timeout=WAIT_MS)
    assert win.settle(120) and win.data.onsets is not None
    assert len(win.problems.problems) > 0  # the gap finder's findings
    # drag the noise slider (Onsets workspace)
    qtbot.keyClick(win, Qt.Key.Key_2, Qt.KeyboardModifier.ControlModifier)
    assert win.workspaces.current.name == "onsets"
    noise = win.pipeline.panel("envelope_onsets").widgets["noise"]
    for v in np.linspace(noise.slider.value(), noise.slider.maximum() // 2, 6).astype(int):
        noise.slider.setValue(int(v))
        qtbot.wait(30)
    tuned = float(noise.value())
    qtbot.waitUntil(lambda: (win.session.record("envelope_onsets") or {}).get("params", {}).get("noise")
                    == pytest.approx(tuned), timeout=WAIT_MS)
    assert win.settle(60)
    # swap two markers (Labelling workspace), undo, redo
    qtbot.keyClick(win, Qt.Key.Key_1, Qt.KeyboardModifier.ControlModifier)
    assert win.workspaces.current.name == "labelling"
    c0 = win.session.load("labelled")
    a, b = c0.index("R_RING_NAIL"), c0.index("R_LITTLE_NAIL")
    win.trajectories.select_marker("R_RING_NAIL")
    win.trajectories.swap_with.setCurrentText("R_LITTLE_NAIL")
    win.trajectories.set_swap_range(200, 260)
    qtbot.mouseClick(win.trajectories.swap_button, Qt.MouseButton.LeftButton)
    assert win.settle(30)
    assert np.allclose(win.session.load("labelled").positions[230, a], c0.positions[230, b])
    win.undo_action.trigger()
    assert win.settle(30)
    assert np.allclose(win.session.load("labelled").positions[230, a], c0.positions[230, a])
    win.redo_action.trigger()  # and keep the swap
    assert win.settle(30)
    # export the labelled capture
    out = tmp_path / "exported.c3d"
    assert win.export_output("labelled", out)
    e = read_c3d(out)
    assert list(e.names) == list(c0.names)
    assert np.allclose(e.positions[230, a], c0.positions[230, b], atol=0.1)
    # close without loss: the session on disk holds the tuning and the edit
    win.close()
    win.deleteLater()
    qtbot.wait(50)
    s = Session(root, reg)
    assert s.config["params"]["envelope_onsets"]["noise"] == pytest.approx(tuned)
    assert np.allclose(s.load("labelled").positions[230, a], c0.positions[230, b])
    assert s.load("onsets") is not None

"""How fast the app's views follow the timeline, and what the live re-solve costs.

Prints:
* trajectories view: frames per second while playing a 50-marker 240 Hz capture
  (paths ±0.5 s, gaps, filled points) as the app draws it (in-place layers, no MSAA,
  one headlight, one render per frame in the paint event) against a baseline with
  PyVista's defaults (8× MSAA, the light kit, a render per change, each mesh re-added
  per frame with `add_mesh(name=…)`), same process, same frames;
* playback view: frames per second with the bone model and keys moving, same two ways;
* spectrogram: compute time against the audio's duration;
* live re-solve through the app's prepared-state cache against a full stage run
  (the fixture's envelope-onset stage; with the real onset_dp when it is installed);
* second pass: how much of the trajectories view the hands fill with the camera framed
  on them at the current time against the first pass's whole-take framing (on the k545
  sample session's labelled capture); the Problems list's rows for that session's
  findings, grouped against one row each; a finger edit (the fingering stage re-run
  with a pin) and a cost breakdown on the K.545 exposition; the audio feed's cost per
  buffer and the gap strip through the capture ↔ audio clock map;
* workspaces: the time from `pianocg open` (a new process, as a user starts it) to the
  window's first painted frame and to the session shown, cold and warm; frames per
  second of the whole window playing on the Motion workspace (every view following the
  timeline, the playback close-up large), and the share of the window each workspace's
  main view takes.

Runs under a virtual display when there is none (pyvirtualdisplay + Xvfb).
Run: .venv/bin/python benchmarks/app_views.py [--workspaces]  (only the last part)
     .venv/bin/python benchmarks/app_views.py --open SESSION [--workspace NAME]  (only the
     start's times of `pianocg open SESSION`, e.g. a copy of sample_sessions/k545 after
     `pianocg run`, opening in workspace NAME)
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))


class NaiveLayer:
    """The baseline: a layer re-added with `add_mesh(name=…)` every frame."""

    counter = 0

    def __init__(self, plotter, rgb: bool = False, **style) -> None:
        NaiveLayer.counter += 1
        self.name = f"naive{NaiveLayer.counter}"
        self.plotter, self.rgb = plotter, rgb
        if rgb:
            style.setdefault("scalars", "rgb")
            style["rgb"] = True
        self.style = style
        self.n_points = 0

    def set(self, mesh) -> None:
        if mesh is None or mesh.n_points == 0:
            self.plotter.remove_actor(self.name, render=False)
            self.n_points = 0
            return
        self.plotter.add_mesh(mesh.copy(), name=self.name, reset_camera=False, render=False, **self.style)
        self.n_points = mesh.n_points

    def set_visible(self, on: bool) -> None:
        pass


def big_capture(seconds: float = 20.0, rate: float = 240.0, markers: int = 50):
    from test_app_support import make_capture

    base = make_capture(seconds, rate)
    reps = int(np.ceil(markers / base.n_markers))
    names, pos, filled = [], [], []
    for r in range(reps):
        for j, n in enumerate(base.names):
            if len(names) == markers:
                break
            names.append(n if r == 0 else f"{n}_{r}")
            pos.append(base.positions[:, j] + np.array([0.0, 0.0, 40.0 * r]))
            filled.append(base.filled[:, j])
    from workbench.model import Capture

    p = np.stack(pos, axis=1)
    rng = np.random.default_rng(0)
    for k in range(40):  # dropout bursts
        j = rng.integers(markers)
        s = rng.integers(0, p.shape[0] - 200)
        p[s:s + rng.integers(10, 150), j] = np.nan
    return Capture(p, names, rate, filled=np.stack(filled, axis=1))


def fps(view, times, frames: int) -> tuple[float, float]:
    """Frames per second of view updates as the app makes them (set the time, let Qt
    paint), and how many VTK renders each frame cost (counted on the render window)."""
    from PyQt6.QtWidgets import QApplication

    renders = [0]
    tag = view.plotter.ren_win.AddObserver("EndEvent", lambda *_a: renders.__setitem__(0, renders[0] + 1))
    t0 = time.perf_counter()
    for t in times[:frames]:
        view.set_time(float(t))
        QApplication.processEvents()
    dt = time.perf_counter() - t0
    view.plotter.ren_win.RemoveObserver(tag)
    return frames / dt, renders[0] / frames


def main() -> int:
    only_workspaces = "--workspaces" in sys.argv[1:] or "--motion" in sys.argv[1:]  # just the workspaces' figures
    display = None
    if not os.environ.get("DISPLAY"):
        from pyvirtualdisplay import Display

        display = Display(visible=False, size=(1600, 1000))
        display.start()
    from PyQt6.QtWidgets import QApplication

    app = QApplication.instance() or QApplication([])
    from test_app_support import EnvelopeOnsets, make_motion, make_session

    from workbench.app import layers
    from workbench.app.compute import compute_spectrogram
    from workbench.app.live import PreparedCache, live_solve
    from workbench.app.views.playback import PlaybackView
    from workbench.app.views.trajectories import TrajectoriesView
    from workbench.session import Session
    from workbench.stages import Registry

    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs (other work slows the figures)")
    if "--open" in sys.argv[1:]:
        ws = sys.argv[sys.argv.index("--workspace") + 1] if "--workspace" in sys.argv else None
        open_pass(Path(sys.argv[sys.argv.index("--open") + 1]), workspace=ws)
        sys.stdout.flush()
        if display is not None:
            display.stop()
            os._exit(0)
        return 0
    if only_workspaces:
        workspaces_pass()
        print(f"load average {os.getloadavg()[0]:.1f} at the end")
        sys.stdout.flush()
        if display is not None:
            display.stop()
            os._exit(0)
        return 0
    cap = big_capture()
    n = 120
    times = 2.0 + np.arange(n) / 60.0  # playing at 60 Hz of display updates
    print(f"capture: {cap.n_markers} markers, {cap.n_frames} frames @ {cap.rate:g} Hz, "
          f"{len(cap.gaps())} gaps")
    results = {}
    import pyvistaqt

    real_qi = pyvistaqt.QtInteractor

    class DefaultsInteractor(real_qi):
        """PyVista's defaults: the app's lighting and MSAA choices undone."""

        def __init__(self, parent=None, multi_samples=None, **kw):
            super().__init__(parent, multi_samples=8, **kw)

        def remove_all_lights(self, *a, **k):
            pass

        def add_light(self, *a, **k):
            pass

    for label, layer_cls, qi in (("app", layers.Layer, real_qi),
                                 ("baseline (PyVista defaults)", NaiveLayer, DefaultsInteractor)):
        import workbench.app.views.trajectories as tmod
        import workbench.app.views.playback as pmod

        tmod.Layer = layer_cls
        pmod.Layer = layer_cls
        pyvistaqt.QtInteractor = qi
        baseline = qi is not real_qi
        tv = TrajectoriesView()
        if baseline:
            tv._redraw = tv.plotter.render
        tv.resize(800, 600)
        tv.show()
        tv.set_captures({"labelled": cap})
        fps(tv, times, 20)  # warm-up
        f_traj, r_traj = fps(tv, times, n)
        pv_ = PlaybackView()
        if baseline:
            pv_._redraw = pv_.plotter.render
        pv_.resize(800, 600)
        pv_.show()
        pv_.set_data(make_motion(seconds=10.0, rate=120.0))
        fps(pv_, times, 20)
        f_play, r_play = fps(pv_, times, n)
        results[label] = (f_traj, f_play)
        print(f"{label:28s} trajectories {f_traj:6.1f} fps ({r_traj:.1f} renders/frame)   "
              f"playback {f_play:6.1f} fps ({r_play:.1f} renders/frame)")
        tv.plotter.close()
        pv_.plotter.close()
        tv.deleteLater()
        pv_.deleteLater()
        app.processEvents()
    pyvistaqt.QtInteractor = real_qi
    a, b = results["app"], results["baseline (PyVista defaults)"]
    print(f"speed-up over the baseline: trajectories {a[0] / b[0]:.1f}×, playback {a[1] / b[1]:.1f}×")

    with tempfile.TemporaryDirectory() as tmp:
        root = make_session(Path(tmp) / "s", capture=False, outputs=False)
        from workbench.io import read_audio

        rec = read_audio(root / "audio.wav")
        compute_spectrogram(rec.samples[: rec.rate], rec.rate)  # warm-up (imports)
        y = np.tile(rec.samples, 9)  # about a minute
        t0 = time.perf_counter()
        spec = compute_spectrogram(y, rec.rate)
        dt = time.perf_counter() - t0
        print(f"spectrogram: {len(y) / rec.rate:.1f} s of audio in {dt:.2f} s "
              f"({len(y) / rec.rate / dt:.0f}× real time), {spec.db.shape[0]} bins × {spec.db.shape[1]} frames")

        stages = [EnvelopeOnsets]
        try:
            from workbench.stages import registry

            stages.append(registry().get("onset_dp"))
        except Exception as exc:  # the real stage may not be installed
            print(f"onset_dp not available: {exc}")
        for st in stages:
            reg = Registry(use_entry_points=False)
            reg.register(st)
            s = Session(root, reg)
            t0 = time.perf_counter()
            s.run_stage(st.name, force=True)
            full = time.perf_counter() - t0
            cache = PreparedCache()
            live_solve(s, st.name, cache)  # prepares once
            live_param = "noise" if "noise" in st.live_params() else sorted(st.live_params())[0]
            spec_ = next(p for p in st.param_specs() if p.name == live_param)
            lo = spec_.meta.min if spec_.meta.min is not None else 0.0
            hi = spec_.meta.max if spec_.meta.max is not None else 1.0
            ts = []
            for v in np.linspace(lo, lo + 0.3 * (hi - lo), 8):
                s.set_stage_params(st.name, {live_param: float(v)})
                t0 = time.perf_counter()
                live_solve(s, st.name, cache)
                ts.append(time.perf_counter() - t0)
            print(f"{st.name}: full run {full * 1000:.0f} ms; live re-solve of '{live_param}' "
                  f"median {np.median(ts) * 1000:.0f} ms (max {max(ts) * 1000:.0f} ms), "
                  f"{full / np.median(ts):.1f}× faster, prepared {cache.prepares}×")
    second_pass()
    workspaces_pass()
    sys.stdout.flush()
    if display is not None:
        display.stop()
        os._exit(0)
    return 0


def hands_share(view, cap, frame: int) -> float:
    """Width of the hands' markers at `frame` on screen, as a share of the view's width."""
    from workbench.app.compute import hand_marker_mask

    ren = view.plotter.renderer
    pts = cap.positions[frame][hand_marker_mask(cap.names)]
    pts = pts[np.isfinite(pts).all(axis=1)]
    xs = []
    for p in pts:
        ren.SetWorldPoint(*p, 1.0)
        ren.WorldToDisplay()
        xs.append(ren.GetDisplayPoint()[0])
    w = view.plotter.window_size[0]
    return (max(xs) - min(xs)) / w if xs else 0.0


def whole_take_framing(view, cap) -> None:
    """The first pass's framing: the 2–98 % box of every marker over the whole take."""
    from workbench.app.scene import set_camera

    sample = cap.positions[:: max(cap.n_frames // 50, 1)].reshape(-1, 3)
    sample = sample[np.isfinite(sample).all(axis=1)]
    lo, hi = np.percentile(sample, 2, axis=0), np.percentile(sample, 98, axis=0)
    span = (float(max(hi[0] - lo[0], 200.0)) + 60.0, float(max(hi[1] - lo[1], hi[2] - lo[2], 120.0)) + 60.0)
    set_camera(view.plotter, "player", 0.5 * (lo + hi), span)


def second_pass() -> None:
    from PyQt6.QtWidgets import QApplication

    from workbench.app.audio import AudioClock, audio_device_status, render_chunk
    from workbench.app.clocks import ClockMap
    from workbench.app.compute import gap_image
    from workbench.app.problems_panel import group_problems
    from workbench.app.views.trajectories import TrajectoriesView
    from workbench.io import read_c3d, read_score
    from workbench.stages import Problem

    app = QApplication.instance()
    sample = HERE.parent / "sample_sessions" / "k545"
    truth = sample / "truth" / "labelled.c3d"
    if truth.is_file():
        cap = read_c3d(truth)
        tv = TrajectoriesView()
        tv.resize(800, 500)
        tv.show()
        tv.set_captures({"labelled": cap})
        shares = {"whole take (pass 1)": [], "hands at the time (pass 2)": []}
        for t in (4.0, 8.0, 16.0, 24.0):
            tv.follow.setChecked(False)
            tv.set_time(t)
            f = tv.frame_at(t)
            whole_take_framing(tv, cap)
            app.processEvents()
            shares["whole take (pass 1)"].append(hands_share(tv, cap, f))
            tv.camera("player")
            app.processEvents()
            shares["hands at the time (pass 2)"].append(hands_share(tv, cap, f))
        for k, v in shares.items():
            print(f"framing, {k:28s}: both hands span {np.mean(v) * 100:4.0f}% of the view's width "
                  f"(at 4, 8, 16, 24 s: {', '.join(f'{x * 100:.0f}%' for x in v)})")
        tv.plotter.close()
        tv.deleteLater()
        app.processEvents()
    else:
        print("framing: the k545 sample session has no truth/labelled.c3d; skipped")
    import json

    rec = sample / "out" / "runs" / "labeller.json"
    if rec.is_file():
        probs = [Problem(**p) for p in json.loads(rec.read_text()).get("problems", [])]
        groups = group_problems(probs)
        print(f"problems list (k545 labeller run record): {len(probs)} findings in {len(groups)} rows "
              f"(one row each before: {len(probs)})")
    import music21

    from pianocg_plugins.fingering.stage import Fingering, FingeringParams
    from workbench.app.fingering_edit import Explainer, note_indices

    score = read_score(str(music21.corpus.getWork("mozart/k545/movement1_exposition.mxl")))
    idx = note_indices(score)
    key = sorted(idx)[len(idx) // 2]

    class P:
        def __call__(self, *_a, **_k):
            pass

        def sub(self, *_a):
            return self

    ts = []
    for f in (1, 2, 3, 1, 2):
        t0 = time.perf_counter()
        Fingering().run({"score": score}, FingeringParams(pins=f"{idx[key]}:{f}"), P())
        ts.append(time.perf_counter() - t0)
    ex = Explainer()
    t0 = time.perf_counter()
    ex.explain(Fingering, score, FingeringParams(), {}, [key])
    first = time.perf_counter() - t0
    tb = []
    for f in (1, 2, 3, 4):
        t0 = time.perf_counter()
        ex.explain(Fingering, score, FingeringParams(), {idx[key]: f}, [key])
        tb.append(time.perf_counter() - t0)
    print(f"finger edit on K.545 exposition ({len(score.notes)} notes): stage re-run with the pin "
          f"median {np.median(ts) * 1000:.0f} ms; breakdown first {first * 1000:.0f} ms "
          f"(prepares), then {np.median(tb) * 1000:.0f} ms per new pin")
    ok, what = audio_device_status()
    x = np.random.default_rng(0).standard_normal(44100 * 30).astype(np.float32)
    n_out = int(0.015 * 48000) * 8
    t0 = time.perf_counter()
    pos = 0.0
    for _ in range(200):
        _y, pos = render_chunk(x, 44100, pos, 1.0, n_out, 48000)
    feed = (time.perf_counter() - t0) / 200
    print(f"audio: output {'available: ' + what if ok else 'unavailable here (' + what + '), timer clock'}; "
          f"feeding {n_out} samples (44.1 → 48 kHz) takes {feed * 1e6:.0f} µs, "
          f"{feed / (n_out / 48000) * 100:.2f}% of the audio it makes")
    _ = AudioClock
    if truth.is_file():
        ks = [{"capture_time_s": c, "synced_time_s": 0.92 * c - 0.05} for c in np.linspace(0.5, 30, 150)]
        cmap = ClockMap.from_keystrokes(ks)
        for label, fn in (("direct", None), ("through the clock map", cmap.to_capture)):
            t0 = time.perf_counter()
            for _ in range(10):
                gap_image(cap, 1400, 34.0, fn)
            print(f"gap strip, {cap.n_markers} markers × 1400 columns, {label:22s}: "
                  f"{(time.perf_counter() - t0) / 10 * 1000:.1f} ms")


def startup_times(root: Path, runs: int = 3, workspace: str | None = None) -> list[tuple[float, ...]]:
    """(first frame, session shown, the process's CPU seconds to its exit, its CPU seconds
    to the first frame, main view shown with its data, its CPU seconds to then) from launching
    `pianocg open ROOT`, per run (the first cold for this session's files; the others warm).
    On a loaded machine the wall times stretch; the CPU time says what the run itself cost."""
    import subprocess

    import resource

    exe = Path(sys.executable).parent / "pianocg"
    out = []
    with tempfile.TemporaryDirectory() as cfg:
        if workspace is not None:  # the app opens in the workspace it remembers
            (Path(cfg) / "PianoCG").mkdir()
            (Path(cfg) / "PianoCG" / "Workbench.conf").write_text(f"[workspaces]\ncurrent={workspace}\n")
        env = dict(os.environ, PIANOCG_REPORT_FIRST_PAINT="exit", QT_QPA_PLATFORM="xcb",
                   XDG_CONFIG_HOME=cfg)  # the settings of these runs stay out of the user's
        for _ in range(runs):
            ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            p = subprocess.Popen([str(exe), "open", str(root)], env=env, stdout=subprocess.PIPE,
                                 stderr=subprocess.DEVNULL, text=True)
            seen = {}
            for line in p.stdout:
                key = line.split()[0] if line.strip() else ""
                if key in ("first-frame", "view-shown", "session-shown"):
                    seen[key] = time.perf_counter() - t0
                    cpu_at = [w for w in line.split() if w.startswith("cpu=")]
                    if cpu_at:
                        seen[key + " cpu"] = float(cpu_at[0][4:])
                if key == "session-shown":
                    break
            p.wait(60)
            ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
            out.append((seen.get("first-frame", float("nan")), seen.get("session-shown", float("nan")), cpu,
                        seen.get("first-frame cpu", float("nan")), seen.get("view-shown", float("nan")),
                        seen.get("view-shown cpu", float("nan"))))
    return out


def startup_line(runs: list[tuple[float, ...]]) -> str:
    """The start's figures of `startup_times`: the first run cold, the median of the others."""
    cold, warm = runs[0], runs[1:]
    wf, ws_, wc, wfc, wv, wvc = (float(np.median([r[i] for r in warm])) for i in range(6))
    return (f"pianocg open → first painted frame: cold {cold[0]:.2f} s, warm {wf:.2f} s "
            f"(median of {len(warm)}); main view shown with its data: cold {cold[4]:.2f} s, warm {wv:.2f} s "
            f"(CPU {wvc:.2f} s); session shown: cold {cold[1]:.2f} s, warm {ws_:.2f} s; "
            f"CPU to the first frame {wfc:.2f} s (warm), to the session shown and exit {wc:.2f} s; load average "
            f"{os.getloadavg()[0]:.1f}")


def open_pass(root: Path, runs: int = 4, workspace: str | None = None) -> None:
    """The start's times of `pianocg open ROOT` for a real session (its first launch cold),
    in `workspace` (default: Motion, what a first start opens)."""
    print(f"{root.name}, {workspace or 'motion'} workspace: "
          + startup_line(startup_times(root, runs, workspace)))


def workspaces_pass() -> None:
    from PyQt6.QtWidgets import QApplication
    from test_app_support import make_motion, make_session

    from workbench.app.main import MainWindow
    from workbench.app.workspaces import WORKSPACES
    from workbench.io.bvh import write_bvh

    app = QApplication.instance()
    with tempfile.TemporaryDirectory() as tmp:
        root = make_session(Path(tmp) / "s", labelled=True)
        write_bvh(root / "out" / "animation.bvh", make_motion(seconds=20.0, rate=120.0))
        if "--motion" in sys.argv[1:]:  # only the playback figures (no launches of `pianocg open`)
            runs = [(float("nan"),) * 6] * 2
        else:
            runs = startup_times(root)
        print(startup_line(runs))
        win = MainWindow(root, dialogs=False, workspace="motion")
        win.resize(1600, 1000)
        win.show()
        win.settle(120)
        win.set_workspace("motion")
        for _ in range(5):
            app.processEvents()
        shares = {}
        for w in WORKSPACES:
            win.set_workspace(w.name)
            for _ in range(3):
                app.processEvents()
            shares[w.name] = win.main_view_share()
        win.set_workspace("motion")
        win.resize(1600, 1000)  # the overview's minimum width may have grown the window
        for _ in range(3):
            app.processEvents()
        pb = win.playback
        renders = [0]
        tag = pb.plotter.ren_win.AddObserver("EndEvent", lambda *_a: renders.__setitem__(0, renders[0] + 1))
        times = 2.0 + np.arange(240) / 60.0
        for t in times[:20]:
            win.timeline.set_time(float(t))
            app.processEvents()
        renders[0] = 0
        r0 = pb.raster_renders
        prof = None
        if os.environ.get("APP_VIEWS_PROFILE"):  # where a frame goes (cProfile, top 25 by own time)
            import cProfile

            prof = cProfile.Profile()
            prof.enable()
        t0, c0 = time.perf_counter(), time.process_time()
        for t in times[20:]:
            win.timeline.set_time(float(t))
            app.processEvents()
        dt, cpu = time.perf_counter() - t0, time.process_time() - c0
        if prof is not None:
            import pstats

            prof.disable()
            pstats.Stats(prof).sort_stats(os.environ.get("APP_VIEWS_PROFILE_SORT", "tottime")).print_stats(25)
        pb.plotter.ren_win.RemoveObserver(tag)
        n = len(times) - 20
        iw = pb.stack
        rs = (f"{(pb.raster_renders - r0) / n:.1f} raster renders/frame at "
              f"{pb._fast_size()[0]}×{pb._fast_size()[1]} px, " if pb.fast else "")
        print(f"Motion workspace playing ({win.width()}×{win.height()} window, close-up {iw.width()}×"
              f"{iw.height()} px): {n / dt:.1f} fps, {rs}{renders[0] / n:.1f} full-size renders/frame; "
              f"CPU {cpu / n * 1000:.0f} ms per frame (all threads; {n / cpu:.0f} fps if it had "
              f"the CPU to itself), load average {os.getloadavg()[0]:.1f}")
        print("main view's share of the window: " + ", ".join(
            f"{w.name} ({w.main}) {shares[w.name] * 100:.0f}%" for w in WORKSPACES))
        win.close()
        win.deleteLater()
        app.processEvents()


if __name__ == "__main__":
    sys.exit(main())

"""Audio playback that is the timeline's clock while playing (QtMultimedia).

`AudioClock` plays the session's recording through a `QAudioSink` in push mode: a timer
keeps the device buffer full with the samples from the play position on, resampled on
the fly for the playback speed. At 1× it is `render_chunk` (linear interpolation); slowed
down (¼×, ½× for a close look) the audio keeps its pitch by default (`render_stretch`, a
WSOLA grain overlap-add), or is muted, or plays as a tape would (`slow_mode`). The
time it reports is the play position plus what the device has processed (`processedUSecs`), so the views follow what is heard, not a wall clock
that drifts from it. Past the recording's end it plays silence so the clock keeps going
to the end of the timeline (a capture may be longer than the audio).

Where there is no output device (a render node, CI under Xvfb without a sound card, no
PulseAudio server) or QtMultimedia cannot load, `start` returns False with a reason, and
the timeline falls back to its timer clock; the window says so in the status bar.
"""

from __future__ import annotations

import time

import numpy as np
from PyQt6.QtCore import QObject, QTimer

from ..model import Recording


def render_chunk(samples: np.ndarray, rate_in: float, pos: float, speed: float, n_out: int,
                 rate_out: float) -> tuple[np.ndarray, float]:
    """`n_out` output samples (float32) from input sample position `pos` on, at
    `speed` × real time, resampled from `rate_in` to `rate_out` by linear interpolation;
    silence past the end. Returns the samples and the input position after them."""
    step = float(speed) * float(rate_in) / float(rate_out)
    x = pos + step * np.arange(n_out)
    n = len(samples)
    out = np.zeros(n_out, dtype=np.float32)
    ok = (x >= 0) & (x <= n - 1)
    if ok.any() and n:
        i0 = np.floor(x[ok]).astype(np.int64)
        i1 = np.minimum(i0 + 1, n - 1)
        fr = (x[ok] - i0).astype(np.float32)
        out[ok] = samples[i0] * (1 - fr) + samples[i1] * fr
    return out, float(pos + step * n_out)


GRAIN_OUT = 1024  # output samples between grains of the pitch-keeping stretch (~21 ms at 48 kHz)
SEEK_S = 0.008  # how far a grain may move from its nominal place to match the one before


def grain_starts(samples: np.ndarray, rate_in: float, src0: float, speed: float, upto: int,
                 rate_out: float, hop: int = GRAIN_OUT, cache: list | None = None) -> list[float]:
    """Input positions of grains 0 … `upto` of the pitch-keeping stretch (WSOLA).

    Grain g nominally starts at src0 + g·hop·speed·(rate_in/rate_out); it moves by up to
    `SEEK_S` to where the input looks most like the natural continuation of grain g−1
    (the cross-correlation peak), so overlapping grains add in phase instead of beating.
    Deterministic: each start depends only on the recording, src0 and speed, so a chunk
    computed later gives the samples an earlier chunk would have. `cache` (a list) keeps
    the starts found so far between calls."""
    r = float(rate_in) / float(rate_out)
    a = cache if cache is not None else []
    if not a:
        a.append(float(src0))
    n = len(samples)
    seg = max(int(hop * r), 16)
    tol = max(int(SEEK_S * rate_in), 1)
    while len(a) <= upto:
        g = len(a)
        nominal = src0 + g * hop * speed * r
        nat = int(round(a[g - 1] + hop * r))
        lo = int(round(nominal)) - tol
        if nat < 0 or nat + seg > n or lo < 0 or lo + 2 * tol + seg > n:
            a.append(float(nominal))
            continue
        tmpl = samples[nat:nat + seg]
        region = samples[lo:lo + 2 * tol + seg]
        if not np.any(tmpl):
            a.append(float(nominal))
            continue
        c = np.correlate(region, tmpl, mode="valid")
        a.append(float(lo + int(np.argmax(c))))
    return a


def render_stretch(samples: np.ndarray, rate_in: float, src0: float, speed: float, k0: int,
                   n_out: int, rate_out: float, hop: int = GRAIN_OUT,
                   cache: list | None = None) -> np.ndarray:
    """Output samples k0 … k0+n_out−1 of the recording from input sample `src0` on,
    slowed (or sped) to `speed` with its pitch kept: overlap-add of Hann grains two hops
    long (two overlapping sum to 1), grain g read at the original rate from its start
    (`grain_starts`: WSOLA, aligned on the waveform). Each output sample depends only on
    its index, so consecutive chunks join without a seam and a seek simply restarts at
    k0 = 0 (with a fresh `cache`)."""
    k = k0 + np.arange(n_out, dtype=np.int64)
    r = float(rate_in) / float(rate_out)
    n = len(samples)
    out = np.zeros(n_out, dtype=np.float32)
    if n_out <= 0:
        return out
    starts = np.asarray(grain_starts(samples, rate_in, src0, speed, int(k[-1] // hop), rate_out,
                                     hop, cache))
    g1 = k // hop
    for g in (g1, g1 - 1):
        off = k - g * hop  # 0 … 2·hop−1 within the grain
        w = 0.5 - 0.5 * np.cos(np.pi * off / hop)  # periodic Hann: two overlapping sum to 1
        w[g < 0] = 0.0
        x = starts[np.maximum(g, 0)] + off * r
        ok = (x >= 0) & (x <= n - 1) & (w > 0)
        if ok.any() and n:
            i0 = np.floor(x[ok]).astype(np.int64)
            i1 = np.minimum(i0 + 1, n - 1)
            fr = (x[ok] - i0).astype(np.float32)
            out[ok] += (w[ok] * (samples[i0] * (1 - fr) + samples[i1] * fr)).astype(np.float32)
    return out


# what slowed-down (or sped-up) audio does: keep its pitch, go silent, or play as a tape
SLOW_MODES = ("keep pitch", "mute", "tape")


def audio_device_status() -> tuple[bool, str]:
    """(usable, description): the default audio output, or why there is none."""
    try:
        from PyQt6.QtCore import QLoggingCategory

        # its back-end probing (PipeWire, VA-API) is noise on a machine without them
        QLoggingCategory.setFilterRules("qt.multimedia.*=false\nqt.multimedia*.debug=false")
        from PyQt6.QtMultimedia import QMediaDevices
    except ImportError as exc:  # e.g. a system library of its FFmpeg backend is missing
        return False, f"QtMultimedia cannot load ({exc})"
    dev = QMediaDevices.defaultAudioOutput()
    if dev.isNull():
        return False, "no audio output device"
    return True, dev.description() or "default audio output"


class AudioClock(QObject):
    """Plays a `Recording` and tells the playing time (see the module docstring)."""

    name = "audio"
    FEED_MS = 15
    BUFFER_S = 0.25  # a busy GUI thread (a slow software-GL frame) must not starve the device

    def __init__(self, parent=None) -> None:
        super().__init__(parent)
        self.recording: Recording | None = None
        self._samples: np.ndarray | None = None
        self.sink = None
        self._io = None
        self._fmt = None
        self._rate_out = 0
        self._channels = 1
        self._t0 = 0.0
        self._speed = 1.0
        self._pos = 0.0  # input sample position of the next sample written
        self._last_proc = -1
        self._last_wall = 0.0
        self.reason = ""
        self.device = ""
        self.slow_mode = SLOW_MODES[0]  # at a speed other than 1×
        self._k = 0  # output samples written since the start (the stretch's index)
        self._grains: list = []  # the stretch's grain starts since the start
        self._timer = QTimer(self)
        self._timer.setInterval(self.FEED_MS)
        self._timer.timeout.connect(self._feed)

    # ------------------------------------------------------------------ set-up
    def set_recording(self, rec: Recording | None) -> None:
        self.stop()
        self.recording = rec
        self._samples = None if rec is None else np.asarray(rec.samples, dtype=np.float32)

    @property
    def playing(self) -> bool:
        return self.sink is not None

    def _open(self) -> bool:
        ok, what = audio_device_status()
        if not ok:
            self.reason = what
            return False
        from PyQt6.QtMultimedia import QAudioFormat, QAudioSink, QMediaDevices

        dev = QMediaDevices.defaultAudioOutput()
        fmt = QAudioFormat()
        fmt.setSampleFormat(QAudioFormat.SampleFormat.Int16)
        fmt.setChannelCount(1)
        fmt.setSampleRate(int(self.recording.rate))
        if not dev.isFormatSupported(fmt):
            pref = dev.preferredFormat()
            fmt.setSampleRate(pref.sampleRate() or 48000)
            fmt.setChannelCount(max(pref.channelCount(), 1))
            if not dev.isFormatSupported(fmt):
                self.reason = f"{what}: no 16-bit format the device takes"
                return False
        self._fmt = fmt
        self._rate_out = fmt.sampleRate()
        self._channels = fmt.channelCount()
        self.sink = QAudioSink(dev, fmt, self)
        self.sink.setBufferSize(int(self.BUFFER_S * self._rate_out) * 2 * self._channels)
        self.device = what
        return True

    # ---------------------------------------------------------------- playing
    def start(self, t0: float, speed: float = 1.0) -> bool:
        """Play from `t0` seconds at `speed`; False (with `reason`) when it cannot."""
        self.stop()
        if self.recording is None or self._samples is None:
            self.reason = "the session has no audio"
            return False
        try:
            if not self._open():
                return False
            self._t0, self._speed = float(t0), float(speed)
            self._pos = self._t0 * self.recording.rate
            self._k = 0
            self._grains = []
            self._io = self.sink.start()
            if self._io is None:
                self.reason = f"{self.device}: the device did not start"
                self.stop()
                return False
        except Exception as exc:  # a backend failing must never stop the timeline
            self.reason = f"audio output failed ({type(exc).__name__}: {exc})"
            self.stop()
            return False
        self._last_proc, self._last_wall = -1, time.perf_counter()
        self._feed()
        self._timer.start()
        self.reason = ""
        return True

    def stop(self) -> None:
        self._timer.stop()
        if self.sink is not None:
            try:
                self.sink.stop()
            except Exception:
                pass
            self.sink.deleteLater()
        self.sink, self._io = None, None

    def _feed(self) -> None:
        if self.sink is None or self._io is None:
            return
        frame_bytes = 2 * self._channels
        free = self.sink.bytesFree() // frame_bytes
        if free <= 0:
            return
        mode = "tape" if abs(self._speed - 1.0) < 1e-9 else self.slow_mode
        if mode == "tape":
            y, self._pos = render_chunk(self._samples, self.recording.rate, self._pos, self._speed,
                                        int(free), self._rate_out)
        elif mode == "mute":
            y = np.zeros(int(free), dtype=np.float32)
        else:
            y = render_stretch(self._samples, self.recording.rate, self._t0 * self.recording.rate,
                               self._speed, self._k, int(free), self._rate_out, cache=self._grains)
        self._k += int(free)
        pcm = (np.clip(y, -1.0, 1.0) * 32767).astype("<i2")
        if self._channels > 1:
            pcm = np.repeat(pcm, self._channels)
        self._io.write(pcm.tobytes())

    def position(self) -> float | None:
        """Seconds into the recording that the device has played (None when stopped).
        Between the device's updates the time runs on with the wall clock (≤ 0.1 s)."""
        if self.sink is None:
            return None
        proc = int(self.sink.processedUSecs())
        now = time.perf_counter()
        if proc != self._last_proc:
            self._last_proc, self._last_wall = proc, now
        extra = min(now - self._last_wall, 0.1) if proc > 0 else 0.0
        return self._t0 + self._speed * (proc / 1e6 + extra)

"""Spectral features of the onset DP (SPEC §2): the spectrogram, the tuning, per-pitch
harmonic band rises and the energy outside an event's bands.

Why this shape: the DP needs, for every event i and frame t, the rise w_i(t) of the
event's band energy S_i and the energy N_i(t) outside its bands. Events share pitch
sets (repeated notes and chords), so both are computed once per *distinct pitch set*
and events point at their set. The rise is computed at a fine hop (for sub-frame
refinement) per pitch; the DP works on coarse frames (several fine frames pooled), which
keeps one solve for 1,000 events over minutes of audio within tens of milliseconds.

Band energy: for a pitch p with (tuned) fundamental f0 and harmonics k = 1..K, the STFT
bins within ±tol cents of k·f0 (at least the nearest bin), weighted 1/k (SPEC: S_i adds
each harmonic's intensity divided by k). Intensities are log-compressed magnitudes
Y = log(1 + γ·|X|/ref) with ref the recording's peak magnitude, so features do not depend
on the recording level and a soft note after a loud one still shows a rise.
w_i(t) = max(dS_i/dt, 0) is taken bin by bin (half-wave rectified flux summed over the
event's bands), so one band's decay does not cancel another band's rise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import scipy.sparse as sp

ANALYSIS_RATE = 22050
MIDI_LO, MIDI_HI = 21, 108


def to_analysis_rate(samples: np.ndarray, rate: int, target: int = ANALYSIS_RATE) -> np.ndarray:
    """Mono float32 at `target` Hz (polyphase resampling; any input rate)."""
    x = np.asarray(samples, dtype=np.float32)
    if x.ndim == 2:  # (frames, channels) or (channels, frames): mix down
        x = x.mean(axis=1 if x.shape[0] > x.shape[1] else 0).astype(np.float32)
    if int(rate) == target:
        return x
    from math import gcd

    import scipy.signal

    g = gcd(int(rate), target)
    return scipy.signal.resample_poly(x, target // g, int(rate) // g).astype(np.float32)


def estimate_tuning(y: np.ndarray, sr: int, n_fft: int) -> float:
    """Deviation of the instrument from A440 in semitones (librosa's estimate, in
    [-0.5, 0.5)); 0 when the audio has too little pitched content to say."""
    import librosa

    try:
        t = float(librosa.estimate_tuning(y=y, sr=sr, n_fft=n_fft, bins_per_octave=12))
    except Exception:
        return 0.0
    return t if np.isfinite(t) else 0.0


def midi_hz(p: float, tuning: float = 0.0) -> float:
    return 440.0 * 2.0 ** ((p + tuning - 69.0) / 12.0)


def pitch_band_matrix(freqs: np.ndarray, pitches: np.ndarray, tuning: float, tol_cents: float,
                      harmonics: int, weighted: bool = True) -> sp.csr_matrix:
    """Sparse (len(pitches) × bins): weight of each STFT bin in each pitch's bands.

    Harmonic k of pitch p covers the bins within ±tol cents of k·f0 (the nearest bin at
    least), weight 1/k if `weighted` else 1; a bin shared by two harmonics keeps the
    larger weight. Harmonics above the highest bin are dropped."""
    rows, cols, vals = [], [], []
    df = freqs[1] - freqs[0]
    fmax = freqs[-1]
    r = 2.0 ** (tol_cents / 1200.0)
    for row, p in enumerate(pitches):
        f0 = midi_hz(float(p), tuning)
        best: dict[int, float] = {}
        for k in range(1, harmonics + 1):
            fk = k * f0
            if fk >= fmax:
                break
            lo = int(np.ceil(fk / r / df))
            hi = int(np.floor(fk * r / df))
            near = int(round(fk / df))
            idx = range(max(lo, 1), hi + 1) if hi >= lo else [near]
            w = 1.0 / k if weighted else 1.0
            for b in idx:
                if 0 < b < len(freqs) and best.get(b, 0.0) < w:
                    best[b] = w
        for b, w in best.items():
            rows.append(row)
            cols.append(b)
            vals.append(w)
    return sp.csr_matrix((np.array(vals, dtype=np.float32), (rows, cols)),
                         shape=(len(pitches), len(freqs)))


@numba.njit(cache=True)
def _outside(total: np.ndarray, e: np.ndarray, set_bins: np.ndarray, set_ptr: np.ndarray) -> np.ndarray:
    """Energy outside each set's bins: total(t) − Σ_{b in set} e[b, t]."""
    ns = len(set_ptr) - 1
    tc = e.shape[1]
    out = np.empty((ns, tc), dtype=np.float32)
    for s in range(ns):
        for t in range(tc):
            out[s, t] = total[t]
        for j in range(set_ptr[s], set_ptr[s + 1]):
            b = set_bins[j]
            for t in range(tc):
                out[s, t] -= e[b, t]
        for t in range(tc):
            if out[s, t] < 0.0:
                out[s, t] = 0.0
    return out


@dataclass
class Features:
    """What `prepare` computes once per recording, score and non-live parameters.

    * `g_fine` (pitches × fine frames): harmonic-weighted band rise of every piano pitch;
    * `w` (sets × coarse frames): event rise w_s(t), max-pooled over each coarse frame and
      normalised per set by a robust peak, so soft and loud events weigh alike;
    * `n` (sets × coarse frames): energy outside the set's bands, normalised by its
      mean over time (so the noise coefficient is a unitless ratio);
    * `inside` (sets × coarse frames): the share of all rising energy that lies in the
      set's bands (a real onset of the set explains most of the rise; its `coverage`,
      the share of bins the bands cover, is what chance would give);
    * `event_set[i]`: the set of event i; `sets[s]`: its pitches.
    """

    sr: int
    hop_fine: int  # samples
    pool: int  # fine frames per coarse frame
    tuning: float
    g_fine: np.ndarray
    w: np.ndarray
    n: np.ndarray
    w_scale: np.ndarray  # per set: the normalisation of w
    event_set: np.ndarray
    sets: list[tuple[int, ...]]
    duration_s: float
    inside: np.ndarray | None = None  # sets × coarse frames: share of the flux in the bands
    coverage: np.ndarray | None = None  # per set: share of the bins its bands cover
    g: np.ndarray | None = None  # pitches × coarse frames: band rise of every piano pitch in
    # the long window (semitone-resolved down to the bass: the roll detection's evidence)

    @property
    def hop_s(self) -> float:
        """Coarse (DP) frame length in seconds."""
        return self.hop_fine * self.pool / self.sr

    @property
    def fine_hop_s(self) -> float:
        return self.hop_fine / self.sr

    @property
    def frames(self) -> int:
        return self.w.shape[1]


def _log_spec(y: np.ndarray, n_fft: int, hop: int, compression: float, ref: float | None = None):
    import librosa

    X = np.abs(librosa.stft(y, n_fft=n_fft, hop_length=hop, center=True)).astype(np.float32)
    if ref is None:
        ref = float(X.max())
    if not ref > 0:
        ref = 1.0
    return np.log1p(X * np.float32(compression / ref)), ref


def _flux(Y: np.ndarray, lag: int = 1) -> np.ndarray:
    R = np.zeros_like(Y)
    R[:, lag:] = np.maximum(Y[:, lag:] - Y[:, :-lag], 0.0)
    return R


def compute_features(y: np.ndarray, sr: int, event_pitches: list[tuple[int, ...]], *,
                     n_fft: int = 4096, hop_fine: int = 128, pool: int = 3,
                     fine_fft: int = 1024, tol_cents: float = 40.0, harmonics: int = 8,
                     compression: float = 100.0, rise_frames: int = 1, tuning: float | None = None,
                     noise_feature: str = "energy", progress=None) -> Features:
    """All features for one recording (mono `y` at `sr`) and the events' pitch sets.

    Two spectrograms: a long window (`n_fft`, at the DP hop = `pool`·`hop_fine`) that
    resolves semitones for w and N, and a short one (`fine_fft` at `hop_fine`) whose
    band rises time the refinement."""
    import librosa

    def tick(f, m):
        if progress is not None:
            progress(f, m)

    tick(0.0, "tuning")
    if tuning is None:
        tuning = estimate_tuning(y, sr, n_fft)
    pitches = np.arange(MIDI_LO, MIDI_HI + 1)
    tick(0.1, "spectrogram")
    hop = hop_fine * pool
    Y, _ = _log_spec(y, n_fft, hop, compression)
    R = _flux(Y, max(1, int(rise_frames)))
    freqs = librosa.fft_frequencies(sr=sr, n_fft=n_fft)
    B = pitch_band_matrix(freqs, pitches, tuning, tol_cents, harmonics, weighted=True)
    g = (B @ R).astype(np.float32)  # pitches × DP frames
    tc = g.shape[1]

    tick(0.35, "fine spectrogram")
    Yf, _ = _log_spec(y, fine_fft, hop_fine, compression)
    Rf = _flux(Yf)
    del Yf
    ff = librosa.fft_frequencies(sr=sr, n_fft=fine_fft)
    Bf = pitch_band_matrix(ff, pitches, tuning, max(tol_cents, 50.0), harmonics, weighted=True)
    g_fine = np.ascontiguousarray((Bf @ Rf).astype(np.float32))
    del Rf

    # distinct pitch sets
    set_index: dict[tuple[int, ...], int] = {}
    event_set = np.empty(len(event_pitches), dtype=np.int64)
    for i, ps in enumerate(event_pitches):
        key = tuple(sorted(int(p) for p in ps if MIDI_LO <= p <= MIDI_HI)) or tuple(sorted(ps))
        event_set[i] = set_index.setdefault(key, len(set_index))
    sets = list(set_index)
    ns = len(sets)

    M = np.zeros((ns, len(pitches)), dtype=np.float32)
    for s, ps in enumerate(sets):
        for p in ps:
            if MIDI_LO <= p <= MIDI_HI:
                M[s, p - MIDI_LO] = 1.0
    # a sparse product sums each set's pitches in a fixed order: a dense `M @ g` goes through
    # BLAS, whose kernel (CPU) and thread count change the last bits of w, and so the output
    w = np.asarray(sp.csr_matrix(M) @ g, dtype=np.float32)
    scale = np.percentile(w, 99.5, axis=1).astype(np.float32)
    floor = max(float(np.median(scale)) * 0.05, 1e-9)
    scale = np.maximum(scale, floor)
    w = np.ascontiguousarray(w / scale[:, None], dtype=np.float32)

    tick(0.75, "outside-band energy")
    E = np.ascontiguousarray(R if noise_feature == "flux" else Y)
    Bu = pitch_band_matrix(freqs, pitches, tuning, tol_cents, harmonics, weighted=False).tocsr()
    set_bins_l, set_ptr = [], [0]
    for ps in sets:
        bins: set[int] = set()
        for p in ps:
            if MIDI_LO <= p <= MIDI_HI:
                row = p - MIDI_LO
                bins.update(Bu.indices[Bu.indptr[row]:Bu.indptr[row + 1]].tolist())
        set_bins_l.extend(sorted(bins))
        set_ptr.append(len(set_bins_l))
    # share of the rising energy (flux) inside each set's bands, for the confidence
    tot_r = R.sum(axis=0).astype(np.float32)
    out_r = _outside(tot_r, np.ascontiguousarray(R), np.array(set_bins_l, dtype=np.int64),
                     np.array(set_ptr, dtype=np.int64))
    inside = (1.0 - out_r / np.maximum(tot_r, 1e-9)[None, :]).astype(np.float16)
    del out_r
    coverage = np.diff(np.array(set_ptr)) / float(R.shape[0])
    total = E.sum(axis=0).astype(np.float32)
    n = _outside(total, E, np.array(set_bins_l, dtype=np.int64), np.array(set_ptr, dtype=np.int64))
    mean_n = n.mean(axis=1)
    mean_n = np.where(mean_n > 1e-12, mean_n, 1.0).astype(np.float32)
    n = np.ascontiguousarray(n / mean_n[:, None])
    tick(1.0, "features ready")
    return Features(sr=sr, hop_fine=hop_fine, pool=pool, tuning=float(tuning), g_fine=g_fine,
                    w=w, n=n, w_scale=scale, event_set=event_set, sets=sets,
                    duration_s=len(y) / sr, inside=inside, coverage=coverage,
                    g=np.ascontiguousarray(g))

"""The `onset_dp` stage: every score event's onset in a studio recording (SPEC §2).

`prepare` (expensive, cached by the host) resamples the audio, estimates the tuning,
computes the spectrogram, the per-pitch band rises and the outside-band energy of every
distinct pitch set. `solve` (cheap) forms W_i(t) = w_i(t) − noise·N_i(t), runs the DP,
refines each onset below the frame hop and scores its confidence; the app's noise
slider calls only `solve`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Annotated, Any

import numpy as np

from workbench.errors import InputError
from workbench.model import Onsets, Recording, Score
from workbench.stages import Param, Problem, Progress, Stage, StageResult

from .dp import TimePrior, solve_dp
from .features import ANALYSIS_RATE, MIDI_HI, MIDI_LO, Features, compute_features, to_analysis_rate
from .refine import margins, refine_frames, roll_onsets
from .slips import slip_check
from .tempo import expected_times, tempo_check

FINE_HOP = 128  # samples at the analysis rate: 5.8 ms
TEMPO_FIT_SHARE, TEMPO_FIT_MIN_S, TEMPO_FIT_ZERO = 0.35, 0.04, 3.0  # confidence: fit to the tempo
# confidence: the rise's strength, relative to the recording's typical event. Below
# STRENGTH_LOW of it the event's rise is hardly there (credit falls to 0); up to STRENGTH_FULL
# times it a weaker rise keeps only STRENGTH_FLOOR..1 of the credit: on real pianos the events
# more than 50 ms off despite a clear margin are mostly soft notes under louder ones
STRENGTH_LOW, STRENGTH_FLOOR, STRENGTH_FULL = 0.25, 0.75, 1.5
SEL_REACH = 3  # selectivity: the most in-band share of the rise within this many frames
PRIOR_CAP = 4.0  # the tempo prior's penalty stops growing two widths from the expectation
ROLL_LEAD_MS = 12.0  # a roll's earlier note must lead the chord's onset by more than this
BAND_S = 20.0  # the main DP looks for each event within this of the score's time map (the real
# takes stray at most 11 s from it)


@dataclass
class OnsetParams:
    noise: Annotated[float, Param(
        "noise coefficient: weight of the energy outside an event's bands (SPEC §2 N_i)",
        min=0.0, max=10.0, step=0.01, live=True, log=True, main=True)] = 0.1
    skip: Annotated[bool, Param(
        "let the DP leave out (skip) events it cannot find: a note the pianist omitted or "
        "played wrong must not drag its neighbours", live=True, main=True)] = True
    skip_below: Annotated[float, Param(
        "an event is skipped where the weight W it can take between its neighbours stays "
        "below this (W is ~1 at a clear onset, ~0 where nothing of the event rises); "
        "a skipped event scores this instead of W (below 0: a skip costs, so a repeated "
        "chord cannot drop two strikes to sit on a louder one)", min=-1.0, max=1.0, step=0.01,
        live=True)] = -0.15
    min_gap_ms: Annotated[float, Param(
        "minimum time between consecutive onsets", unit="ms", min=0.0, max=500.0,
        live=True)] = 20.0
    score_gap_share: Annotated[float, Param(
        "events the score puts far apart must be at least this share of their score "
        "distance apart (the score stretched to the audio's length); 0 = min gap only",
        min=0.0, max=0.9, step=0.05, live=True)] = 0.5
    tempo_check: Annotated[bool, Param(
        "after the DP, events placed far from the time their neighbours' local tempo "
        "expects are solved again with a band prior (a wrong note with the next event's "
        "pitch must not pull that event onto itself)", live=True)] = True
    slip_check: Annotated[bool, Param(
        "after the tempo check, a run of events displaced together (a gap too long or short "
        "by most of a beat, given back a few events later, around an event with no rise of "
        "its own) is solved again towards the times its two ends give it", live=True)] = True
    tempo_prior: Annotated[float, Param(
        "tempo continuity: after a first DP, every event is solved again with its distance "
        "from the time its neighbours' local tempo expects subtracted from W (weight of a "
        "miss by one width); 0 = off", min=0.0, max=5.0, step=0.05, live=True)] = 0.0
    tempo_prior_share: Annotated[float, Param(
        "tempo continuity: the width, as a share of the event's shorter local gap",
        min=0.05, max=2.0, step=0.05, live=True)] = 0.25
    tempo_prior_min_ms: Annotated[float, Param(
        "tempo continuity: the least width", unit="ms", min=5.0, max=500.0, live=True)] = 30.0
    low_confidence: Annotated[float, Param(
        "events with a confidence below this are listed as problems", min=0.0, max=1.0,
        step=0.05, live=True, main=True)] = 0.3
    refine_share: Annotated[float, Param(
        "refinement: earliest fine peak reaching this share of the window's highest",
        min=0.05, max=1.0, step=0.05, live=True)] = 0.5
    latency_ms: Annotated[float, Param(
        "constant subtracted from every refined onset (analysis-window lead/lag)",
        unit="ms", min=-100.0, max=100.0, live=True, main=True)] = 0.0
    hop_ms: Annotated[float, Param(
        "DP frame length (a multiple of the 5.8 ms fine hop)", unit="ms", min=5.0,
        max=60.0)] = 17.4
    window: Annotated[int, Param("STFT window of the DP features", unit="samples at 22.05 kHz",
                                 choices=(1024, 2048, 4096, 8192))] = 2048
    refine_window: Annotated[int, Param("STFT window of the refinement (short: sharp in time)",
                                        unit="samples at 22.05 kHz",
                                        choices=(256, 512, 1024, 2048, 4096))] = 1024
    refine_before_ms: Annotated[float, Param("refinement looks this far before the DP frame",
                                             unit="ms", min=0.0, max=200.0, live=True)] = 30.0
    refine_after_ms: Annotated[float, Param("refinement looks this far after the DP frame",
                                            unit="ms", min=0.0, max=300.0, live=True)] = 80.0
    roll_ms: Annotated[float, Param(
        "rolled chords: each pitch of a chord is timed on its own this far back (never past "
        "the middle to the previous onset); a clearly earlier, confirmed pitch onset starts "
        "the event (its earliest note); 0 = off", unit="ms", min=0.0, max=300.0,
        live=True)] = 100.0
    roll_ratio: Annotated[float, Param(
        "roll detection: an earlier pitch rise counts if it is this many times that pitch's "
        "rise at the chord's onset", min=1.0, max=5.0, step=0.1, live=True)] = 1.5
    tolerance_cents: Annotated[float, Param(
        "half-width of each pitch band (pianos are not exactly on pitch)", unit="cents",
        min=5.0, max=60.0)] = 40.0
    harmonics: Annotated[int, Param("harmonics per note (k-th weighted 1/k)", min=1,
                                    max=20)] = 8
    rise_ms: Annotated[float, Param("the rise dS/dt is taken over this time (whole DP frames)",
                                    unit="ms", min=5.0, max=100.0)] = 17.4
    compression: Annotated[float, Param("log compression γ of log(1+γ|X|/max)", min=1.0,
                                        max=1e5, log=True)] = 100.0
    noise_feature: Annotated[str, Param("what N_i sums outside the bands",
                                        choices=("energy", "flux"))] = "energy"


@dataclass
class PreparedOnsets:
    """Cached analysis of one recording against one score.

    `weight_curve(i, noise)` gives the app the curve W_i(t) of event i on the DP frames;
    `rise_curve(i)` its rise w_i(t) at the fine hop (seconds, values)."""

    features: Features
    events: np.ndarray
    pitches: list[tuple[int, ...]]
    pitch_idx: np.ndarray  # flattened piano-pitch rows per event (for refinement)
    pitch_ptr: np.ndarray
    analysis_s: float
    nominal_gap_s: np.ndarray | None = None  # per event: score distance to the previous one,
    # stretched to the recording's length (seconds; 0 for the first event)
    source: str = ""
    grouping: str = ""  # how the score reader grouped a MIDI file's notes ("tick" / "tolerance")
    params_key: dict = field(default_factory=dict)
    cache: dict = field(default_factory=dict, repr=False, compare=False)  # what one solve
    # leaves for the next (the local time maps: `tempo.expected_times`)

    def frame_times(self) -> np.ndarray:
        f = self.features
        return (np.arange(f.frames) - 0.5) * f.hop_s

    def weight_curve(self, i: int, noise: float) -> tuple[np.ndarray, np.ndarray]:
        """(times_s, W_i) of event index i for a noise coefficient, on the DP frames."""
        f = self.features
        s = int(f.event_set[i])
        return self.frame_times(), (f.w[s].astype(np.float64) - noise * f.n[s])

    def rise_curve(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """(times_s, w_i) of event index i at the fine hop (unnormalised)."""
        f = self.features
        rows = self.pitch_idx[self.pitch_ptr[i]:self.pitch_ptr[i + 1]]
        vals = f.g_fine[rows].sum(axis=0) if len(rows) else np.zeros(f.g_fine.shape[1])
        t = (np.arange(f.g_fine.shape[1]) - 0.5) * f.fine_hop_s
        return t, vals


class OnsetDP(Stage):
    """Score-informed onset detection by dynamic programming (paper §2.2).

    For every score event (the pitches that start together) finds its onset in the studio
    recording: the band energy of the event's pitches and their harmonics must rise there,
    and little else may sound. The noise coefficient weighs the energy outside the event's
    bands; tune it live against the spectrogram. Events the DP leaves out are marked
    skipped; a small weight margin marks an onset low-confidence."""

    name = "onset_dp"
    title = "Onsets in the audio from the score (DP)"
    version = "6"  # 6: the slip check (5: the confidence grades the rise up to 1.5× the typical event)
    inputs = ("audio", "score")
    outputs = ("onsets",)
    Params = OnsetParams

    # ------------------------------------------------------------------ prepare
    def prepare(self, inputs: dict[str, Any], params: OnsetParams, progress: Progress) -> PreparedOnsets:
        t0 = time.perf_counter()
        rec = inputs.get("audio")
        score = inputs.get("score")
        if not isinstance(rec, Recording):
            raise InputError(None, "onset_dp needs an audio recording")
        if not isinstance(score, Score):
            raise InputError(None, "onset_dp needs a score")
        src = rec.source or "audio"
        if len(score.events) == 0:
            raise InputError(score.source or "score", "score holds no events")
        pitches = [tuple(e.pitches) for e in score.events]
        if any(len(p) == 0 for p in pitches):
            raise InputError(score.source or "score", "score has an event without pitches")
        if rec.rate <= 0 or len(rec.samples) == 0:
            raise InputError(src, "audio holds no samples")
        y = to_analysis_rate(rec.samples, rec.rate)
        if not np.isfinite(y).all():
            raise InputError(src, "audio holds non-finite samples")
        peak = float(np.max(np.abs(y))) if len(y) else 0.0
        if peak < 10 ** (-90 / 20):
            raise InputError(src, "audio is silent (no signal above -90 dBFS)")
        pool = max(1, int(round(params.hop_ms / 1000.0 * ANALYSIS_RATE / FINE_HOP)))
        need = len(pitches) * max(params.min_gap_ms / 1000.0, pool * FINE_HOP / ANALYSIS_RATE)
        dur = len(y) / ANALYSIS_RATE
        if dur < need:
            raise InputError(src, f"audio is {dur:.2f} s long; the score's {len(pitches)} events "
                                  f"need at least {need:.2f} s")
        feats = compute_features(
            y, ANALYSIS_RATE, pitches, n_fft=int(params.window), hop_fine=FINE_HOP, pool=pool,
            fine_fft=int(params.refine_window),
            tol_cents=params.tolerance_cents, harmonics=params.harmonics,
            compression=params.compression,
            rise_frames=max(1, int(round(params.rise_ms / (pool * FINE_HOP / ANALYSIS_RATE * 1000.0)))),
            noise_feature=params.noise_feature,
            progress=progress)
        idx, ptr = [], [0]
        for ps in pitches:
            idx.extend(p - MIDI_LO for p in ps if MIDI_LO <= p <= MIDI_HI)
            ptr.append(len(idx))
        pos = score.positions()
        d = np.diff(pos, prepend=pos[0])
        pos_gaps = d[d > 0]
        span = float(pos[-1] - pos[0]) + (float(np.median(pos_gaps)) if len(pos_gaps) else 0.0)
        stretch = dur / span if span > 0 else 0.0
        return PreparedOnsets(feats, np.array([e.index for e in score.events]), pitches,
                              np.array(idx, dtype=np.int64), np.array(ptr, dtype=np.int64),
                              time.perf_counter() - t0, nominal_gap_s=np.maximum(d, 0.0) * stretch,
                              source=src, grouping=getattr(score, "grouping", ""))

    # -------------------------------------------------------------------- solve
    def solve(self, prepared: PreparedOnsets, params: OnsetParams, progress: Progress) -> StageResult:
        t0 = time.perf_counter()
        f = prepared.features
        gap = event_gaps(prepared, params)
        skip = -params.skip_below if params.skip else None  # the DP's floor is −skip
        band = None
        if prepared.nominal_gap_s is not None:  # the score's time map ± BAND_S (re-solved in
            # full if the optimum comes near a band's edge)
            band = (np.cumsum(prepared.nominal_gap_s) / f.hop_s + 0.5, int(np.ceil(BAND_S / f.hop_s)))
        frames, value = solve_dp(f.w, f.n, f.event_set, params.noise, skip, gap, band=band)
        dp_s = time.perf_counter() - t0
        moved = slip_moved = 0
        if params.tempo_check and prepared.nominal_gap_s is not None:
            frames, moved = tempo_check(frames, f.w, f.n, f.event_set, params.noise, skip, gap,
                                        np.cumsum(prepared.nominal_gap_s), f.hop_s,
                                        cache=prepared.cache)
        if params.slip_check and prepared.nominal_gap_s is not None:
            frames, slip_moved = slip_check(frames, f.w, f.n, f.event_set, params.noise, skip, gap,
                                            np.cumsum(prepared.nominal_gap_s), f.hop_s,
                                            cache=prepared.cache)
        if params.tempo_prior > 0 and prepared.nominal_gap_s is not None:
            prior = tempo_prior(frames, np.cumsum(prepared.nominal_gap_s), f.hop_s, params)
            frames, value = solve_dp(f.w, f.n, f.event_set, params.noise, skip, gap, prior=prior)
        progress(0.5, "refining")
        fh = f.fine_hop_s * 1000.0
        pos = refine_frames(frames, gap * f.pool // 2, f.g_fine, prepared.pitch_idx, prepared.pitch_ptr, f.pool,
                            int(round(params.refine_before_ms / fh)),
                            int(round(params.refine_after_ms / fh)), params.refine_share)
        if params.roll_ms > 0 and f.g is not None:
            pos = roll_onsets(pos, f.g_fine, f.g, prepared.pitch_idx, prepared.pitch_ptr, f.pool,
                              int(round(params.roll_ms / fh)), ROLL_LEAD_MS / fh, params.roll_ratio)
        times = (pos - 0.5) * f.fine_hop_s - params.latency_ms / 1000.0
        times = np.where(frames >= 0, np.maximum(times, 0.0), np.nan)
        chosen, alt = margins(frames, f.w, f.n, f.event_set, params.noise, int(gap.min()),
                              max(1, int(round(0.05 / f.hop_s))))
        placed = frames >= 0
        raw_rise = np.full(len(frames), np.nan)
        raw_rise[placed] = f.w[f.event_set[placed], frames[placed]] * f.w_scale[f.event_set[placed]]
        sel = np.full(len(frames), np.nan)
        if f.inside is not None and placed.any():
            ii = np.flatnonzero(placed)
            s_ = f.event_set[ii]
            cols = np.clip(frames[ii][:, None] + np.arange(-SEL_REACH, SEL_REACH + 1)[None, :], 0,
                           f.frames - 1)  # the frames around each onset (clipped at the ends)
            ins = f.inside[s_[:, None], cols].astype(np.float32).max(axis=1)
            sel[ii] = ins / np.maximum(f.coverage[s_], 1e-6)
        conf = _confidence(chosen, alt, raw_rise, sel)
        if prepared.nominal_gap_s is not None:
            conf *= tempo_fit(times, np.cumsum(prepared.nominal_gap_s), cache=prepared.cache)
        skipped = ~placed
        conf[skipped] = 0.0
        onsets = Onsets(prepared.events.copy(), times, list(prepared.pitches), conf, skipped,
                        extra={"weight": chosen, "margin": chosen - np.where(np.isnan(alt), 0.0, alt)})
        problems = []
        for i in np.flatnonzero(skipped):
            problems.append(Problem(stage=self.name, kind="skipped", event=int(prepared.events[i]),
                                    message=f"event {int(prepared.events[i])} "
                                            f"({_names(prepared.pitches[i])}) was not found in the audio"))
        for i in np.flatnonzero(placed & (conf < params.low_confidence)):
            problems.append(Problem(stage=self.name, kind="low_confidence",
                                    event=int(prepared.events[i]), time_s=float(times[i]),
                                    message=f"event {int(prepared.events[i])} "
                                            f"({_names(prepared.pitches[i])}) at {times[i]:.3f} s: "
                                            f"confidence {conf[i]:.2f}"))
        solve_s = time.perf_counter() - t0
        progress(1.0, "done")
        report = {"events": int(len(frames)), "analysis_s": round(prepared.analysis_s, 4),
                  "dp_s": round(dp_s, 5), "solve_s": round(solve_s, 5), "noise": params.noise,
                  "skip": params.skip, "skip_below": params.skip_below, "min_gap_ms": params.min_gap_ms,
                  "frames": int(f.frames), "hop_ms": round(f.hop_s * 1000, 3),
                  "tuning_cents": round(f.tuning * 100, 1), "objective": value,
                  "skipped": int(skipped.sum()), "tempo_moved": int(moved),
                  "slip_moved": int(slip_moved),
                  "low_confidence": int((placed & (conf < params.low_confidence)).sum()),
                  "median_confidence": float(np.median(conf)) if len(conf) else 0.0,
                  "audio_s": round(f.duration_s, 3)}
        if prepared.grouping:
            report["score_grouping"] = prepared.grouping
        return StageResult(outputs={"onsets": onsets}, report=report, problems=problems)


def tempo_fit(times: np.ndarray, nominal_s: np.ndarray, cache: dict | None = None) -> np.ndarray:
    """Per event in [0, 1]: how well its time fits its neighbours' local tempo — 1 within
    `TEMPO_FIT_SHARE` of its shorter local gap (at least `TEMPO_FIT_MIN_S`) of the time
    either both sides or one side alone expect (a pause the score does not show breaks
    one side only), falling linearly to 0 at `TEMPO_FIT_ZERO` times that. Why: an event
    the DP put on a neighbour's partials or a wrong note sits off the time map even when
    its own rise looks clear; W's margin alone cannot see that. 1 where too few
    neighbours are placed to say."""
    dev = np.full(len(times), np.inf)
    slope = None
    for side in ("both", "left", "right"):
        e, sl = expected_times(times, nominal_s, side=side, cache=cache, key="fit")
        if slope is None:
            slope = sl
        dev = np.fmin(dev, np.abs(times - e))
    prev_g = np.diff(nominal_s, prepend=nominal_s[0])
    next_g = np.append(prev_g[1:], np.inf)
    prev_g = np.where(prev_g > 0, prev_g, np.inf)
    short = np.minimum(prev_g, next_g)
    short = np.where(np.isfinite(short), short, 0.0)
    local = np.where(np.isfinite(slope), slope, 0.0) * short
    tol = np.maximum(TEMPO_FIT_SHARE * local, TEMPO_FIT_MIN_S)
    fit = np.clip((TEMPO_FIT_ZERO * tol - dev) / ((TEMPO_FIT_ZERO - 1.0) * tol), 0.0, 1.0)
    return np.where(np.isfinite(dev), fit, 1.0)


def tempo_prior(frames: np.ndarray, nominal_s: np.ndarray, hop_s: float,
                params: OnsetParams) -> TimePrior:
    """The tempo-continuity prior of the second DP: each event's expected frame from its
    neighbours' placements (`tempo.expected_times`, the event itself left out) and a
    width of `tempo_prior_share` of its shorter local gap (at least
    `tempo_prior_min_ms`); events with too few placed neighbours get none."""
    t = np.where(frames >= 0, (frames.astype(np.float64) - 0.5) * hop_s, np.nan)
    exp, slope = expected_times(t, nominal_s)
    prev_g = np.diff(nominal_s, prepend=nominal_s[0])
    next_g = np.append(prev_g[1:], np.inf)
    prev_g = np.where(prev_g > 0, prev_g, np.inf)
    short = np.minimum(prev_g, next_g)
    short = np.where(np.isfinite(short), short, 0.0)
    local = np.where(np.isfinite(slope), slope, np.nan) * short
    width = np.maximum(params.tempo_prior_share * local, params.tempo_prior_min_ms / 1000.0)
    center = exp / hop_s + 0.5
    inv = np.where(np.isfinite(center) & np.isfinite(width), hop_s / width, 0.0)
    return TimePrior(center, inv, params.tempo_prior, PRIOR_CAP)


def event_gaps(prepared: PreparedOnsets, params: OnsetParams) -> np.ndarray:
    """Least distance in DP frames from each event's onset to the previous one's: the
    minimum gap, or `score_gap_share` of the score's distance stretched to the audio,
    whichever is larger (the min gap alone if the score's spacing cannot fit)."""
    f = prepared.features
    gap_s = np.full(len(prepared.events), params.min_gap_ms / 1000.0)
    if prepared.nominal_gap_s is not None and params.score_gap_share > 0:
        gap_s = np.maximum(gap_s, params.score_gap_share * prepared.nominal_gap_s)
    gap = np.maximum(1, np.ceil(gap_s / f.hop_s - 1e-9)).astype(np.int64)
    if gap[1:].sum() >= f.frames:  # the score's spacing cannot fit: fall back to the min gap
        gap = np.full(len(gap), max(1, int(np.ceil(params.min_gap_ms / 1000.0 / f.hop_s - 1e-9))))
    if gap[1:].sum() >= f.frames:
        raise InputError(prepared.source, f"audio is {f.duration_s:.2f} s long: too short for "
                                          f"the score's {len(gap)} events at the minimum gap")
    return gap


def _confidence(chosen: np.ndarray, alt: np.ndarray, raw_rise: np.ndarray,
                selectivity: np.ndarray) -> np.ndarray:
    """Product of three checks, each in [0, 1]: the margin over the best alternative frame
    (W is normalised: ~1 at a clear onset), the strength of the rise relative to the
    recording's typical event (graded up to `STRENGTH_FULL` times it, so only a clear,
    strong rise reaches the top of the scale), and the selectivity — the share of the rising energy near
    the onset that lies in the event's bands over the share its bands cover (≈1 when the
    rise is someone else's note or a hammer's broadband noise, 3–6 for a real onset)."""
    margin = chosen - np.where(np.isnan(alt), np.minimum(chosen, 0.0), alt)
    c_margin = 1.0 - np.exp(-np.maximum(margin, 0.0) / 0.25)
    ok = np.isfinite(raw_rise)
    typical = float(np.median(raw_rise[ok])) if ok.any() else 1.0
    rel = np.nan_to_num(raw_rise) / max(typical, 1e-12)
    strength = np.clip(rel / STRENGTH_LOW, 0.0, 1.0) * (
        STRENGTH_FLOOR + (1.0 - STRENGTH_FLOOR) * np.clip(rel / STRENGTH_FULL, 0.0, 1.0))
    c_sel = np.clip((np.nan_to_num(selectivity, nan=3.0) - 1.2) / 1.0, 0.0, 1.0)
    return np.nan_to_num(c_margin * strength * c_sel)


_NAMES = ["C", "C#", "D", "Eb", "E", "F", "F#", "G", "Ab", "A", "Bb", "B"]


def _names(pitches: tuple[int, ...]) -> str:
    return " ".join(f"{_NAMES[p % 12]}{p // 12 - 1}" for p in pitches)

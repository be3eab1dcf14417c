"""The session's parsed score, kept in `out/cache/score.json` so opening a session again
skips music21 (its import and the MusicXML parse are most of a score's load).

The cache is keyed by the score file's SHA-256, size and modification time and by the
score reader's own code: a changed score file, or a changed reader, parses afresh and
rewrites the cache. The file is written atomically (a reader never sees half of it); a
cache that is unreadable, stale or of another format is ignored, and a session folder
that cannot be written to simply gets no cache.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from ..io.atomic import atomic_write_text
from ..model.score import Event, Note, Score
from ..session import Session, file_hash

CACHE_FORMAT = 1  # bump when the JSON layout below changes
CACHE_PATH = Path("out") / "cache" / "score.json"  # inside the session folder
# the code whose output the cache holds: a change to any of it makes the cache stale
_READER_FILES = ("io/score.py", "io/pig.py", "model/score.py")


def _reader_hash() -> str:
    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for rel in _READER_FILES:
        try:
            h.update((root / rel).read_bytes())
        except OSError:
            h.update(rel.encode())
    return h.hexdigest()[:16]


def cache_key(path: Path) -> dict:
    """What the cached score depends on: the file's content, size and time, and the reader."""
    st = path.stat()
    return {"format": CACHE_FORMAT, "reader": _reader_hash(), "name": path.name,
            "sha256": file_hash(path), "size": st.st_size, "mtime_ns": st.st_mtime_ns}


def score_to_json(score: Score) -> dict:
    return {"title": score.title, "source": score.source, "tempo_bpm": score.tempo_bpm,
            "grouping": score.grouping,
            "events": [[e.index, [dict(n.__dict__) for n in e.notes]] for e in score.events]}


def score_from_json(d: dict) -> Score:
    events = tuple(Event(int(i), tuple(Note(**n) for n in notes)) for i, notes in d["events"])
    return Score(events, title=d["title"], source=d["source"], tempo_bpm=d["tempo_bpm"],
                 grouping=d["grouping"])


def load_score(session: Session) -> Score:
    """The session's score: from the cache when it matches the score file, else parsed
    (through `Session.load`) and cached."""
    path = session.path_of("score")
    if path is None or not path.is_file():
        return session.load("score")  # raises the session's own "has no score"
    key = cache_key(path)
    cache = session.root / CACHE_PATH
    try:
        d = json.loads(cache.read_text(encoding="utf-8"))
        if d.get("key") == key:
            score = score_from_json(d["score"])
            session.remember("score", key["mtime_ns"], score)
            return score
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        pass  # no cache yet, or one that cannot be used: parse
    score = session.load("score")
    try:
        text = json.dumps({"key": key, "score": score_to_json(score)})
        if score_from_json(json.loads(text)["score"]) == score:  # only what reads back the same
            atomic_write_text(cache, text)
    except (OSError, TypeError, ValueError):
        pass  # a read-only session folder, or a score JSON cannot hold: no cache
    return score

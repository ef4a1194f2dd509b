"""What a run depends on, stored when it starts and checked when it resumes.

A resumed run flies its remaining cases with its stored command, so every case must see
what the first ones saw: the same track (compared by a SHA-256 of its canonical data,
the form :meth:`~qpbench.world.track.Track.as_data` gives, so that a comment or a
reformatting of its file does not count, and a changed number does), and the same
qpbench and solver versions. The command itself, settings included, is the stored one.
A run whose results predate ``meta["inputs"]`` is checked against the track data its
``meta["track"]`` holds.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

from qpbench.errors import ResultsError
from qpbench.untrusted import shown


def track_digest(data: dict[str, Any]) -> str:
    """The SHA-256 of a track's data, in canonical JSON (sorted keys, no spaces)."""
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def run_inputs(track: dict[str, Any], source: str, file: str | None) -> dict[str, Any]:
    """What ``meta["inputs"]`` holds: the track's source (a name or a path) and its digest.

    ``file`` is the absolute path of a track file (None for a bundled track): a run
    resumed from another working directory reads the track its stored command named.
    """
    return {"track": source, "track_file": file, "track_sha256": track_digest(track)}


def stored_track_file(meta: Any, source: str) -> str | None:
    """The absolute track file a run stored for its ``--track source``, if any."""
    inputs = _mapping(meta.get("inputs")) if isinstance(meta, dict) else {}
    file = inputs.get("track_file")
    return file if isinstance(file, str) and inputs.get("track") == source else None


def check_unchanged(meta: dict[str, Any], track: dict[str, Any], versions: dict[str, str],
                    qpbench_version: str, where: str) -> None:
    """Raise :class:`ResultsError` in one line when a run's inputs changed since it began.

    ``meta`` is the stored run's metadata; ``track``, ``versions`` and ``qpbench_version``
    are what a resumed run would fly with now; ``where`` names the run's directory.
    """
    head = f"cannot resume {shown(where)}:"
    stored = _mapping(meta.get("inputs"))
    was = stored.get("track_sha256") or _digest_of(meta.get("track"))
    now = track_digest(track)
    if was != now:
        source = stored.get("track", track.get("name", "?"))
        raise ResultsError(f"{head} the track {source!r} changed since the run began "
                           f"(SHA-256 {str(was)[:12]} then, {now[:12]} now): start a new run")
    if meta.get("qpbench_version") != qpbench_version:
        raise ResultsError(f"{head} it began with qpbench {meta.get('qpbench_version')}, "
                           f"this is {qpbench_version}")
    before = _mapping(meta.get("solver_versions"))
    for name, version in versions.items():
        if before.get(name) != version:
            raise ResultsError(f"{head} {name} is {version} now, the run began with "
                               f"{before.get(name, 'no ' + name)}")


def first_difference(was: Any, now: Any, where: str = "") -> str | None:
    """Where two stored values first differ, ``KEY: WAS against NOW``; None where they agree.

    Dicts are compared key by key (in sorted order), lists item by item, tuples as the
    lists JSON makes of them; ``where`` is the dotted path so far.
    """
    was, now = _plain(was), _plain(now)
    if isinstance(was, dict) and isinstance(now, dict):
        for key in sorted(set(was) | set(now), key=str):
            found = first_difference(was.get(key), now.get(key), f"{where}.{key}".lstrip("."))
            if found is not None:
                return found
        return None
    if isinstance(was, list) and isinstance(now, list) and len(was) == len(now):
        for number, (a, b) in enumerate(zip(was, now, strict=True)):
            found = first_difference(a, b, f"{where}[{number}]")
            if found is not None:
                return found
        return None
    if was == now and type(was) is type(now) or (_number(was) and _number(now) and was == now):
        return None
    return f"{where or 'the value'}: {_short(was)} against {_short(now)}"


def _plain(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def check_plant_unchanged(meta: dict[str, Any], plant: dict[str, Any], where: str) -> None:
    """Refuse to resume a run whose plant (``meta.plant``: name and parameters) changed.

    A plant file is the same plant by its parameters, not by its path's spelling; a run
    that stores no plant (from before plants) is not held to it.
    """
    stored = meta.get("plant")
    if not isinstance(stored, dict):
        return
    found = first_difference(stored, plant)
    if found is not None:
        raise ResultsError(f"cannot resume {shown(where)}: its plant changed since the run "
                           f"began ({found}): start a new run")


def _mapping(value: Any) -> dict[str, Any]:
    return value if isinstance(value, dict) else {}


def _digest_of(track: Any) -> str:
    """The digest of stored track data, or a marker that matches no track."""
    if not isinstance(track, dict):
        return "(none stored)"
    try:
        return track_digest(track)
    except (TypeError, ValueError):
        return "(unreadable)"

"""Mark the report's figures that this run did not produce: reports/bench.json, reports/search/.

`dvc repro` writes everything else on the page. `make bench` and the hyperparameter search are
run by hand, and their files are committed with the code: they were measured on the default
sample, so beside a smaller run (or one's own folder) they are not this run's figures. Every
section built from them opens with a note naming its file, the command that wrote it and its
date (where the file records one); where the run differs in size from the sample the figures were
measured on, the figures are folded away behind that note instead of standing beside the run's.
"""

from __future__ import annotations

from typing import Any

from stages.plots.svg import esc, finite
from stages.report.difficulty import reach_books
from stages.report.inputs import Inputs

NOTE = '<p class="elsewhere"><strong>Not from this run.</strong> {text}</p>'


def run_size(inputs: Inputs) -> dict[str, int]:
    """Return this run's participants and reaching trials in (what reach_dataset counted)."""
    books = reach_books(inputs) or {}
    out: dict[str, int] = {}
    parts = books.get("participants")
    if isinstance(parts, dict) and parts:
        out["participants"] = len(parts)
    elif inputs.datasets.get("reach"):
        out["participants"] = len(inputs.datasets["reach"].get("participants") or [])
    if finite(books.get("trials_in")):
        out["trials"] = int(books["trials_in"])
    return out


def _size(size: dict[str, int]) -> str:
    words = [f"{v} {k[:-1] if v == 1 else k}" for k, v in sorted(size.items())]
    return ", ".join(words) or "an unknown size"


def _date(data: Any) -> str:
    """The date a file records, in words, or that it records none."""
    undated = (", undated (the file records no date: <code>git log -1 -- FILE</code> gives its "
               "commit)")
    if not isinstance(data, dict):
        return undated
    for key in ("date", "measured", "measured_at", "created"):
        if isinstance(data.get(key), str) and data[key]:
            return f", dated {esc(data[key])}"
    machine = data.get("machine")
    if isinstance(machine, dict) and isinstance(machine.get("date"), str):
        return f", dated {esc(machine['date'])}"
    return undated


def matches(inputs: Inputs, measured_on: dict[str, int]) -> bool:
    """Tell whether this run has the size of the sample the committed figures came from."""
    ours = run_size(inputs)
    return bool(ours) and all(ours.get(k) == v for k, v in measured_on.items())


def mark(inputs: Inputs, body: str, *, path: str, command: str, data: Any,
         measured_on: dict[str, int], size_bound: bool = True) -> str:
    """Return `body` after a note on where its figures come from; folded away on a mismatch.

    `size_bound`: whether the figures depend on the data's size (a from-scratch run's time
    does; one model step's latency does not, so it stays shown beside any run).
    """
    if not body or body.startswith('<p class="na">'):
        return body
    date = _date(data).replace("FILE", esc(path))
    text = (f"Read from <code>{esc(path)}</code>, written by <code>{esc(command)}</code>"
            f"{date}; measured on the default sample ({_size(measured_on)})")
    if not size_bound:
        return NOTE.format(text=text + "; a model step costs the same whatever the data.") + body
    if matches(inputs, measured_on):
        return NOTE.format(text=text + ", the size of this run.") + body
    text += (f", while this run has {_size(run_size(inputs))}: its figures would mislead beside "
             "this run's, so they are folded away.")
    return NOTE.format(text=text) + ("<details><summary>The committed figures (not this run's)"
                                     f"</summary>{body}</details>")

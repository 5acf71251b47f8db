"""Report section on the random hyperparameter search (report 5.1.1): reports/search/MODEL.json.

`python -m stages.tools.search --model MODEL --collect` writes one file per searched model from
the DVC experiments: each trial's searched params and queue state and, once done, per setting the
best validation L1 (val_l1_best) and the test MAE per horizon; `selection` names the setting whose
validation L1 picks the best trial, and `baseline` holds the committed params' figures. The table
lists the trials by that validation L1, best first, with the committed params beside them.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from stages.plots.svg import esc, finite, num
from stages.report.forecast import horizons, setting_label
from stages.report.inputs import Inputs, _json
from stages.report.models import dig
from stages.report.sections import Raw, table

SEARCH_DIR = Path("reports/search")


def searches(inputs: Inputs) -> dict[str, dict[str, Any]]:
    """Return {model: its search summary} of every readable reports/search/*.json."""
    out = {}
    for path in sorted((inputs.root / SEARCH_DIR).glob("*.json")):
        data = _json(path, inputs)
        if isinstance(data, dict) and isinstance(data.get("trials"), list):
            out[str(data.get("model") or path.stem)] = data
        elif data is not None:
            inputs.problems.append(f"{SEARCH_DIR / path.name}: not a search summary (no trials)")
    return out


def _value(v: Any) -> str:
    """Format a searched value: integers as they are, rates with 3 significant digits."""
    if isinstance(v, float):
        return f"{v:.3g}"
    return esc(v)


def _l1(v: Any) -> Any:
    return Raw(f"{v:.3g}") if finite(v) else None


def _rows(search: dict[str, Any], keys: list[str], hs: list[str]) -> list[list[Any]]:
    """One row per trial, done ones by validation L1 (best first), then the committed params."""
    setting = dig(search, "selection", "setting")

    def row(name: str, params: dict[str, Any], entry: Any, state: str) -> list[Any]:
        mae = dig(entry, "mae_deg") or {}
        return [Raw(name), *(Raw(_value(params[k])) if k in params else None for k in keys),
                _l1(dig(entry, "val_l1_best")), *(mae.get(h) for h in hs), state]

    def l1(t: dict[str, Any]) -> float:
        v = dig(t, "settings", setting, "val_l1_best")
        return float(v) if finite(v) else math.inf

    trials = search["trials"]
    done = sorted((t for t in trials if t.get("state") == "done"), key=lambda t: (l1(t), t["name"]))
    rows = []
    for t in [*done, *(t for t in trials if t.get("state") != "done")]:
        name = f"<strong>{esc(t['name'])}</strong>" if t["name"] == search.get("best") else \
            esc(t["name"])
        rows.append(row(name, t.get("searched") or {}, dig(t, "settings", setting),
                        str(t.get("state"))))
    base = search.get("baseline") or {}
    if base.get("settings"):
        rows.append(row("<em>committed params</em>", base.get("params") or {},
                        dig(base, "settings", setting), "baseline"))
    return rows


def _against_base(search: dict[str, Any], best: Any) -> str:
    """Say whether the best trial beats the committed params on validation L1."""
    setting = dig(search, "selection", "setting")
    base, ours = dig(search, "baseline", "settings", setting, "val_l1_best"), \
        dig(best, "val_l1_best")
    if not (finite(base) and finite(ours)):
        return ""
    verdict = "lower than" if ours < base else "not lower than"
    return (f" That is {verdict} the committed params' {base:.3g} (the last row): "
            + ("the search found a better configuration." if ours < base else
               "the committed configuration stays the best found."))


def _search(model: str, search: dict[str, Any]) -> str:
    sel = search.get("selection") or {}
    setting = str(sel.get("setting"))
    trials = search["trials"]
    best = next((t for t in trials if t["name"] == search.get("best")), None)
    found = {k for t in trials for k in t.get("searched") or {}}
    order = [k for k in search.get("searched") or [] if k in found]
    keys = order + sorted(found - set(order))
    hs = horizons({t["name"]: dig(t, "settings", setting) for t in trials
                   if isinstance(dig(t, "settings", setting), dict)})
    done = sum(t.get("state") == "done" for t in trials)
    label = f"{esc(sel.get('protocol'))} protocol, poses {esc(setting_label(setting, None))}"
    out = [f"<h3>{esc(model)}</h3>",
           f"<p>{done} of {len(trials)} trials done (<code>dvc exp show</code>, seed "
           f"{esc(search.get('seed'))}). The best trial is the one with the lowest validation L1 "
           f"(normalised angles) on the {label}; the test MAE (degrees) is of the same setting "
           "and plays no part in the choice.</p>"]
    if best is not None:
        entry = dig(best, "settings", setting)
        params = ", ".join(f"{esc(k)} {_value(best['searched'][k])}" for k in keys
                           if k in best["searched"])
        mae = dig(entry, "mae_deg") or {}
        longest = f"; test MAE at {esc(hs[-1])} ms {num(mae[hs[-1]], 2)} degrees" \
            if hs and finite(mae.get(hs[-1])) else ""
        out.append(f"<p>Best: <strong>{esc(best['name'])}</strong>, {params}: validation L1 "
                   f"{dig(entry, 'val_l1_best'):.3g}{longest}.{_against_base(search, entry)}</p>")
    head = ["trial", *keys, "validation L1", *(f"test MAE {h} ms" for h in hs), "state"]
    out.append(table(head, _rows(search, keys, hs), cls="num"))
    return "".join(out)


def search_section(inputs: Inputs) -> str:
    """The trials of each model's search, best first, and the best one's settings."""
    found = searches(inputs)
    if not found:  # a search is optional, run by hand: its absence is no missing pipeline output
        return ('<p class="na">No search run: reports/search/ has no summary (the README, '
                "Searching hyperparameters, says how to run one).</p>")
    return "".join(_search(m, s) for m, s in sorted(found.items()))

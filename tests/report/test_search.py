"""The report's hyperparameter search section: the trials of reports/search/*.json, best first."""

from __future__ import annotations

import json
import re
from pathlib import Path

from test_report import build

EVIL = "<script>alert(1)</script>"


def _trial(name: str, state: str, hidden: int, lr: float, val: float | None,
           mae500: float | None) -> dict:
    settings = {} if val is None else {
        "poses1": {"val_l1_best": val * 2, "mae_deg": {"100": 9.0, "500": 99.0}},
        "poses1-5": {"val_l1_best": val, "mae_deg": {"100": 1.25, "500": mae500}}}
    return {"name": name, "state": state, "searched": {"hidden": hidden, "lr": lr},
            "params": {"hidden": hidden, "lr": lr, "epochs": 500}, "settings": settings}


SEARCH = {
    "model": "gru", "seed": 0, "prefix": "search", "best": "search-gru-01",
    "searched": ["lr", "hidden"],
    "selection": {"protocol": "seed", "setting": "poses1-5", "metric": "val_l1_best"},
    "baseline": {"params": {"hidden": 32, "lr": 0.00078, "epochs": 500},
                 "settings": {"poses1-5": {"val_l1_best": 0.0037, "mae_deg": {"100": 1.3,
                                                                              "500": 5.5}}}},
    "trials": [_trial("search-gru-00", "done", 48, 0.000277, 0.00412, 6.25),
               _trial("search-gru-01", "done", 16, 0.000815, 0.00355, 5.125),
               _trial(f"search-gru-02{EVIL}", "failed", 32, 4.32e-05, None, None)],
}  # fmt: skip


def _root(tmp: Path, search: object | None) -> Path:
    (tmp / "params.yaml").write_text("report:\n  title: test report\n")
    if search is not None:
        (tmp / "reports" / "search").mkdir(parents=True)
        text = search if isinstance(search, str) else json.dumps(search)
        (tmp / "reports" / "search" / "gru.json").write_text(text)
    return tmp


def _section(page: str) -> str:
    return page.split('<section id="search">')[1].split("</section>")[0]


def test_trials_best_first_with_the_best_ones_settings(tmp_path: Path) -> None:
    page = build(_root(tmp_path, SEARCH))
    assert '<a href="#search">Hyperparameter search (report 5.1.1)</a>' in page
    sec = _section(page)
    assert "2 of 3 trials done" in sec and "seed protocol, poses 1,2,3,4,5" in sec
    assert ("Best: <strong>search-gru-01</strong>, lr 0.000815, hidden 16: validation L1 "
            "0.00355; test MAE at 500 ms 5.12 degrees. That is lower than the committed params' "
            "0.0037 (the last row): the search found a better configuration.") in sec
    head = re.findall(r"<th>(.*?)</th>", sec)
    assert head == ["trial", "lr", "hidden", "validation L1", "test MAE 100 ms",
                    "test MAE 500 ms", "state"]  # the searched params in the search's order
    rows = [re.findall(r"<td[^>]*>(.*?)</td>", r) for r in re.findall(r"<tr>(.*?)</tr>", sec)[1:]]
    assert rows == [
        ["<strong>search-gru-01</strong>", "0.000815", "16", "0.00355", "1.25", "5.12", "done"],
        ["search-gru-00", "0.000277", "48", "0.00412", "1.25", "6.25", "done"],
        ["search-gru-02&lt;script&gt;alert(1)&lt;/script&gt;", "4.32e-05", "32", "–", "–", "–",
         "failed"],
        ["<em>committed params</em>", "0.00078", "32", "0.0037", "1.3", "5.5", "baseline"],
    ]  # validation L1 of poses1-5 picks and orders; the poses1 figures (x2, 99) are not shown
    assert EVIL not in page


def test_a_search_that_beats_nothing_says_the_committed_params_stay(tmp_path: Path) -> None:
    worse = {**SEARCH, "baseline": {**SEARCH["baseline"], "settings": {
        "poses1-5": {"val_l1_best": 0.0031, "mae_deg": {"500": 5.0}}}}}
    sec = _section(build(_root(tmp_path, worse)))
    assert ("not lower than the committed params' 0.0031 (the last row): the committed "
            "configuration stays the best found.") in sec


def test_without_a_search_the_section_says_so(tmp_path: Path) -> None:
    sec = _section(build(_root(tmp_path, None)))
    assert '<p class="na">No search run: reports/search/ has no summary' in sec
    assert "<table" not in sec


def test_an_unreadable_summary_is_a_listed_problem_not_a_failure(tmp_path: Path) -> None:
    page = build(_root(tmp_path, "{not json"))
    assert "No search run" in _section(page)
    assert "reports/search/gru.json: cannot read" in page.split("Unreadable inputs")[1]
    (tmp_path / "reports" / "search" / "gru.json").write_text(json.dumps({"model": "gru"}))
    page = build(tmp_path)
    assert "reports/search/gru.json: not a search summary (no trials)" in page


def test_same_summary_same_bytes(tmp_path: Path) -> None:
    root = _root(tmp_path, SEARCH)
    assert build(root) == build(root)

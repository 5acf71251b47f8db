"""The per-recording driver: only changed recordings re-run; removed ones are pruned."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from factories import write_small_recording as _write

from stages.core.errors import ReachcastError
from stages.core.incremental import prune
from stages.per_recording import run_all


def _params(tmp: Path, raw: Path) -> str:
    p = tmp / "params.yaml"
    text = f"dataset:\n  raw_dir: {raw}\nroles: {{}}\ningest:\n  gap_factor: 3.0\n"
    p.write_text(text + "hand_track: {}\n")
    return str(p)


def test_adding_one_recording_runs_only_that_one(tmp_path: Path) -> None:
    raw = tmp_path / "raw"
    raw.mkdir()
    _write(raw / "a.mcap")
    _write(raw / "b.mcap", cameras=False)
    params, out = _params(tmp_path, raw), tmp_path / "interim"
    code = ["stages/pipeline/ingest.py"]
    first = run_all("ingest", out, params, ["roles", "ingest"], code, suffix="")
    assert first["ran"] == ["a.mcap", "b.mcap"]
    manifest_a = (out / "a" / "manifest.json").read_bytes()
    _write(raw / "c.mcap")
    second = run_all("ingest", out, params, ["roles", "ingest"], code, suffix="")
    assert second["ran"] == ["c.mcap"] and second["up_to_date"] == ["a.mcap", "b.mcap"]
    assert (out / "a" / "manifest.json").read_bytes() == manifest_a
    (raw / "b.mcap").unlink()
    perf = tmp_path / "perf"
    third = run_all("ingest", out, params, ["roles", "ingest"], code, suffix="", perf_dir=perf)
    assert not (out / "b").exists() and "b" in third["removed"]
    assert json.loads((out / "_summary.json").read_text())["recordings"] == 2
    assert "b" in json.loads((perf / "ingest.json").read_text())["removed"]  # on record


def test_stage_without_role_everywhere_is_an_error(tmp_path: Path) -> None:
    raw = tmp_path / "raw"
    raw.mkdir()
    _write(raw / "a.mcap", cameras=False)
    params = _params(tmp_path, raw)
    pytest.importorskip("stages.pipeline.hand_track")
    with pytest.raises(ReachcastError, match="no recording"):
        run_all("hand-track", tmp_path / "ht", params, ["roles"], ["stages/pipeline/hand_track.py"])


def test_shards_cover_every_recording_once_and_a_whole_run_then_skips(tmp_path: Path) -> None:
    raw = tmp_path / "raw"
    raw.mkdir()
    for name in ("a", "b", "c"):
        _write(raw / f"{name}.mcap", cameras=False)
    params, out = _params(tmp_path, raw), tmp_path / "interim"
    args = ("ingest", out, params, ["roles", "ingest"], ["stages/pipeline/ingest.py"], "")
    ran = run_all(*args, shard=(0, 2))["ran"] + run_all(*args, shard=(1, 2))["ran"]
    assert sorted(ran) == ["a.mcap", "b.mcap", "c.mcap"]
    whole = run_all(*args)
    assert whole["ran"] == [] and whole["up_to_date"] == ["a.mcap", "b.mcap", "c.mcap"]


def test_the_summary_is_the_same_bytes_from_scratch_incremental_and_sharded(
    tmp_path: Path,
) -> None:
    """_summary.json is a DVC output: what this run did stays out of it (stdout, perf)."""
    raw = tmp_path / "raw"
    raw.mkdir()
    for name in ("a", "b", "c"):
        _write(raw / f"{name}.mcap", cameras=False)
    (raw / "._a.mcap").write_bytes(b"\x00\x05\x16\x07")  # an ignored entry, listed
    params = _params(tmp_path, raw)

    def summary(out: Path, shard: tuple[int, int] = (0, 1)) -> bytes:
        args = ("ingest", out, params, ["roles", "ingest"], ["stages/pipeline/ingest.py"], "")
        run_all(*args, shard=shard)
        f = out / "_summary.json"
        return f.read_bytes() if f.exists() else b""  # a shard writes none

    scratch = summary(tmp_path / "scratch")
    assert summary(tmp_path / "scratch") == scratch  # every recording up to date this time
    sharded = tmp_path / "sharded"
    summary(sharded, shard=(0, 2))
    summary(sharded, shard=(1, 2))
    assert summary(sharded) == scratch
    got = json.loads(scratch)
    assert got["recordings"] == 3 and got["ignored_entries"] == ["._a.mcap"]
    assert not {"ran", "up_to_date", "removed"} & set(got)


def test_speed_only_params_run_no_recording_again(tmp_path: Path) -> None:
    """workers and landmark_batch change how fast, not what; any other key re-runs every one."""
    raw = tmp_path / "raw"
    raw.mkdir()
    _write(raw / "a.mcap", cameras=False)
    params, out = Path(_params(tmp_path, raw)), tmp_path / "interim"
    args = ("ingest", out, str(params), ["roles", "ingest"], ["stages/pipeline/ingest.py"], "")
    assert run_all(*args)["ran"] == ["a.mcap"]
    text = params.read_text()
    params.write_text(text.replace("gap_factor: 3.0", "gap_factor: 3.0\n  workers: 2\n"
                                   "  landmark_batch: 8"))  # fmt: skip
    assert run_all(*args)["up_to_date"] == ["a.mcap"]
    params.write_text(text.replace("gap_factor: 3.0", "gap_factor: 4.0"))
    assert run_all(*args)["ran"] == ["a.mcap"]


def test_a_prune_removes_only_what_the_stage_wrote(tmp_path: Path, capsys) -> None:
    """A user's folder and notes in the output folder survive a recording's removal."""
    raw = tmp_path / "raw"
    raw.mkdir()
    _write(raw / "a.mcap")
    _write(raw / "b.mcap", cameras=False)
    params, out = _params(tmp_path, raw), tmp_path / "interim"
    run_all("ingest", out, params, ["roles", "ingest"], suffix="")
    (out / "my_analysis").mkdir()
    (out / "my_analysis" / "notes.md").write_text("mine")
    (out / "README.txt").write_text("mine too")
    (out / "b" / "extra.csv").write_text("a user's file inside a session folder")
    (raw / "b.mcap").unlink()
    capsys.readouterr()
    got = run_all("ingest", out, params, ["roles", "ingest"], suffix="")
    err = capsys.readouterr().err
    assert (out / "my_analysis" / "notes.md").read_text() == "mine"
    assert (out / "README.txt").read_text() == "mine too"
    # b's own files went; the user's file in it stayed, and with it the folder and its stamp
    assert sorted(p.name for p in (out / "b").iterdir()) == ["extra.csv"]
    assert "b/ (its listed files)" in got["removed"] and (out / "a" / "manifest.json").is_file()
    assert "warning: ingest: left 3 entries" in err
    assert "README.txt" in err and "my_analysis" in err and "b/extra.csv" in err


def test_a_parquet_stage_prunes_its_table_metrics_and_stamp_only(tmp_path: Path) -> None:
    out = tmp_path / "hand_track"
    out.mkdir()
    for s in ("a", "b"):  # what the stage writes per session, stamp last
        for name in (f"{s}.parquet", f"{s}.metrics.json", f"{s}.parquet.stamp.json"):
            (out / name).write_text(name)
    (out / "_summary.json").write_text("{}")
    (out / "notes.parquet").write_text("a table of the user's")
    (out / "c.parquet").write_text("no stamp: not known to be the stage's")
    (out / "old").mkdir()
    removed, left = prune(out, ["a"], suffix=".parquet")
    assert sorted(removed) == ["b.metrics.json", "b.parquet", "b.parquet.stamp.json"]
    assert left == ["c.parquet", "notes.parquet", "old"]
    assert sorted(p.name for p in out.iterdir()) == [
        "_summary.json", "a.metrics.json", "a.parquet", "a.parquet.stamp.json", "c.parquet",
        "notes.parquet", "old"]


def test_an_empty_raw_dir_is_an_error_before_anything_is_removed(tmp_path: Path) -> None:
    raw = tmp_path / "raw"
    raw.mkdir()
    _write(raw / "a.mcap")
    params, out = _params(tmp_path, raw), tmp_path / "interim"
    run_all("ingest", out, params, ["roles", "ingest"], suffix="")
    before = sorted(p.relative_to(out) for p in out.rglob("*"))
    (raw / "a.mcap").unlink()  # an unmounted share looks like this
    with pytest.raises(ReachcastError, match=r"raw_dir .*: holds no recording .*nothing removed"):
        run_all("ingest", out, params, ["roles", "ingest"], suffix="")
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == before


@pytest.mark.parametrize("damage", ["edit_manifest", "truncate_table", "empty_folder"])
def test_a_damaged_output_is_rebuilt_though_its_inputs_did_not_change(
        tmp_path: Path, capsys, damage: str) -> None:  # fmt: skip
    raw = tmp_path / "raw"
    raw.mkdir()
    _write(raw / "a.mcap", cameras=False)
    params, out = _params(tmp_path, raw), tmp_path / "interim"
    run_all("ingest", out, params, ["roles", "ingest"], suffix="")
    good = {p.name: p.read_bytes() for p in (out / "a").iterdir()}
    if damage == "edit_manifest":
        m = out / "a" / "manifest.json"
        m.write_text(m.read_text().replace('"recording"', '"recordinG"'))
    elif damage == "truncate_table":
        t = out / "a" / "joints.parquet"
        t.write_bytes(t.read_bytes()[: 100])
    else:
        for p in (out / "a").iterdir():
            p.unlink()
    capsys.readouterr()
    again = run_all("ingest", out, params, ["roles", "ingest"], suffix="")
    assert again["ran"] == ["a.mcap"], again
    assert "not the bytes its run wrote" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in (out / "a").iterdir()} == good
    assert run_all("ingest", out, params, ["roles", "ingest"], suffix="")["up_to_date"] == [
        "a.mcap"]

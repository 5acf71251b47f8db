"""The recording digest cache: a digest is reused only while the file is provably the same."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import pytest

from stages.core import incremental
from stages.core.incremental import DIGESTS, file_digest


@pytest.fixture
def state(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    d = tmp_path / "state"
    monkeypatch.setenv("REACHCAST_STATE_DIR", str(d))
    return d


def _old(path: Path, data: bytes) -> Path:
    """Write data, then wait out the racy window so that its digest may be cached."""
    path.write_bytes(data)
    time.sleep(incremental.RACY_S + 0.05)
    return path


def _entries(state: Path) -> list[dict[str, object]]:
    return [json.loads(p.read_text()) for p in sorted((state / DIGESTS).glob("*.json"))]


def test_cached_digest_is_the_digest_and_is_read_back(tmp_path: Path, state: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    rec = _old(tmp_path / "a.mcap", b"x" * 10_000)
    d = file_digest(rec)
    assert d == file_digest(rec, cache=False)
    (entry,) = _entries(state)
    assert entry["path"] == str(rec.resolve()) and entry["digest"] == d
    assert isinstance(entry["check"], str) and len(entry["check"]) == 32
    # the second call takes the stored digest: it reads no byte past the two 64 KiB samples
    def no_hashing(path: Path, files: list[Path]) -> str:
        raise AssertionError("hashed again")
    monkeypatch.setattr(incremental, "_hash_files", no_hashing)
    assert file_digest(rec) == d


def test_a_forged_entry_is_not_trusted(tmp_path: Path, state: Path) -> None:
    """Issue 27, case 11: the current signature with an old digest (or another path's entry, or
    an entry whose check was copied along) makes the stage hash the recording again."""
    rec = _old(tmp_path / "a.mcap", b"x" * 200_000)
    d = file_digest(rec)
    (p,) = (state / DIGESTS).glob("*.json")
    entry = json.loads(p.read_text())
    for forged in ({**entry, "digest": "0" * 32},  # an old digest, the check kept
                   {k: v for k, v in entry.items() if k != "check"} | {"digest": "0" * 32},
                   {**entry, "check": "0" * 32}):
        p.write_text(json.dumps(forged))
        assert file_digest(rec) == d
        assert json.loads(p.read_text()) == entry  # and the entry is written again, true
    # an entry copied from another path with the same bytes is refused too
    other = _old(tmp_path / "b.mcap", b"y" * 200_000)
    file_digest(other)
    (q,) = [e for e in (state / DIGESTS).glob("*.json") if e != p]
    theirs = json.loads(q.read_text())
    p.write_text(json.dumps({**theirs, "path": entry["path"], "signature": entry["signature"]}))
    assert file_digest(rec) == d
    # a secret that is not this cache's own makes every entry untrusted (hashed, then rewritten)
    (state / DIGESTS / ".key").write_bytes(b"k" * 32)
    assert file_digest(rec) == d and json.loads(p.read_text())["check"] != entry["check"]


def test_a_fifo_entry_or_stamp_is_never_waited_on(tmp_path: Path, state: Path) -> None:
    """Issue 27, case 20: a FIFO where a digest entry or a stamp should be is a miss, not a hang
    (the test's own deadline is the pytest run; a blocking open would hang it)."""
    rec = _old(tmp_path / "a.mcap", b"x" * 1000)
    d = file_digest(rec)
    (p,) = (state / DIGESTS).glob("*.json")
    p.unlink()
    os.mkfifo(p)
    assert file_digest(rec) == d
    assert p.is_file()  # the FIFO, in reachcast's own state folder, is replaced by the entry
    out = tmp_path / "out.parquet"
    out.write_bytes(b"table")
    os.mkfifo(out.with_name(out.name + incremental.STAMP_SUFFIX))
    assert not incremental.up_to_date(out, {"recording": d})


def test_changed_bytes_are_hashed_again_even_with_size_and_mtime_put_back(
    tmp_path: Path, state: Path
) -> None:
    rec = _old(tmp_path / "a.mcap", b"a" * 4096)
    before = file_digest(rec)
    st = rec.stat()
    with rec.open("r+b") as fh:  # same inode, same size
        fh.write(b"b")
    os.utime(rec, ns=(st.st_atime_ns, st.st_mtime_ns))  # mtime as it was: ctime still moved
    time.sleep(incremental.RACY_S + 0.05)
    after = file_digest(rec)
    assert after != before and after == file_digest(rec, cache=False)


def test_a_file_changed_just_now_is_never_cached(tmp_path: Path, state: Path) -> None:
    rec = tmp_path / "new.mcap"
    rec.write_bytes(b"fresh")
    assert file_digest(rec) == file_digest(rec, cache=False)
    assert _entries(state) == []


def test_bag_folder_with_a_new_file_is_hashed_again(tmp_path: Path, state: Path) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    _old(bag / "bag_0.db3", b"one")
    first = file_digest(bag)
    assert first == file_digest(bag)  # from the cache
    _old(bag / "metadata.yaml", b"two")
    assert file_digest(bag) == file_digest(bag, cache=False) != first


def test_damaged_entry_is_replaced_and_read_only_state_only_warns(
    tmp_path: Path, state: Path, capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    rec = _old(tmp_path / "a.mcap", b"abc")
    d = file_digest(rec)
    (p,) = (state / DIGESTS).glob("*.json")
    p.write_text("{not json")
    assert file_digest(rec) == d
    assert _entries(state)[0]["digest"] == d
    blocker = tmp_path / "blocked"
    blocker.write_text("a file where the state folder would be")
    monkeypatch.setenv("REACHCAST_STATE_DIR", str(blocker / "state"))
    assert file_digest(rec) == d
    assert "warning: cannot cache the digest" in capsys.readouterr().err

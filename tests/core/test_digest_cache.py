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


def test_cached_digest_is_the_digest_and_is_read_back(tmp_path: Path, state: Path) -> None:
    rec = _old(tmp_path / "a.mcap", b"x" * 10_000)
    d = file_digest(rec)
    assert d == file_digest(rec, cache=False)
    (entry,) = _entries(state)
    assert entry["path"] == str(rec.resolve()) and entry["digest"] == d
    # the second call takes the stored digest (proved by planting another one in its place)
    (p,) = (state / DIGESTS).glob("*.json")
    p.write_text(json.dumps({**entry, "digest": "planted"}))
    assert file_digest(rec) == "planted"
    assert file_digest(rec, cache=False) == d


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

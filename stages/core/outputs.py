"""Write outputs safely: never onto an input, never over foreign files, all or nothing.

Every command writes through this module:
- `check_output` refuses an output path that resolves to an input, lies inside an input folder
  or contains an input, names an existing folder where a file is due, or has a file as parent.
- `Staged` collects every file of one result (a table and its metrics) as run-unique temp files
  beside their targets, then renames them into place together under a lock on the parent
  folder, so a failed run leaves the previous complete result (or nothing), and concurrent runs
  into one place serialise instead of crashing.
- `replace_folder` swaps a folder output as a whole (written as a sibling, then exchanged).

Temp names carry the host, the pid and a random part (`.NAME.HOST-PID-RAND.tmp`), so a run
removes only its own temps, and a later run removes those of a process that no longer exists.
"""

from __future__ import annotations

import ctypes
import errno
import fcntl
import os
import re
import secrets
import shutil
import socket
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from stages.core import interrupts
from stages.core.errors import ReachcastError

_UMASK = os.umask(0)
os.umask(_UMASK)
_HOST = re.sub(r"[^A-Za-z0-9_]", "_", socket.gethostname()) or "host"
_TEMP = re.compile(r"^\..+\.([A-Za-z0-9_]+)-(\d+)-[0-9a-f]{8}\.tmp$")


class OutputError(ReachcastError):
    """An output path that cannot or must not be written."""

    def __init__(self, path: object, reason: str) -> None:
        self.path = str(path)
        super().__init__(f"{path}: {reason}")


def metrics_path(out: str | Path) -> Path:
    """Return the metrics JSON beside a stage's table: OUT's stem + `.metrics.json`."""
    o = Path(out)
    return o.with_name(o.stem + ".metrics.json")


def temp_sibling(path: Path) -> Path:
    """Return a run-unique hidden temp path beside `path` (`.NAME.HOST-PID-RAND.tmp`)."""
    return path.with_name(f".{path.name}.{_HOST}-{os.getpid()}-{secrets.token_hex(4)}.tmp")


def resolved(path: str | Path) -> Path:
    """Return path.resolve(); a symlink loop is an OutputError naming the path, not a traceback."""
    try:
        return Path(path).resolve()
    except RuntimeError as err:  # pathlib's "Symlink loop from ..." (Python < 3.13)
        raise OutputError(path, "is a symlink loop: cannot tell where it leads") from err


def _inside(child: Path, parent: Path) -> bool:
    return child == parent or parent in child.parents


def check_output(out: str | Path, inputs: Sequence[str | Path], *, folder: bool = False) -> Path:
    """Return `out` if it may be written; raise OutputError naming why not.

    `folder`: the output is a folder replaced as a whole (else a file).
    """
    o = Path(out)
    ro = resolved(o)
    for i in inputs:
        ri = resolved(i)
        if ro == ri:
            raise OutputError(o, f"is the input {i}: refusing to write over it")
        if _inside(ro, ri) and ri.is_dir():
            raise OutputError(o, f"lies inside the input folder {i}: refusing to write there")
        if folder and _inside(ri, ro):
            raise OutputError(o, f"contains the input {i}: replacing it would delete the input")
    if not folder and o.is_dir():
        raise OutputError(o, "is a folder; expected a file path (for example OUT.parquet)")
    if not folder and o.exists() and not o.is_file():  # a device, FIFO or socket (links followed)
        raise OutputError(o, "exists and is not a regular file (a device, FIFO or socket): "
                             "refusing to replace it")
    if folder and o.exists() and not o.is_dir():
        raise OutputError(o, "exists and is not a folder")
    for parent in ro.parents:
        if parent.exists():
            if not parent.is_dir():
                raise OutputError(o, f"cannot be created: {parent} is a file, not a folder")
            if not os.access(parent, os.W_OK | os.X_OK):
                raise OutputError(o, f"cannot be created: {parent} is not writable")
            break
    return o


def check_not_pipeline(out: str | Path, protected: Sequence[tuple[Path, str]], *,
                       folder: bool = False, own: Sequence[Path] = ()) -> None:
    """Raise OutputError if `out` is, lies inside (or, for a folder, contains) a protected path.

    `protected`: (path, what it is) pairs, for example from pipeline_paths(); a path counts
    whether or not it exists yet (a fresh clone has no data until `dvc pull`). `own`: the
    command's own outputs: a path inside one of them may be written (a stage's own folder, though
    another stage reads a folder above it).
    """
    ro = resolved(out)
    if any(_inside(ro, resolved(o)) for o in own):
        return
    # the most specific first: a file of a stage's folder is named as that stage's
    for path, what in sorted(protected, key=lambda pw: -len(resolved(pw[0]).parts)):
        rp = resolved(path)
        shown = _shown(path)
        if _inside(ro, rp):
            where = f"is {shown}" if ro == rp else f"is inside {shown}"
            raise OutputError(out, f"{where}, {what}: refusing to write there")
        if folder and _inside(rp, ro):
            raise OutputError(out, f"contains {shown}, {what}: replacing it would delete it")


def _shown(path: Path) -> str:
    """Return path relative to the working folder where it lies inside it."""
    try:
        return path.resolve().relative_to(Path.cwd().resolve()).as_posix()
    except (ValueError, RuntimeError):
        return str(path)


def pipeline_paths(root: Path, module: str | None, raw_dir: str | Path | None,
                   params: str | Path | None = None) -> tuple[list[tuple[Path, str]], list[Path]]:
    """Return (what a command's `-o` may never touch with what each is, its own outputs).

    Protected: dvc.yaml, dvc.lock, the params file, the recordings folder, and every dependency
    and output that dvc.yaml declares, except the outputs of the stages whose command runs
    `module` (the command's own stages: `stages.pipeline.train` owns every train_* output).
    """
    import yaml

    from stages.core.code_deps import cmd_modules, expand

    out: list[tuple[Path, str]] = [(root / "dvc.yaml", "the pipeline file"),
                                   (root / "dvc.lock", "the pipeline's lock")]
    if params is not None:
        out.append((Path(params), "the params file"))
    if raw_dir is not None:
        out.append((Path(raw_dir) if Path(raw_dir).is_absolute() else root / raw_dir,
                    "the recordings folder (dataset.raw_dir)"))
    try:
        stages = expand((yaml.safe_load((root / "dvc.yaml").read_text()) or {}).get("stages") or {})
    except (OSError, yaml.YAMLError, AttributeError):
        return out, []
    own_outs: set[str] = set()
    declared: dict[str, str] = {}
    for name, st in stages.items():
        mine = module is not None and module in cmd_modules(str(st.get("cmd") or ""))
        for key in ("deps", "outs", "metrics", "plots"):
            for entry in st.get(key) or []:
                p = str(next(iter(entry)) if isinstance(entry, dict) else entry)
                if "${" in p:
                    continue
                if mine and key != "deps":
                    own_outs.add(p)
                else:
                    declared.setdefault(p, f"an {'input' if key == 'deps' else 'output'} of "
                                           f"the pipeline's stage {name}")
    for p, what in sorted(declared.items()):
        if p not in own_outs:
            out.append((root / p, what))
    return out, [root / p for p in sorted(own_outs)]


def clean_stale_temps(folder: Path) -> list[str]:
    """Remove temps under `folder` left by processes of this host that no longer exist."""
    removed: list[str] = []
    if not folder.is_dir():
        return removed
    for p in folder.iterdir():
        name = p.name
        m = _TEMP.match(name)
        if m is None or m.group(1) != _HOST or _alive(int(m.group(2))):
            continue
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)
        removed.append(name)
    return sorted(removed)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:  # a zombie (killed, its parent gone and nobody reaping it) writes nothing any more
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return True
    return state not in ("Z", "X")


@contextmanager
def folder_lock(folder: Path) -> Iterator[None]:
    """Hold an exclusive lock on `folder` (flock on the folder itself: no lock file is left)."""
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing releases the lock


def _mkdirs(folder: Path) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError as err:
        raise OutputError(folder, "cannot be created: a file is in the way") from err


class Staged:
    """All files of one result, written as temps and renamed into place together.

    with Staged() as st:
        st.add(out, lambda tmp: df.write_parquet(tmp))
        st.add(metrics, lambda tmp: tmp.write_text(text))
    # both renamed on success; on any error neither is, and the temps are removed
    """

    def __init__(self, *, final: bool = False) -> None:
        self._files: list[tuple[Path, Path]] = []  # (temp, target)
        self.final = final  # the command's whole result (the outermost one_result)

    def add(self, target: str | Path, write: Callable[[Path], Any]) -> Path:
        """Write one file's temp now (its target is replaced when the block ends)."""
        t = Path(target)
        _mkdirs(t.parent)
        clean_stale_temps(t.parent)
        tmp = temp_sibling(t)
        self._files.append((tmp, t))
        try:
            with interrupts.deferred():  # a signal waits for the writer's next check() or its end
                write(tmp)
            os.chmod(tmp, 0o666 & ~_UMASK)
        except OSError as err:  # name the output the user asked for, not our temp file
            raise OSError(err.errno, err.strerror, str(t)) from err
        return t

    def commit(self) -> None:
        """Rename every temp onto its target, under a lock on each parent folder."""
        parents = sorted({t.parent.resolve() for _, t in self._files})
        locks = [folder_lock(p) for p in parents]
        with interrupts.deferred():  # all renamed, or (a signal before the first) none
            for lock in locks:
                lock.__enter__()
            try:
                for tmp, target in self._files:
                    os.replace(tmp, target)
            finally:
                for lock in reversed(locks):
                    lock.__exit__(None, None, None)
            self._files = []
            if self.final:
                interrupts.committed()  # a single command has succeeded: signals are moot now

    def discard(self) -> None:
        """Remove the temps written so far."""
        for tmp, _ in self._files:
            tmp.unlink(missing_ok=True)
        self._files = []

    def __enter__(self) -> Staged:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is None:
            try:
                self.commit()
            except BaseException:
                self.discard()
                raise
        else:
            self.discard()


_STAGED: list[Staged] = []


@contextmanager
def one_result() -> Iterator[Staged]:
    """Group every `write_table`/`write_json` inside the block into one all-or-nothing result."""
    st = Staged(final=not _STAGED)
    _STAGED.append(st)
    try:
        with st:
            yield st
    finally:
        _STAGED.remove(st)


def current() -> Staged | None:
    """Return the innermost open `one_result` group, if any."""
    return _STAGED[-1] if _STAGED else None


def _exchange(a: Path, b: Path) -> bool:
    """Atomically swap two paths with renameat2(RENAME_EXCHANGE); False when unsupported."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    rc = fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange)
    if rc == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), str(a))


def replace_folder(out: Path, fill: Callable[[Path], Any], *, ours: Callable[[Path], bool]) -> None:
    """Build a folder output in a sibling temp folder with `fill`, then swap it in whole.

    `ours(existing)` says whether an existing folder at `out` is an earlier output of this
    command (only then is it replaced); a folder holding anything else is refused.
    """
    _mkdirs(out.parent)
    clean_stale_temps(out.parent)
    if out.exists() and any(out.iterdir()) and not ours(out):
        raise OutputError(out, "holds files this command did not write; refusing to replace it "
                               "(give an empty or new folder)")
    tmp = temp_sibling(out)
    try:
        tmp.mkdir()
        os.chmod(tmp, 0o777 & ~_UMASK)
        with one_result():  # the folder's files land in tmp before it is swapped in
            fill(tmp)
        with folder_lock(out.parent.resolve()):
            if out.exists() and any(out.iterdir()) and not ours(out):  # changed meanwhile
                raise OutputError(out, "holds files this command did not write; refusing to "
                                       "replace it (give an empty or new folder)")
            if out.exists() and _exchange(tmp, out):
                pass  # tmp now holds the previous output
            else:
                if out.exists():
                    old = temp_sibling(out)
                    os.rename(out, old)
                    os.rename(tmp, out)
                    tmp = old
                else:
                    os.rename(tmp, out)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)

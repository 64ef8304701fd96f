"""Where a log is written: a locked partial file beside ``--out``, renamed onto it when done.

For ``out/traffic.mcap`` the run writes ``out/traffic.partial.mcap`` (the ``.mcap`` suffix is kept,
so Foxglove and ``swarmcity report`` open it while the run goes on or after a crash) and, once the
log is finished (completed, error, SIGINT/SIGTERM), renames it onto ``out/traffic.mcap`` with
:func:`os.replace`: the old ``--out`` is replaced in one step, never truncated or half-written.

* **Lock.** The partial file is held under an exclusive non-blocking ``fcntl.flock`` for the whole
  run. A second run on the same ``--out`` finds it locked and is refused (:class:`OutputBusyError`,
  exit 2) before it writes a byte. The OS releases the lock when the process dies, however it dies.
* **Left-overs.** A run that died hard (SIGKILL, power cut) leaves a non-empty, unlocked
  ``traffic.partial.mcap``. The next run never deletes it: it moves it aside to
  ``traffic.partial-<UTC time>.mcap`` (a new name, never an existing file) and says so.
* **Nothing recorded.** If the run fails before it writes its log (set-up, checks), the empty
  partial file and the directories created for it are removed: ``--out`` is left as it was.

Usage::

    out = LogOutput("out/traffic.mcap")    # checks the path (InputError naming run.out)
    moved = out.acquire()                  # mkdir, create + lock the partial; [left-overs moved]
    fh = out.stream()                      # binary file to write the MCAP into
    ...
    out.commit()                           # fsync, rename onto out/traffic.mcap, unlock
    # or out.abandon() (nothing written: remove it) / out.release() (keep the partial, unlock)
"""

from __future__ import annotations

import errno
import fcntl
import os
import time
from pathlib import Path

from swarmcity.errors import InputError, LogWriteError

#: How ``--out`` is named in messages (the scenario field and the CLI flag that sets it).
OUT_FIELD = "run.out (--out)"


class OutputBusyError(InputError):
    """Another process is writing the same ``--out`` (its partial file is locked)."""


def partial_path(out: str | os.PathLike[str]) -> Path:
    """The partial file of ``out``: ``traffic.mcap`` -> ``traffic.partial.mcap``."""
    p = Path(out)
    if not p.suffix:
        return p.with_name(p.name + ".partial")
    return p.with_name(f"{p.stem}.partial{p.suffix}")


def _aside_path(partial: Path) -> Path:
    """A new name for a left-over partial file: ``traffic.partial-20261217T173000Z.mcap``."""
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    stem, suffix = partial.stem, partial.suffix
    if not suffix:
        stem, suffix = partial.name, ""
    k = 0
    while True:
        tail = f"-{k}" if k else ""
        cand = partial.with_name(f"{stem}-{stamp}{tail}{suffix}")
        if not os.path.lexists(cand):
            return cand
        k += 1


def left_overs(directory: str | os.PathLike[str]) -> list[Path]:
    """The partial logs of interrupted runs moved aside (:func:`_aside_path`) anywhere under
    ``directory``, sorted: ``*.partial-<UTC time>[-k].mcap``."""
    return sorted(Path(directory).rglob("*.partial-*Z*.mcap"))


def check_out_path(out: str, field: str = OUT_FIELD) -> Path:
    """``out`` as a path after the checks that need no writing: not empty, not a directory, not
    another kind of file, under a directory that exists or can be created. Raises
    :class:`~swarmcity.errors.InputError` naming ``field``, the value and what was expected."""
    expected = "expected the path of an MCAP file to write, e.g. out/run.mcap"
    if not str(out).strip():
        raise InputError(f"{field}: the path is empty; {expected}")
    p = Path(out).expanduser()
    if p.is_dir():
        raise InputError(f"{field}: {out} is a directory; {expected} (a file in it)")
    if os.path.lexists(p) and not p.is_file():
        raise InputError(f"{field}: {out} exists and is not a regular file; {expected}")
    if p.name in ("", ".", ".."):
        raise InputError(f"{field}: {out!r} names no file; {expected}")
    anc = p.parent
    while not anc.exists():
        if anc.parent == anc:
            break
        anc = anc.parent
    if anc.exists() and not anc.is_dir():
        raise InputError(f"{field}: {out}: {anc} is a file, not a directory; {expected}")
    return p


class LogOutput:
    """The partial file of one ``--out`` under an exclusive lock (see the module docstring).

    Args:
        out: the final path of the log.
        field: how ``out`` is named in error messages.
    """

    def __init__(self, out: str | os.PathLike[str], field: str = OUT_FIELD) -> None:
        self._fd: int | None = None
        self.out = check_out_path(os.fspath(out), field)
        self.partial = partial_path(self.out)
        self.field = field
        self.moved_aside: list[Path] = []
        self._made_dirs: list[Path] = []

    @property
    def held(self) -> bool:
        """Whether this object holds the lock on the partial file."""
        return self._fd is not None

    def acquire(self) -> list[Path]:
        """Create the directory and the empty partial file, lock it, move a left-over aside.

        Returns the new paths of left-over partial files that were moved aside. Raises
        :class:`OutputBusyError` if another run holds the lock, :class:`InputError` if the file
        cannot be created (naming the path and the OS's reason). Writes no byte.
        """
        if self._fd is not None:
            return self.moved_aside
        self._mkdirs()
        for _ in range(20):
            try:
                fd = os.open(self.partial, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
            except OSError as exc:
                self._rmdirs()
                raise InputError(
                    f"{self.field}: cannot write {self.out}: creating {self.partial} failed: "
                    f"{exc.strerror or exc}; expected a path in a writable directory"
                ) from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                os.close(fd)
                if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    raise
                raise OutputBusyError(
                    f"{self.field}: {self.out} is being written by another run right now (its "
                    f"partial log {self.partial} is locked); wait for that run to finish or "
                    "choose another --out"
                ) from None
            st = os.fstat(fd)
            try:
                now = os.stat(self.partial)
            except FileNotFoundError:
                os.close(fd)  # renamed by the run that held it: take the new one
                continue
            if (st.st_dev, st.st_ino) != (now.st_dev, now.st_ino):
                os.close(fd)
                continue
            if st.st_size > 0:  # left by a run that died: keep it under a new name
                aside = _aside_path(self.partial)
                os.rename(self.partial, aside)
                os.close(fd)
                self.moved_aside.append(aside)
                continue
            self._fd = fd
            return self.moved_aside
        raise OutputBusyError(
            f"{self.field}: could not take the lock on {self.partial} (other runs keep "
            "replacing it); choose another --out"
        )

    def stream(self) -> LogFile:
        """The partial file as a binary stream (writes go straight to the OS)."""
        if self._fd is None:
            raise RuntimeError(f"{self.partial} is not acquired")
        return LogFile(self._fd, self.partial)

    def commit(self) -> Path:
        """fsync the partial file, rename it onto ``out`` (atomically), unlock. Returns ``out``."""
        fd = self._take_fd()
        try:
            os.fsync(fd)
            os.replace(self.partial, self.out)
            _fsync_dir(self.out.parent)
        finally:
            os.close(fd)
        return self.out

    def release(self) -> Path:
        """Unlock and keep the partial file where it is (a log that could not be finished).
        Returns its path."""
        fd = self._take_fd()
        os.close(fd)
        return self.partial

    def abandon(self, keep_bytes: bool = True) -> None:
        """Nothing was recorded: remove the partial file (if it is empty, or in any case with
        ``keep_bytes=False``) and the directories made for it, unlock. Idempotent."""
        if self._fd is None:
            return
        fd = self._take_fd()
        try:
            if not keep_bytes or os.fstat(fd).st_size == 0:
                self.partial.unlink(missing_ok=True)
        finally:
            os.close(fd)
        self._rmdirs()

    def _take_fd(self) -> int:
        if self._fd is None:
            raise RuntimeError(f"{self.partial} is not acquired")
        fd, self._fd = self._fd, None
        return fd

    def _mkdirs(self) -> None:
        missing = []
        d = self.partial.parent
        while not d.exists() and d.parent != d:
            missing.append(d)
            d = d.parent
        for d in reversed(missing):
            try:
                d.mkdir()
            except FileExistsError:
                continue
            except OSError as exc:
                self._rmdirs()
                raise InputError(
                    f"{self.field}: cannot create the directory {d} for {self.out}: "
                    f"{exc.strerror or exc}; expected a writable place"
                ) from None
            self._made_dirs.append(d)

    def _rmdirs(self) -> None:
        for d in reversed(self._made_dirs):
            try:
                d.rmdir()
            except OSError:
                break
        self._made_dirs = []

    def __del__(self) -> None:  # a forgotten lock would block the next run of this process
        if getattr(self, "_fd", None) is not None:
            os.close(self._fd)
            self._fd = None


def _fsync_dir(d: Path) -> None:
    try:
        fd = os.open(d, os.O_RDONLY | os.O_DIRECTORY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


class LogFile:
    """The partial file as the MCAP writer's output stream: every write goes straight to the OS
    (the MCAP writer writes whole records: a chunk, its indexes, the summary) and remembers how far
    the log is readable. A failed write (disk full, file-size limit) is kept in :attr:`failed`
    and no later write is tried: the write raises :class:`~swarmcity.errors.LogWriteError`
    saying what happened and how far the partial file is readable."""

    def __init__(self, fd: int, path: Path) -> None:
        self._fd = fd
        self.path = path
        self._pos = os.lseek(fd, 0, os.SEEK_END)
        self.failed: OSError | None = None
        #: log_time (ns) at which the last chunk written in full ends; None before the first.
        self.chunk_end_ns: int | None = None
        self.n_chunks = 0

    def write(self, data: bytes | bytearray | memoryview) -> int:
        if self.failed is not None:
            raise LogWriteError(self.failure_message())
        whole = memoryview(data).cast("B")
        view = whole
        try:
            while view:
                n = os.write(self._fd, view)
                view = view[n:]
                self._pos += n
        except OSError as exc:
            self.failed = exc
            raise LogWriteError(self.failure_message()) from None
        if len(whole) >= 25 and whole[0] == _CHUNK_OPCODE:
            # the writer hands over a Chunk record alone: opcode, u64 record length,
            # u64 message_start_time, u64 message_end_time, ...
            self.chunk_end_ns = int.from_bytes(whole[17:25], "little")
            self.n_chunks += 1
        return len(whole)

    def reason(self) -> str:
        """What went wrong, e.g. ``No space left on device (ENOSPC)``."""
        exc = self.failed
        if exc is None:
            return ""
        name = errno.errorcode.get(exc.errno or 0, "")
        return f"{exc.strerror or exc}" + (f" ({name})" if name else "")

    def failure_message(self) -> str:
        """The one message of a failed write: what happened, where the partial log is and the
        simulated time it is readable to."""
        p = self.path
        if self.chunk_end_ns is None:
            upto = "it holds no complete chunk yet (nothing recorded is readable)"
        else:
            upto = (
                f"it is readable up to simulated time t = {self.chunk_end_ns / 1e9:.1f} s "
                f"({self.n_chunks} complete chunks): swarmcity report {p}"
            )
        return (
            f"could not write the log: {self.reason()} while writing {p}; the run stopped. "
            f"The partial log is {p}; {upto}"
        )

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        return None

    def close(self) -> None:
        return None  # the fd (and its lock) belongs to LogOutput


_CHUNK_OPCODE = 0x06  # MCAP opcode of a Chunk record

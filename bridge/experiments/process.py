"""Child processes of the experiments: one fresh, single-threaded Python process per run (libsumo
runs one simulation per process), in its own session, killed with its process group on a timeout,
on Ctrl-C of the parent or when the parent dies; and the one-line error of a failed run.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading

#: Each run is one single-threaded process (parallelism is across runs); set to override.
SINGLE_THREAD_ENV = (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "NUMBA_NUM_THREADS",
)
_LIVE: set[subprocess.Popen[bytes]] = set()
_LIVE_LOCK = threading.Lock()

#: Run in front of every run command on Linux (``python -c _GUARD PPID cmd...``): the child asks
#: for SIGTERM when its parent dies (PR_SET_PDEATHSIG, kept across exec), so a run closes its log
#: as interrupted if the sweep is killed. Done in the child instead of a ``preexec_fn``, which
#: Python documents as unsafe with threads (the sweep starts runs from worker threads).
_GUARD = (
    "import ctypes, os, signal, sys\n"
    "ctypes.CDLL('libc.so.6', use_errno=True).prctl(1, signal.SIGTERM)\n"
    "if os.getppid() != int(sys.argv[1]):\n"
    "    sys.exit(143)\n"
    "os.execv(sys.argv[2], sys.argv[2:])\n"
)


def _guarded(cmd: list[str]) -> list[str]:
    """``cmd`` behind the die-with-parent guard (Linux only; elsewhere unchanged)."""
    if not sys.platform.startswith("linux") or not cmd or not os.path.isabs(cmd[0]):
        return cmd
    return [sys.executable, "-c", _GUARD, str(os.getpid()), *cmd]


def _kill_group(proc: subprocess.Popen[bytes], sig: int) -> None:
    """Send ``sig`` to the run's process group (the run and anything it started)."""
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, sig)


def call(cmd: list[str], cwd: str, timeout_s: float) -> tuple[int, str, str]:
    """Run ``cmd`` in a fresh process in its own session: (return code, stdout, stderr).

    On a timeout the whole process group gets SIGTERM, then SIGKILL after 30 s.
    """
    env = dict(os.environ)
    for var in SINGLE_THREAD_ENV:
        env.setdefault(var, "1")
    proc = subprocess.Popen(
        _guarded(cmd),
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
        start_new_session=True,
    )
    with _LIVE_LOCK:
        _LIVE.add(proc)
    try:
        out, err = proc.communicate(timeout=timeout_s if timeout_s > 0 else None)
    except subprocess.TimeoutExpired:
        _kill_group(proc, signal.SIGTERM)
        try:
            out, err = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            _kill_group(proc, signal.SIGKILL)
            out, err = proc.communicate()
        err = err + f"\ntimed out after {timeout_s:g} s".encode()
        return -1, out.decode(errors="replace"), err.decode(errors="replace")
    except BaseException:  # Ctrl-C or an error in this thread: leave no run behind
        _kill_group(proc, signal.SIGTERM)
        raise
    finally:
        with _LIVE_LOCK:
            _LIVE.discard(proc)
    return proc.returncode, out.decode(errors="replace"), err.decode(errors="replace")


def terminate_children() -> None:
    """Stop every run this process started, with its process group (on Ctrl-C of the sweep)."""
    with _LIVE_LOCK:
        procs = list(_LIVE)
    for p in procs:
        _kill_group(p, signal.SIGTERM)


def error_tail(stderr: str, rc: int) -> str:
    lines = [ln for ln in stderr.strip().splitlines() if ln.strip()]
    for ln in reversed(lines):
        if ln.startswith("swarmcity: error:"):
            return ln.removeprefix("swarmcity: error:").strip()
    tail = " | ".join(lines[-3:]) if lines else ""
    how = f"exit code {rc}"
    if rc < 0:
        with contextlib.suppress(ValueError):
            how = f"killed by signal {signal.Signals(-rc).name}"
    return how + (f": {tail}" if tail else "")

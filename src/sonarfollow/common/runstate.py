"""What a training run folder is: ``running``, ``finished``, ``failed`` or ``interrupted`` as
its ``meta.json`` says (``status``, written by ``sonarfollow train`` when it starts or resumes,
at every checkpoint, and when it ends), or ``killed?``: a ``running`` status whose process is
gone (the pid, its start time and the host are recorded beside it, so a reader can tell).

Commands that take a model refuse one in an unfinished run folder (:func:`require_finished`)
unless told otherwise: a run killed before its end has a ``best_model.zip`` all the same (the
step-0 model, or a periodic best that its finalists never confirmed), and only the status tells.
A run folder written before statuses existed counts as finished when its ``meta.json`` has what
only the end of training wrote (``steps``, or ``final``: the run's report).

Machinery shared by rooms, like ``jsonio.py``: it imports none of them.
"""

from __future__ import annotations

import os
import socket
import sys
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

from sonarfollow.common.jsonio import read_json, write_json

RUNNING, FINISHED, FAILED, INTERRUPTED = "running", "finished", "failed", "interrupted"
"""The statuses ``train`` writes."""
KILLED = "killed?"
"""What a reader infers from ``running`` when the recorded process is gone."""
UNKNOWN = "unknown"
"""A meta.json that cannot be read, or an old one from a run that never ended."""


class RunStateError(ValueError):
    """A run folder is not in the state the command needs (unfinished, or under way)."""


def _proc_stat(pid: int) -> list[str] | None:
    """``/proc/<pid>/stat``'s fields from the state on (None: no such process, or no /proc)."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except (OSError, ValueError):
        return None
    return text.rsplit(")", 1)[-1].split()


def _start_time(pid: int) -> str | None:
    """The process's start time in clock ticks since boot (a reused pid has another)."""
    fields = _proc_stat(pid)
    return fields[19] if fields is not None and len(fields) > 19 else None


def process_fields() -> dict:
    """What meta.json records of the process training the run."""
    return {"pid": os.getpid(), "pid_start": _start_time(os.getpid()), "host": socket.gethostname()}


def process_alive(pid, host, pid_start=None) -> bool | None:
    """Whether the recorded process still runs: None when it ran on another host (or the
    record is unusable), False when it is gone, a zombie, or its pid now names another process."""
    if host != socket.gethostname() or isinstance(pid, bool) or not isinstance(pid, int) or pid <= 0:
        return None
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # another user's process: it exists
    except (OSError, OverflowError):
        return None
    fields = _proc_stat(pid)
    if fields is not None:
        if fields[0] in ("Z", "X"):  # exited, not yet reaped
            return False
        if pid_start is not None and len(fields) > 19 and fields[19] != pid_start:
            return False
    return True


def now() -> str:
    return datetime.now().isoformat(timespec="seconds")


def set_status(run_dir: str | Path, meta: dict, status: str, **fields) -> dict:
    """Update ``meta`` in place (``fields``, the status, this process, the time) and write it as
    the run's meta.json, atomically (:func:`~sonarfollow.common.jsonio.write_json`)."""
    if status not in (RUNNING, FINISHED, FAILED, INTERRUPTED):
        raise ValueError(f"not a run status: {status!r}")
    if status != FAILED:
        meta.pop("error", None)
    meta.update(fields)
    meta.update(status=status, updated=now(), **process_fields())
    write_json(Path(run_dir) / "meta.json", meta)
    return meta


def error_line(exc: BaseException) -> str:
    """An exception as one line for meta.json: its type and its message's first line."""
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    return f"{type(exc).__name__}: {lines[0]}" if lines else type(exc).__name__


@dataclass(frozen=True)
class RunState:
    run_dir: Path
    status: str
    """running, finished, failed, interrupted, killed? or unknown."""
    detail: str = ""
    """The process (``pid 123 alive``, ``pid 123 gone``), the error, or why unknown."""
    checkpoint_step: int | None = None
    """The step of the last checkpoint (None: none reached, or not recorded)."""
    legacy: bool = False
    """Written before run statuses existed."""
    alive: bool | None = None
    """For ``running``: whether its process is alive (None: on another host, cannot tell)."""

    @property
    def finished(self) -> bool:
        return self.status == FINISHED

    def describe(self) -> str:
        """``killed?, pid 4242 gone; last checkpoint at step 12,288``."""
        text = self.status + (f", {self.detail}" if self.detail else "")
        if not self.finished and not self.legacy:
            text += (f"; last checkpoint at step {self.checkpoint_step:,}" if self.checkpoint_step is not None
                     else "; never reached a checkpoint")
        return text


def read_state(run_dir: str | Path) -> RunState:
    """The run folder's status as its meta.json says, a ``running`` one checked against its process."""
    run_dir = Path(run_dir)
    try:
        meta = read_json(run_dir / "meta.json")
    except FileNotFoundError:
        return RunState(run_dir, UNKNOWN, "no meta.json")
    except (OSError, ValueError) as exc:
        return RunState(run_dir, UNKNOWN, f"meta.json unreadable: {error_line(exc)}")
    if not isinstance(meta, dict):
        return RunState(run_dir, UNKNOWN, "meta.json holds no JSON object")
    ck = meta.get("checkpoint_step")
    ck = ck if isinstance(ck, int) and not isinstance(ck, bool) else None
    if "status" not in meta:  # an old run: what only the end of its training wrote
        if "final" in meta or "steps" in meta:
            return RunState(run_dir, FINISHED, "written before run statuses", ck, legacy=True)
        return RunState(run_dir, UNKNOWN, "written before run statuses; its training never ended", ck, legacy=True)
    status = meta["status"]
    pid, host = meta.get("pid"), meta.get("host")
    if status == RUNNING:
        alive = process_alive(pid, host, meta.get("pid_start"))
        if alive is None:
            return RunState(run_dir, RUNNING, f"pid {pid} on {host}: cannot tell from here whether alive", ck)
        return RunState(run_dir, RUNNING if alive else KILLED, f"pid {pid} {'alive' if alive else 'gone'}", ck,
                        alive=alive)
    if status == FAILED:
        return RunState(run_dir, FAILED, str(meta.get("error") or "no error recorded"), ck)
    if status in (FINISHED, INTERRUPTED):
        return RunState(run_dir, status, "", ck)
    return RunState(run_dir, UNKNOWN, f"status {status!r} is none this sonarfollow writes", ck)


def find_run_dir(model_path: str | Path) -> Path | None:
    """The training run folder a model path lies in: the path itself when it is a folder, else
    its folder or that folder's parent (``run/best_model.zip``, ``run/checkpoints/latest.zip``)
    — one holding ``meta.json`` and ``config.yaml``, as ``train`` writes. None: in none."""
    p = Path(model_path)
    for c in ([p] if p.is_dir() else [p.parent, p.parent.parent]):
        if (c / "meta.json").is_file() and (c / "config.yaml").is_file():
            return c
    return None


def require_finished(model_path: str | Path, allow_unfinished: bool = False) -> RunState | None:
    """Refuse a model in a run folder whose training did not finish (a :class:`RunStateError`
    naming the folder and its status), unless ``allow_unfinished`` (then a warning on stderr).
    A model outside any run folder passes; so does a path that does not exist (the command
    then says it is missing)."""
    run = find_run_dir(model_path)
    if run is None:
        return None
    state = read_state(run)
    if state.finished:
        return state
    if not allow_unfinished:
        raise RunStateError(f"{run} is not finished (status: {state.describe()}): "
                            "pass --allow-unfinished to use it anyway")
    print(f"warning: {run} is not finished (status: {state.describe()}); using it as --allow-unfinished says",
          file=sys.stderr)
    return state

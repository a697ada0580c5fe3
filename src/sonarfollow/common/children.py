"""Worker processes that never outlive the job: evaluation pool workers and SubprocVecEnv envs.

A worker asks the Linux kernel to send it SIGKILL when its parent dies (``prctl(2)``
``PR_SET_PDEATHSIG``), so even a ``kill -9`` of ``sonarfollow train`` or ``evaluate`` leaves no
orphan behind; it ignores SIGINT, so Ctrl-C is handled once, by the parent, which then closes
its workers. On other systems the death signal is not available and only the SIGINT part
applies.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys

PR_SET_PDEATHSIG = 1
"""From ``<linux/prctl.h>``."""


def die_with_parent(parent_pid: int) -> None:
    """Call first thing in a worker: SIGKILL when the parent dies, SIGINT left to the parent."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if not sys.platform.startswith("linux"):
        return
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
        err = ctypes.get_errno()
        raise OSError(err, f"prctl(PR_SET_PDEATHSIG) failed: {os.strerror(err)}")
    if os.getppid() != parent_pid:  # the parent died before the request took effect
        os._exit(1)


class EnvInChild:
    """An env factory for SubprocVecEnv whose env dies with the process that made the vec env.

    Picklable (SB3 sends the factory to the worker with cloudpickle); the parent's pid is taken
    when the factory is made, in the parent."""

    def __init__(self, env_cls, **kwargs):
        self.env_cls, self.kwargs, self.parent_pid = env_cls, kwargs, os.getpid()

    def __call__(self, **kwargs):
        if os.getpid() != self.parent_pid:  # only in a worker: the parent keeps its own signals
            die_with_parent(self.parent_pid)
        return self.env_cls(**{**self.kwargs, **kwargs})

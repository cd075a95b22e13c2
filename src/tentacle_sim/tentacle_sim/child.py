"""The bus emulator node's helper processes (the servo bus, the true chain): started so that
they stop with the node, silently.

A child runs in a process group of its own, so a Ctrl-C at the terminal (a SIGINT to the
node's group) does not reach it, and it ignores SIGINT as well; the node stops it by closing
its stdin (it exits at the end of its input); and on Linux the kernel sends it SIGTERM when
the node dies (``PR_SET_PDEATHSIG``: a SIGKILLed node, also in the middle of a step). SIGTERM
has no handler in the child: it ends without a word.

Start and restart children from one thread that lives as long as the node (its main
thread): Linux's parent-death signal fires when the thread that started the child ends.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys

PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def start(module: str, *args: str) -> subprocess.Popen:
    """``python -m module args... <this pid>`` with line-buffered text pipes on stdin/stdout."""
    return subprocess.Popen([sys.executable, "-m", module, *map(str, args), str(os.getpid())],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1,
                            env=os.environ.copy(), process_group=0)


def stop(proc: subprocess.Popen, timeout: float = 2.0) -> None:
    """End of its input: it exits; killed if it has not within ``timeout`` s."""
    if proc.poll() is not None:
        return
    try:
        proc.stdin.close()
    except BrokenPipeError:
        pass
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def become_child(parent: int) -> None:
    """In the child, first: ignore SIGINT, SIGTERM when ``parent`` dies, exit if it is gone."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: the end of stdin still ends it
        pass
    if os.getppid() != parent:  # it died before the prctl: no signal will come
        sys.exit(0)


def quiet_stdout() -> None:
    """After a BrokenPipeError on stdout (the parent went): no second error at exit."""
    os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())

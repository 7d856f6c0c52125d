"""An iterator run in a forked process of its own, ahead of its reader.

``vgd run`` reads and segments a bag's images this way while it fuses, decomposes, models and
writes the sets before: the two halves of a frame's work on two cores. The items cross a
bounded queue (pickled), in their order, so the reader sees exactly what it would have seen in
line. Linux only (fork, and the parent-death signal that takes the process along when its
parent is killed outright).
"""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing
import os
import pickle
import queue
import signal
from collections.abc import Callable, Iterator
from typing import TypeVar

__all__ = ["run_ahead"]

T = TypeVar("T")

#: prctl's option that names the signal a process gets when its parent dies (linux/prctl.h).
_PR_SET_PDEATHSIG = 1


@contextlib.contextmanager
def run_ahead(items: Iterator[T], depth: int, *, name: str) -> Iterator[Iterator[T]]:
    """``items``, produced in a forked process (titled ``name``) up to ``depth`` items ahead.

    An exception of ``items`` is raised in the reader where its item would have come (as its
    text in a RuntimeError when it cannot be pickled). Leaving the block stops the process; what
    it had produced beyond is dropped. The process ignores SIGINT, SIGTERM and SIGHUP (the
    reader's process decides) and dies with its parent.
    """
    context = multiprocessing.get_context("fork")
    results = context.Queue(maxsize=depth)
    stop = context.Event()
    worker = context.Process(
        target=_produce, args=(items, results, stop, os.getpid()), name=name, daemon=True
    )
    worker.start()
    try:
        yield _received(results, worker)
    finally:
        stop.set()
        worker.join(timeout=5)
        if worker.is_alive():
            worker.terminate()
            worker.join()


def _produce(items: Iterator, results, stop, parent: int) -> None:
    # The reader's process handles the signals (the whole process group receives a Ctrl-C)
    # and stops this one; a parent killed outright takes it along (the parent-death signal;
    # the checks of the parent below cover the moment before it is set).
    for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(signum, signal.SIG_IGN)
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)

    def wanted() -> bool:
        return not stop.is_set() and os.getppid() == parent

    try:
        for item in items:
            if not _put(results, wanted, (True, item)):
                break
        else:
            _put(results, wanted, (False, None))
    except BaseException as err:  # raised in the reader, where the item would have come
        _put(results, wanted, (False, _portable(err)))
    finally:
        # The queue's last items reach the reader only while this process lives: it ends when
        # the reader says it took what it wanted (or is gone), and drops the rest.
        while wanted():
            stop.wait(0.5)
        results.cancel_join_thread()


def _portable(err: BaseException) -> BaseException:
    """``err`` if it survives pickling (the queue pickles it), else its text in a RuntimeError:
    an exception lost on the way would leave the reader waiting for the process to end."""
    try:
        pickle.loads(pickle.dumps(err))
    except Exception:
        return RuntimeError(f"the producing process failed: {type(err).__name__}: {err}")
    return err


def _put(results, wanted: Callable[[], bool], entry: tuple) -> bool:
    while wanted():
        try:
            results.put(entry, timeout=0.1)
            return True
        except queue.Full:
            continue
    return False


def _received(results, worker) -> Iterator:
    while True:
        try:
            ok, value = results.get(timeout=1.0)
        except queue.Empty:
            if not worker.is_alive():
                raise RuntimeError(
                    f"process {worker.name!r} ended without a word (exit code {worker.exitcode})"
                ) from None
            continue
        if not ok:
            if value is not None:
                raise value
            return
        yield value

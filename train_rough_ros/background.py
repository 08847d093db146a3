"""One way to run an iterator in a thread ahead of its consumer (reading beside computing).

zstd, numpy's copies and FFTs and the compiled record walk release the GIL, so on two cores a
reader thread keeps the next chunks ready while the consumer works on this one: the offline
pass reads while it filters, ``replay`` publishes on time while it decompresses.

The thread stops when the consumer stops early (the generator is closed), and every running
thread is stopped before the interpreter goes down: a daemon thread that comes back from
native code once finalisation has started is ended by ``pthread_exit``, which aborts the
process when it unwinds through C++ frames ("terminate called without an active
exception").
"""
import atexit
import queue
import threading
from typing import Callable, Iterable, Iterator, Optional

_RUNNING: set = set()           # (stop event, thread) of the threads running


@atexit.register
def _stop_all() -> None:
    for stop, thread in list(_RUNNING):
        stop.set()
        thread.join(timeout=2.0)


def in_background(items: Iterable, depth: int = 2, name: str = 'reader',
                  close: Optional[Callable[[], None]] = None) -> Iterator:
    """Yield what ``items`` yields, produced by a thread up to ``depth`` items ahead.

    An exception in the thread is raised in the consumer; ``close`` runs in the thread when
    it ends (the files it read, say).
    """
    results: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def put(entry) -> bool:
        while not stop.is_set():
            try:
                results.put(entry, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def run() -> None:
        try:
            for item in items:
                if stop.is_set() or not put((True, item)):
                    return
            put(None)
        except BaseException as exc:  # noqa: BLE001 - handed to the consuming thread
            put((False, exc))
        finally:
            if close is not None:
                close()
            _RUNNING.discard(entry)
    thread = threading.Thread(target=run, name=name, daemon=True)
    entry = (stop, thread)
    _RUNNING.add(entry)
    thread.start()
    try:
        while (result := results.get()) is not None:
            ok, value = result
            if not ok:
                raise value
            yield value
    finally:
        stop.set()
        thread.join(timeout=5.0)

"""Run one call in a forked child process while the caller goes on: the bidirectional mode's
backward pass beside its forward pass.

The two passes of :meth:`~umr_pin.retarget.retargeter.Retargeter.run` in ``bidirectional`` mode are
independent (each starts from the first frame of its direction with a fresh solver), and Pinocchio,
coal and ProxSuite hold the GIL, so threads cannot overlap them: a child process can.  ``fork``
gives the child the Retargeter as it is (its models, collision data and correspondence, ~1 GB of
it shared copy-on-write) without pickling it or building it again, which on the G1 takes longer
(robot and correspondence load ~6 s, construction ~2 s) than a 10 s clip's whole pass.  Only the
child's result (the pass's arrays) goes back through a pipe.

Fork is used only where it is safe and useful (:func:`fork_helps`): on Linux, with at least two
CPUs this process may run on, and from a process whose other Python threads, if any, are daemon
threads (a worker thread holding a lock at the fork would leave it held in the child forever; a
daemon helper such as tqdm's monitor, which a Stage I progress bar starts and which sleeps between
its checks, does not run in the child, and the child touches none of its locks).  The child never
imports or calls torch.

While the child runs, both processes cap their BLAS and OpenMP pools at one thread
(``threadpoolctl``): two processes each with numpy's default two OpenBLAS threads on two cores ran
the G1 demo's bidirectional passes at 25 frames/s each instead of 60-70 (``umr-pin demo --mode
bidirectional``: Stage II 11.2-13.2 s against 5.1-5.3 s with the cap).
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import threading
from typing import Any, Callable

from threadpoolctl import threadpool_limits

from umr_pin.errors import ConfigError

__all__ = ["ForkedCall", "fork_helps"]


def _usable_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def fork_helps() -> bool:
    """True when a forked child can run beside this process: Linux, ``fork`` available, at least
    two usable CPUs and no other Python thread but daemon ones."""
    me = threading.current_thread()
    return (sys.platform.startswith("linux") and "fork" in multiprocessing.get_all_start_methods()
            and _usable_cpus() >= 2 and all(t is me or t.daemon for t in threading.enumerate()))


def _child(fn: Callable[[], Any], conn) -> None:
    try:
        with threadpool_limits(1):
            out = (True, fn())
    except BaseException as exc:  # noqa: BLE001 - every failure goes back to the parent
        out = (False, exc)
    try:
        conn.send(out)
    except Exception as exc:  # the result or the exception did not pickle
        conn.send((False, RuntimeError(f"the forked call's {'result' if out[0] else 'exception'} "
                                       f"could not be sent back: {exc!r}")))
    finally:
        conn.close()


class ForkedCall:
    """``fn()`` running in a forked child from construction; :meth:`result` waits for it.

    Args:
        fn: a callable of no argument; it need not pickle (fork copies it), its result must.
        what: a name for error messages (``"the backward pass"``).

    Use as a context manager (or call :meth:`close`): leaving the block before :meth:`result`
    (the caller's own work raised) terminates the child.  Until :meth:`result` or :meth:`close`,
    this process's BLAS and OpenMP pools are capped at one thread.
    """

    def __init__(self, fn: Callable[[], Any], what: str = "the forked call") -> None:
        if "fork" not in multiprocessing.get_all_start_methods():
            raise ConfigError(f"{what}: this platform cannot fork a process; run it in this one "
                              "(Retargeter.run(..., parallel=False))")
        ctx = multiprocessing.get_context("fork")
        self.what = what
        self._limits = threadpool_limits(1)  # the parent's side, while the child runs
        self._recv, send = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(target=_child, args=(fn, send), name=what, daemon=True)
        try:
            self._proc.start()
        except BaseException:
            self._release()
            raise
        finally:
            send.close()  # the child holds the only write end: EOF if it dies

    def _release(self) -> None:
        if self._limits is not None:
            self._limits.restore_original_limits()
            self._limits = None

    def result(self) -> Any:
        """The child's return value; its exception re-raised here; RuntimeError if it died."""
        try:
            ok, value = self._recv.recv()
        except EOFError:
            self._proc.join()
            raise RuntimeError(f"{self.what} (a forked child process) died with exit code "
                               f"{self._proc.exitcode} before returning a result") from None
        finally:
            self._recv.close()
            self._release()
        self._proc.join()
        if not ok:
            raise value
        return value

    def close(self) -> None:
        """Terminate the child if it still runs (a no-op after :meth:`result`)."""
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join()
        if not self._recv.closed:
            self._recv.close()
        self._release()

    def __enter__(self) -> ForkedCall:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

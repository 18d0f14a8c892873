"""ForkedCall: a call in a forked child gives back its result, its exception or its death."""

from __future__ import annotations

import os
import sys
import threading
import time

import numpy as np
import pytest

from umr_pin.errors import InputError
from umr_pin.retarget.forked import ForkedCall, fork_helps

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="fork is used on Linux only")


def test_the_result_comes_from_another_process():
    big = np.arange(300_000, dtype=float)  # larger than a pipe's buffer: the child waits for the read
    with ForkedCall(lambda: (os.getpid(), big * 2)) as child:
        pid, arr = child.result()
    assert pid != os.getpid() and np.array_equal(arr, big * 2)


def test_the_childs_exception_is_raised_in_the_parent():
    def fail():
        raise InputError("clip.bvh: frame 3 is broken")

    with ForkedCall(fail) as child, pytest.raises(InputError, match="frame 3 is broken"):
        child.result()


def test_a_child_that_dies_gives_a_clear_error():
    with ForkedCall(lambda: os._exit(3), "the backward pass") as child, \
            pytest.raises(RuntimeError, match="the backward pass .* exit code 3"):
        child.result()


def test_leaving_the_block_early_terminates_the_child():
    with ForkedCall(lambda: time.sleep(60)) as child:
        proc = child._proc
        assert proc.is_alive()
    assert not proc.is_alive() and proc.exitcode is not None


def test_no_fork_beside_another_python_thread_but_beside_a_daemon_one():
    stop = threading.Event()
    worker = threading.Thread(target=stop.wait)
    helper = threading.Thread(target=stop.wait, daemon=True)  # as tqdm's monitor
    helper.start()
    try:
        assert fork_helps() == (len(os.sched_getaffinity(0)) >= 2)
        worker.start()
        assert not fork_helps()
    finally:
        stop.set()
        for th in (worker, helper):
            if th.is_alive():
                th.join()


def test_no_fork_on_a_platform_without_it(monkeypatch):
    import multiprocessing

    from umr_pin.errors import ConfigError

    monkeypatch.setattr(multiprocessing, "get_all_start_methods", lambda: ["spawn"])
    assert not fork_helps()
    with pytest.raises(ConfigError, match="the backward pass: this platform cannot fork"):
        ForkedCall(lambda: 1, "the backward pass")

"""Local workers: started with Ctrl-C blocked (this process handles it), then warmed up."""

import multiprocessing
import signal
import threading
import time
from concurrent.futures import ProcessPoolExecutor

import pytest

from studies.executor import _sigint_blocked

pytestmark = pytest.mark.skipif(
    not hasattr(signal, "pthread_sigmask"), reason="signal masks are POSIX"
)


def blocked_here():
    return signal.pthread_sigmask(signal.SIG_BLOCK, [])


def test_a_worker_started_for_a_task_does_not_take_a_ctrl_c():
    ctx = multiprocessing.get_context("spawn")  # as the local pool starts its workers
    with ProcessPoolExecutor(1, mp_context=ctx) as pool:
        with _sigint_blocked():
            fut = pool.submit(signal.pthread_sigmask, signal.SIG_BLOCK, [])
        assert signal.SIGINT in fut.result(timeout=120)  # the worker's own mask
    assert signal.SIGINT not in blocked_here()  # and this thread's is restored


def test_a_ctrl_c_while_blocked_is_raised_once_the_mask_is_restored():
    reached = False
    with pytest.raises(KeyboardInterrupt):
        with _sigint_blocked():
            signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)
            time.sleep(0.05)  # held back: nothing is raised here
            reached = True
    assert reached


def test_a_local_worker_imports_the_parquet_writer_before_its_first_task():
    from studies.executor import new_pool

    probe = "'pyarrow.parquet' in __import__('sys').modules"
    with new_pool(multiprocessing.get_context("spawn"), 1) as pool:
        assert pool.submit(eval, probe).result(timeout=120)
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        assert not pool.submit(eval, probe).result(timeout=120)  # not without the warm-up

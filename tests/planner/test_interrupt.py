import signal
import threading

import pytest

from planner.ocp.interrupt import sigint_guard


def _swallowed_sigint():
    """What CasADi does with a Ctrl-C during IPOPT: the KeyboardInterrupt is caught inside."""
    try:
        signal.raise_signal(signal.SIGINT)
    except KeyboardInterrupt:
        pass


def test_a_sigint_swallowed_inside_the_guard_is_raised_on_leaving():
    before = signal.getsignal(signal.SIGINT)
    after = []
    with pytest.raises(KeyboardInterrupt):
        with sigint_guard():
            _swallowed_sigint()
            after.append("the block ran on")
    assert after == ["the block ran on"]
    assert signal.getsignal(signal.SIGINT) is before


def test_no_sigint_no_interrupt_and_errors_pass_unchanged():
    before = signal.getsignal(signal.SIGINT)
    with sigint_guard():
        pass
    with pytest.raises(ValueError, match="genuine"):
        with sigint_guard():
            raise ValueError("genuine")
    assert signal.getsignal(signal.SIGINT) is before


def test_a_sigint_that_reaches_python_propagates_once():
    with pytest.raises(KeyboardInterrupt):
        with sigint_guard():
            signal.raise_signal(signal.SIGINT)
    with sigint_guard():  # nothing left over from it
        pass


def test_outside_the_main_thread_or_with_sigint_ignored_the_guard_does_nothing():
    seen = []

    def in_thread():
        with sigint_guard():
            seen.append(signal.getsignal(signal.SIGINT))

    worker = threading.Thread(target=in_thread)
    worker.start()
    worker.join()
    assert seen == [signal.getsignal(signal.SIGINT)]
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with sigint_guard():
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
            signal.raise_signal(signal.SIGINT)  # ignored: nothing to raise
    finally:
        signal.signal(signal.SIGINT, previous)

"""rgsiam.interrupt.DeferInterrupt: a Ctrl-C waits for the end of the block."""

import os
import signal

import pytest

from rgsiam.interrupt import DeferInterrupt


def test_a_ctrl_c_inside_the_block_is_raised_when_it_ends():
    before = signal.getsignal(signal.SIGINT)  # Python's default, or SIG_IGN in a shell script's background job
    done = []
    with pytest.raises(KeyboardInterrupt):
        with DeferInterrupt():
            os.kill(os.getpid(), signal.SIGINT)
            done.append("the rest of the step")
    assert done == ["the rest of the step"]
    assert signal.getsignal(signal.SIGINT) == (signal.default_int_handler if before is None else before)  # put back


def test_a_collective_that_fails_after_a_ctrl_c_stops_as_interrupted():
    """Under torchrun a rank between steps stops at once; the rank inside the step then sees its all-reduce fail."""
    with pytest.raises(KeyboardInterrupt) as info:
        with DeferInterrupt():
            os.kill(os.getpid(), signal.SIGINT)
            raise RuntimeError("[../third_party/gloo/gloo/transport/tcp/pair.cc:534] Connection closed by peer")
    assert isinstance(info.value.__cause__, RuntimeError)


def test_an_error_without_a_ctrl_c_is_not_disguised():
    with pytest.raises(RuntimeError, match="a real error"):
        with DeferInterrupt():
            raise RuntimeError("a real error")
    with pytest.raises(ValueError):  # nor is another kind of error after a Ctrl-C
        with DeferInterrupt():
            os.kill(os.getpid(), signal.SIGINT)
            raise ValueError("not a collective")


def test_a_handler_not_set_from_python_is_replaced_by_pythons_default(monkeypatch):
    """signal.getsignal gives None for a SIGINT handler installed outside Python: the block must still leave a
    working Ctrl-C behind (Python's default), never its own deferring handler."""
    before = signal.getsignal(signal.SIGINT)
    monkeypatch.setattr(signal, "getsignal", lambda signum: None)
    try:
        with DeferInterrupt():
            pass
        monkeypatch.undo()
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler if before is None else before)


@pytest.mark.parametrize("handler", [signal.SIG_DFL, signal.SIG_IGN])
def test_the_default_and_ignoring_handlers_are_restored_as_they_were(handler):
    # SIG_DFL is 0: a test for truth would put Python's KeyboardInterrupt handler in its place
    before = signal.getsignal(signal.SIGINT)
    try:
        signal.signal(signal.SIGINT, handler)
        with DeferInterrupt():
            pass
        assert signal.getsignal(signal.SIGINT) is handler
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler if before is None else before)


def test_a_second_ctrl_c_interrupts_at_once():
    """A hung step (a collective waiting for a rank that stopped) must stay stoppable: the second Ctrl-C does not
    wait for the end of the block."""
    done = []
    with pytest.raises(KeyboardInterrupt):
        with DeferInterrupt():
            os.kill(os.getpid(), signal.SIGINT)
            os.kill(os.getpid(), signal.SIGINT)
            done.append("the rest of the step")
    assert done == []

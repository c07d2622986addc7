"""rgsiam.interrupt.DeferInterrupt: a Ctrl-C waits for the end of the block."""

import os
import signal

import pytest

from rgsiam.interrupt import DeferInterrupt


def test_a_ctrl_c_inside_the_block_is_raised_when_it_ends():
    before = signal.getsignal(signal.SIGINT)  # Python's default, or SIG_IGN under nohup
    done = []
    with pytest.raises(KeyboardInterrupt):
        with DeferInterrupt():
            os.kill(os.getpid(), signal.SIGINT)
            done.append("the rest of the step")
    assert done == ["the rest of the step"]
    assert signal.getsignal(signal.SIGINT) == (before or signal.default_int_handler)  # the handler is put back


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

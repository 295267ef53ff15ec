"""The CLI's signal handler raises KeyboardInterrupt where the main thread is, except inside
deferred(), where it is raised as the outermost section ends (radcal.workers starts and stops its
workers in one: a worker cut short in its start-up printed a traceback after the command's line)."""

from __future__ import annotations

import signal

import pytest

from radcal import interrupts


@pytest.fixture
def handler():
    previous = signal.signal(signal.SIGTERM, interrupts.on_signal)
    interrupts.SIGNALLED.clear()
    yield
    signal.signal(signal.SIGTERM, previous)
    interrupts.SIGNALLED.clear()


def test_a_signal_outside_a_section_interrupts_at_once(handler):
    with pytest.raises(KeyboardInterrupt):
        signal.raise_signal(signal.SIGTERM)
    assert interrupts.SIGNALLED == [signal.SIGTERM]


def test_a_signal_inside_nested_sections_is_raised_as_the_outermost_ends(handler):
    reached = []
    with pytest.raises(KeyboardInterrupt):
        with interrupts.deferred():
            with interrupts.deferred():
                signal.raise_signal(signal.SIGTERM)
                reached.append("inner")
            reached.append("outer")  # the inner section's end does not raise
    assert reached == ["inner", "outer"]


def test_a_section_without_a_signal_ends_quietly_and_an_earlier_one_is_not_raised_again(handler):
    with pytest.raises(KeyboardInterrupt):
        signal.raise_signal(signal.SIGTERM)
    with interrupts.deferred():
        pass  # the signal came before the section: raise_if_interrupted's to raise, not this
    with pytest.raises(KeyboardInterrupt):
        interrupts.raise_if_interrupted()


def test_an_error_inside_a_section_is_raised_as_it_is(handler):
    with pytest.raises(ValueError, match="mine"):
        with interrupts.deferred():
            signal.raise_signal(signal.SIGTERM)
            raise ValueError("mine")

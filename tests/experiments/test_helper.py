"""wmrlab.experiments.processes.helper: one protocol and one lifecycle for every helper process.

A small service (written into a temporary folder, found through PYTHONPATH) stands in for the
render, video and figure services: answers in order with events before them, errors raised in
the caller, shared memory both ways, a helper that dies is an error and not a hang, the pool
and the stop, the switches.
"""

from __future__ import annotations

import os
import textwrap

import numpy as np
import pytest

from wmrlab.experiments.processes import helper

pytestmark = pytest.mark.skipif(os.name != "posix", reason="helper processes are POSIX-only")

SERVICE = textwrap.dedent(
    """
    import os

    from wmrlab.experiments.processes import helper


    class EchoService:
        def __init__(self, emit):
            self.emit = emit
            self.slots = None

        def warm_up(self):
            pass

        def op_echo(self, value, events=0):
            for i in range(events):
                self.emit((value, i))
            return value

        def op_fail(self, text):
            raise ValueError(text)

        def op_slots(self, shape, count, fd):
            try:
                self.slots = helper.FrameSlots(fd, shape, count)
            finally:
                os.close(fd)

        def op_double(self, slot):
            view = self.slots.view(slot)
            view *= 2
            return int(view.sum())

        def op_exit(self):
            os._exit(3)
    """
)


@pytest.fixture
def echo(tmp_path, monkeypatch):
    (tmp_path / "echo_service.py").write_text(SERVICE)
    monkeypatch.setenv("PYTHONPATH", f"{tmp_path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    monkeypatch.setitem(helper.SERVICES, "echo", "echo_service:EchoService")
    monkeypatch.delenv(helper.SWITCH_OFF, raising=False)
    monkeypatch.delenv(helper.IN_HELPER, raising=False)
    yield
    helper.stop("echo")


def test_answers_come_in_order_with_their_events_first(echo):
    h = helper.take("echo")
    events = []
    h.on_event = events.append
    for i in range(5):  # sent ahead of their answers
        h.request("echo", {"i": i}, i)
    assert [h.answer() for _ in range(5)] == [{"i": i} for i in range(5)]
    assert events == [({"i": i}, j) for i in range(5) for j in range(i)]
    assert h.clean


def test_an_error_of_the_service_is_raised_in_the_caller_and_the_helper_serves_on(echo):
    h = helper.take("echo")
    h.request("fail", "bad frame")
    with pytest.raises(ValueError, match="bad frame"):
        h.answer()
    h.request("echo", 7)
    assert h.answer() == 7


def test_images_go_both_ways_through_shared_memory(echo):
    h = helper.take("echo")
    slots, fd = helper.FrameSlots.create((4, 6), 2)
    try:
        h.request("slots", (4, 6), 2, fd=fd)
    finally:
        os.close(fd)
    h.answer()
    slots.view(1)[...] = np.arange(24, dtype=np.uint8).reshape(4, 6)
    h.request("double", 1)
    assert h.answer() == 2 * sum(range(24))
    np.testing.assert_array_equal(slots.view(1), 2 * np.arange(24).reshape(4, 6))
    assert not slots.view(0).any()
    slots.close()


def test_a_helper_that_dies_is_an_error_not_a_hang(echo):
    h = helper.take("echo")
    h.request("exit")
    with pytest.raises(helper.HelperGone, match="echo process ended"):
        h.answer()
    with pytest.raises(helper.HelperGone):
        for _ in range(100):  # the socket's buffer may take a few before the send fails
            h.request("echo", b"x" * 100_000)
    h.kill()
    assert not h.alive()


def test_the_pool_keeps_one_for_the_next_session_and_stop_ends_them_all(echo):
    helper.start("echo")
    ahead = helper.idle("echo")
    assert ahead is not None and ahead.alive()
    helper.start("echo")  # one is idle already: no second
    assert helper.take("echo") is ahead and helper.idle("echo") is None
    helper.give_back(ahead)
    assert helper.idle("echo") is ahead
    busy = helper.take("echo")
    other = helper.take("echo")  # none idle: a new one
    assert busy is ahead and other is not ahead
    other.request("echo", 1)  # unanswered: not fit for another session
    helper.give_back(other)
    assert not other.alive() and helper.idle("echo") is None
    helper.stop()
    assert not busy.alive()


def test_a_switched_off_kind_or_a_helper_starts_none(echo, monkeypatch):
    monkeypatch.setenv(helper.SWITCH_OFF, "video,echo")
    assert not helper.enabled("echo") and helper.take("echo") is None
    assert helper.enabled("fast-exit")
    monkeypatch.setenv(helper.SWITCH_OFF, "")
    monkeypatch.setenv(helper.IN_HELPER, "render")
    assert helper.take("echo") is None
    helper.start("echo")
    assert helper.idle("echo") is None


def test_every_kind_names_a_service_with_a_warm_up():
    import importlib

    for kind, path in helper.SERVICES.items():
        module, name = path.split(":")
        service = getattr(importlib.import_module(module), name)
        assert callable(service.warm_up), kind
        assert kind in helper.MECHANISMS


def test_a_cluster_with_no_free_core_renders_in_its_workers(monkeypatch):
    """As many local workers as cores: the workers' camera runs get no render helper (it only
    pays on a free core); fewer workers, or the policy switched off, keep it; a user's own
    switches are kept either way."""
    from wmrlab.experiments.studies.cluster import worker_env

    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    monkeypatch.delenv(helper.SWITCH_OFF, raising=False)
    assert worker_env(2) == {helper.SWITCH_OFF: "render"}
    assert worker_env(3) == {helper.SWITCH_OFF: "render"}
    assert worker_env(1) == {}
    monkeypatch.setenv(helper.SWITCH_OFF, "spill")
    assert worker_env(2) == {helper.SWITCH_OFF: "spill,render"}
    monkeypatch.setenv(helper.SWITCH_OFF, "busy-render-off")
    assert worker_env(2) == {}

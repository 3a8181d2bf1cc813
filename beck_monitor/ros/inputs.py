"""The node's input thread: its high-rate subscriptions taken from a wait set of their own.

rclpy's executors rebuild their wait set in Python on every wait, over every entity of the node
(the parameter services, the timers, the QoS-event handlers, the service): about 0.4 ms of a
core per wait on the machines of doc/benchmarks.md, so at 1 kHz of thrust the executor alone
took half a core and queued a payload behind its own waits. These subscriptions belong to a
callback group no executor serves (``unserved()``); ``InputThread`` waits on them alone and
calls their callbacks, which the node guards with the same lock as its executor callbacks, so
the core still has one owner at a time. (rclpy's EventsExecutor would avoid the rebuild too,
but the Jazzy one cannot call a callback that takes the message info, and thrust loss is
counted from it.)
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from contextlib import ExitStack
import threading
from typing import Any

from rclpy.callback_groups import CallbackGroup
from rclpy.guard_condition import GuardCondition
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.subscription import Subscription

# A stop that comes while nothing arrives is seen within this time even if the wake-up is lost
# (a context shut down under the wait).
_WAIT_NS = 200_000_000


class _Unserved(CallbackGroup):
    """A callback group no executor takes anything from (``Executor.can_execute`` is false)."""

    def can_execute(self, entity: Any) -> bool:
        return False

    def beginning_execution(self, entity: Any) -> bool:
        return False

    def ending_execution(self, entity: Any) -> None:
        pass


def unserved() -> CallbackGroup:
    """A new callback group for the subscriptions an ``InputThread`` takes."""
    return _Unserved()


class InputThread:
    """Waits on ``subscriptions`` (each created in an ``unserved()`` group) and calls each
    one's callback with what ``take_message`` gave (message and info, or the raw bytes and
    info), in order of the subscriptions when several are ready.

    ``wants_info[i]`` says whether the i-th callback takes the message info too. ``due``, if
    given, says in how many seconds ``on_due`` is to be called (None: nothing due); it is
    asked before and after every wait, and ``wake`` makes the thread ask again. Exceptions
    are the callbacks' to handle; an error of the wait itself (the context shut down) ends
    the thread, and ``failed`` keeps it.
    """

    def __init__(
        self,
        context: Any,
        subscriptions: Sequence[Subscription],
        wants_info: Sequence[bool],
        name: str = 'beck_monitor inputs',
        due: Callable[[], float | None] | None = None,
        on_due: Callable[[], Any] | None = None,
    ) -> None:
        self._context = context
        self._due = due
        self._on_due = on_due
        self._subscriptions = list(subscriptions)
        self._wants_info = list(wants_info)
        self._stop = threading.Event()
        self._wake = GuardCondition(None, None, context=context)
        self.failed: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        # A context shut down under the thread (rclpy.shutdown before destroy_node) ends it.
        context.on_shutdown(self.wake)

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        """Stop taking messages and wait (up to ``timeout`` s) for a callback in progress to
        end."""
        self._stop.set()
        self.wake()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout)
        if not self._thread.is_alive():
            try:
                self._wake.destroy()
            except Exception:  # noqa: B902 - already gone with its context
                pass

    def wake(self) -> None:
        """Make the thread ask ``due`` again now."""
        try:
            self._wake.trigger()
        except Exception:  # noqa: B902 - the context is gone; the wait's timeout ends it
            pass

    def _run(self) -> None:
        try:
            with ExitStack() as stack:
                # Held for the thread's life: the handles stay valid under the wait.
                for sub in self._subscriptions:
                    stack.enter_context(sub.handle)
                stack.enter_context(self._wake.handle)
                stack.enter_context(self._context.handle)
                self._loop()
        except BaseException as error:  # noqa: B902 - recorded; the node reports a dead input
            if not self._stop.is_set() and self._context.ok():
                # Without its traceback, which would hold the thread's frames and wait set.
                self.failed = error.with_traceback(None)

    def _loop(self) -> None:
        wait_set = _rclpy.WaitSet(len(self._subscriptions), 1, 0, 0, 0, 0, self._context.handle)
        entries: list[tuple[Any, Any, Subscription, Callable[..., Any], bool]] = [
            (sub.handle.pointer, sub.handle, sub, sub.callback, wants)
            for sub, wants in zip(self._subscriptions, self._wants_info)
        ]
        wake = self._wake.handle
        while not self._stop.is_set():
            wait_set.clear_entities()
            for _, handle, _, _, _ in entries:
                wait_set.add_subscription(handle)
            wait_set.add_guard_condition(wake)
            timeout = _WAIT_NS
            due = None if self._due is None else self._due()
            if due is not None:
                timeout = max(0, min(timeout, int(due * 1e9)))
            wait_set.wait(timeout)
            if self._stop.is_set() or not self._context.ok():
                return
            ready = wait_set.get_ready_entities('subscription')
            for pointer, handle, sub, callback, wants in entries:
                if pointer in ready:
                    taken = handle.take_message(sub.msg_type, sub.raw)
                    if taken is not None:
                        if wants:
                            callback(*taken)
                        else:
                            callback(taken[0])
            if self._due is not None and self._on_due is not None:
                due = self._due()
                if due is not None and due <= 0.0:
                    self._on_due()

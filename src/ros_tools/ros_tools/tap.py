"""Raw subscriptions taken on a thread of their own, outside the node's executor.

The recorder receives every message of the graph, and rclpy's single-threaded executor costs
about half a millisecond of CPU per message on these machines: each wake rebuilds its wait set
from every entity of the node in Python, and runs one callback per wake. The events executor is
cheaper but delivers no message info, and the bag keeps each message's publish time. A tap keeps
one wait set of its subscriptions only (plus a guard condition to wake it), waits in C with the
GIL released, and takes everything queued on a ready subscription before it waits again.

With `gather_s`, a wake first waits that long and then takes what every subscription has queued:
a reader of a busy graph that need not answer at once (the live view) takes its messages a
batch at a time, instead of one wake of its thread per message.

Each subscription's QoS events (message lost, incompatible QoS) are waited on by the tap too:
as waitables of the node they would wake its executor at every message (Fast DDS signals a
reader's events and its data on one condition), and that executor's Python scan of a wake cost
more than the message itself.
"""
from __future__ import annotations

import threading
import time
from typing import Callable

from rclpy.event_handler import QoSSubscriptionEventType, UnsupportedEventTypeError
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, qos_policy_name_from_kind
from rclpy.type_support import check_is_valid_msg_type

# on_message(topic, cdr bytes, message info: a dict with source_timestamp / received_timestamp [ns])
OnMessage = Callable[[str, bytes, dict], None]
# on_lost(topic, rmw_message_lost_status_t: total_count, total_count_change)
OnLost = Callable[[str, object], None]


class RawTap:
    """Subscriptions (raw CDR, with message info) served by a thread; `on_message` runs on it."""

    def __init__(self, node: Node, on_message: OnMessage, gather_s: float = 0.0):
        self._node = node
        self._on_message = on_message
        self._gather_s = gather_s
        # (topic, message class, rcl handle, [(rcl event, callback(status))])
        self._subs: list[tuple[str, type, object, list]] = []
        self._gone: list[tuple[str, type, object, list]] = []   # unsubscribed, to destroy
        self._changed = threading.Lock()
        self._wake = _rclpy.GuardCondition(node.context.handle)
        self._stop = False
        self.error: BaseException | None = None
        # when the last wait began that ended with no subscription ready (a poke woke it):
        # every queue was empty at its end, so all that was queued before that start has been
        # taken and handed on. (A wait that has merely begun proves nothing: it returns at once
        # when a subscription got data while the thread handled the previous batch.)
        self.empty_wake_since: float | None = None
        self._thread = threading.Thread(target=self._run, name=f"{node.get_name()}-tap",
                                        daemon=True)
        self._thread.start()

    def subscribe(self, topic: str, msg_type: type, qos: QoSProfile,
                  on_lost: OnLost | None = None):
        """Subscribe to `topic` (raw). Returns the rcl subscription (`get_publisher_count()`).
        `on_lost` hears of samples DDS lost before they reached this reader; a publisher whose
        QoS cannot match is warned about, as rclpy's default handler does."""
        check_is_valid_msg_type(msg_type)   # also loads its type support
        with self._node.handle:
            handle = _rclpy.Subscription(self._node.handle, msg_type, topic,
                                         qos.get_c_qos_profile())
        logger = self._node.get_logger()

        def incompatible(status) -> None:
            logger.warn(f"New publisher discovered on topic '{topic}', offering incompatible "
                        f"QoS. No messages will be received from it. Last incompatible policy: "
                        f"{qos_policy_name_from_kind(status.last_policy_kind)}")

        events = []
        wanted = [(QoSSubscriptionEventType.RCL_SUBSCRIPTION_REQUESTED_INCOMPATIBLE_QOS,
                   incompatible)]
        if on_lost is not None:
            wanted.append((QoSSubscriptionEventType.RCL_SUBSCRIPTION_MESSAGE_LOST,
                           lambda status: on_lost(topic, status)))
        for kind, callback in wanted:
            try:
                with handle:
                    events.append((_rclpy.EventHandle(handle, kind), callback))
            except UnsupportedEventTypeError:
                pass
        with self._changed:
            self._subs = self._subs + [(topic, msg_type, handle, events)]
        self._wake.trigger_guard_condition()
        return handle

    def unsubscribe(self, handle) -> None:
        """Stop taking from `handle` (as `subscribe` returned it) and destroy it: on the tap's
        thread, which may be waiting on it now."""
        with self._changed:
            self._gone += [s for s in self._subs if s[2] is handle]
            self._subs = [s for s in self._subs if s[2] is not handle]
        self._wake.trigger_guard_condition()

    @staticmethod
    def _destroy(subs) -> None:
        for _, _, handle, events in subs:
            for ev, _ in events:
                ev.destroy_when_not_in_use()
            handle.destroy_when_not_in_use()

    def poke(self) -> None:
        """Wake the thread: it takes what is queued, and a wake that finds nothing queued sets
        `empty_wake_since`."""
        self._wake.trigger_guard_condition()

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop the thread, after the message it is handling: no callback comes after this."""
        self._stop = True
        self._wake.trigger_guard_condition()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout_s)

    def close(self, timeout_s: float = 2.0) -> None:
        """Stop the thread and destroy the subscriptions."""
        self.stop(timeout_s)
        with self._changed:
            subs, self._subs, gone, self._gone = self._subs, [], self._gone, []
        if not self._thread.is_alive():
            # the events the thread had not looked at yet (it looks at a wake without data and
            # every 64th): a loss reported near the end is still heard
            for _, _, _, events in subs:
                for ev, callback in events:
                    try:
                        with ev:
                            status = ev.take_event()
                    except Exception:   # noqa: BLE001 (an event that has none pending)
                        continue
                    if status is not None:
                        callback(status)
        self._destroy(subs + gone)

    def _run(self) -> None:
        ctx = self._node.context.handle
        subs: list = []
        ws = None
        wakes = 0
        try:
            while not self._stop:
                if ws is None or subs is not self._subs:
                    with self._changed:
                        subs, gone, self._gone = self._subs, self._gone, []
                    self._destroy(gone)    # in no wait set any more
                    ws = _rclpy.WaitSet(len(subs), 1, 0, 0, 0, sum(len(s[3]) for s in subs), ctx)
                ws.clear_entities()
                slots = []
                for _, _, handle, events in subs:
                    ws.add_subscription(handle)
                    for ev, callback in events:
                        slots.append((ws.add_event(ev), ev, callback))
                ws.add_guard_condition(self._wake)
                began = time.monotonic()
                ws.wait(-1)   # rcl_wait, GIL released
                if self._stop:
                    return
                ready = set(ws.get_ready_entities("subscription"))
                if not ready:
                    self.empty_wake_since = began
                wakes += 1
                if not ready or wakes % 64 == 0:
                    # events are rare and stay pending until taken: look at them on a wake
                    # without data, and every 64th, not at every message
                    for index, ev, callback in slots:
                        if ws.is_ready("event", index):
                            with ev:
                                status = ev.take_event()
                            if status is not None:
                                callback(status)
                if ready and self._gather_s > 0:
                    # let more arrive, then take from every subscription
                    time.sleep(self._gather_s)
                    ready = {handle.pointer for _, _, handle, _ in subs}
                for topic, cls, handle, _ in subs:
                    if handle.pointer not in ready:
                        continue
                    while not self._stop:
                        with handle:
                            got = handle.take_message(cls, True)
                        if got is None:
                            break
                        self._on_message(topic, got[0], got[1])
        except BaseException as exc:   # noqa: BLE001 (kept for the node to report)
            self.error = exc

"""The process of a node: :func:`run` is the common ``main`` (start-up
errors become one line on stderr and exit code 2, Ctrl-C and
``ros2 lifecycle``-free shutdown exit 0, and on every way out it calls the
node's ``close``); :class:`ZeroOnExit` is the velocity publisher whose last
message is zero, sent from ``close`` and, through :func:`before_shutdown`,
before a shutdown of the node's context.
"""
from __future__ import annotations

import sys
from typing import Any, Callable

from cbf_filter.nodes.params import StartupError

__all__ = ['ZeroOnExit', 'before_shutdown', 'run']


def run(make_node: Callable[[], Any], name: str, args=None) -> int:
    """Init rclpy, build the node, spin; one-line errors, clean exit on Ctrl-C.

    SIGINT/SIGTERM only set a flag: rclpy's own handler raises
    KeyboardInterrupt wherever the main thread is, which inside a message
    conversion surfaces as a RuntimeError trace instead of a clean exit."""
    import signal

    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(True))
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = executor = None
    code = 0
    try:
        node = make_node()
        # The process's executor thread (this one) under SCHED_FIFO when the node
        # asks for it: only here, where the node is the process, never for a
        # node built inside another program (a test, an embedding).
        from cbf_filter.nodes.realtime import set_thread_priority
        if node.has_parameter('thread_priority'):
            set_thread_priority(node.get_parameter('thread_priority').value, node.get_logger())
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except StartupError as exc:
        print(f'[{name}] error: {exc}', file=sys.stderr, flush=True)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            try:
                getattr(node, 'close', lambda: None)()
            except Exception:  # shutting down: nothing left to report to
                pass
            node.destroy_node()
        if executor is not None:
            # Its guard conditions go before the context does: left to the
            # executor's __del__ at exit, after rclpy.shutdown(), they raise
            # InvalidHandle, printed as an ignored exception's traceback in the log.
            executor.shutdown(timeout_sec=1.0)  # bounded: the process is on its way out
        if rclpy.ok():
            rclpy.shutdown()
    return code


def before_shutdown(context, fn: Callable[[], None]) -> None:
    """Call ``fn`` when ``context`` is shut down from Python (``rclpy.shutdown()``
    or ``try_shutdown()``, from any thread), *before* it goes down: rclpy's own
    ``Context.on_shutdown`` callbacks run after it, when nothing can be
    published any more. ``fn`` must be idempotent; its errors are dropped."""
    for name in ('shutdown', 'try_shutdown'):
        def wrapped(*args, _original=getattr(context, name), **kwargs):
            try:
                fn()
            except Exception:  # the shutdown itself must go on
                pass
            return _original(*args, **kwargs)
        setattr(context, name, wrapped)


class ZeroOnExit:
    """A velocity command publisher whose last message is zero.

    ``publish`` forwards until :meth:`stop`, which publishes zero velocity
    ``repeats`` times (best effort: some subscriber may have missed one) and
    waits up to ``ack_timeout`` for every reliable subscriber to acknowledge
    it. The log line names the subscribers matched and whether the
    middleware confirmed delivery; an unconfirmed delivery is not a lost one
    (measured here with a spinning subscriber and a 2 s wait: Fast DDS
    confirmed 3 of 11 exits in 0.01 s and the other 8 not within 2 s, while
    the subscriber received every zero in each of the 5 runs that counted).
    ``stop`` runs on every exit the process controls: from
    :func:`run` (SIGINT, SIGTERM, an uncaught error; through the node's
    ``close``) and before a shutdown of the node's context
    (:func:`before_shutdown`). ``n`` (joints) may be set later; None: nothing
    to send.

    Each zero is valid until its publication (its expiry, ``command_msgs``):
    a forward command controller executes it at once; command_watchdog does
    not forward a command that arrives expired and, with acceleration
    limits, brakes from the last one it forwarded instead."""

    def __init__(self, node, topic: str, n: int | None, depth: int = 10,
                 repeats: int = 3, ack_timeout: float = 0.5) -> None:
        import threading

        from std_msgs.msg import Float64MultiArray
        self.node, self.n, self.repeats, self.ack_timeout = node, n, repeats, ack_timeout
        self.pub = node.create_publisher(Float64MultiArray, topic, depth)
        self._lock = threading.Lock()  # a tick in another thread must not publish after zero
        self.stopped = False
        before_shutdown(node.context, self.stop)

    def __getattr__(self, name: str):  # the rest of the Publisher interface
        if name == 'pub':
            raise AttributeError(name)
        return getattr(self.pub, name)

    def publish(self, msg) -> None:
        with self._lock:
            if not self.stopped:
                self.pub.publish(msg)

    def stop(self) -> None:
        import time

        from rclpy.duration import Duration
        with self._lock:
            if self.stopped:
                return
            self.stopped = True
            if not self.n:
                return
            log = self.node.get_logger()
            try:
                from cbf_filter.nodes.command_msgs import velocity_command
                for k in range(self.repeats):
                    if k:
                        time.sleep(0.01)
                    now = self.node.get_clock().now().nanoseconds
                    self.pub.publish(velocity_command([0.0] * self.n, now))
                t0 = time.monotonic()
                acked = self.pub.wait_for_all_acked(Duration(seconds=self.ack_timeout))
                took, subs = time.monotonic() - t0, self.pub.get_subscription_count()
            except Exception as exc:  # e.g. the context is already gone (rcl-level shutdown)
                log.error(f'exiting: could not publish zero velocity on {self.pub.topic_name}: '
                          f'{exc}')
                return
            log.warning(f'exiting: zero velocity published {self.repeats} times on '
                        f'{self.pub.topic_name} to {subs} subscriber(s) ('
                        + (f'delivery confirmed by the middleware in {took:.2f} s)' if acked
                           else f'delivery not confirmed by the middleware within '
                           f'{self.ack_timeout:g} s, which does not mean lost)'))

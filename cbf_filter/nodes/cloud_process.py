"""filter_node's cloud input in a child process (``cloud_preprocess: process``).

The thread of :mod:`.cloud_input` shares the filter's GIL: at 640×480 and
30 Hz its Python between the numpy calls delays the tick's start (docs/perception.md).
Here a child process (``multiprocessing``, spawn) does all of the cloud's work:

* it subscribes to the cloud topic itself, with its own rclpy context and
  node (``<filter>_cloud``), so the multi-megabyte message never enters the
  filter process;
* the filter forwards the joint states it accepts (stamp, q: a few dozen
  bytes each) over a pipe, from a sender thread, so a stalled child can never
  block the executor (the queue drops its oldest entries instead);
* the child runs the same :class:`~.cloud_input.CloudInput` (mailbox, worker,
  :class:`~cbf_filter.core.distance.cloud_monitor.CloudMonitor`) and sends back, per
  handled cloud, only the :class:`~cbf_filter.core.distance.cloud_monitor.CompactCloud`
  (the kept voxels: tens of kilobytes), the newest refusal and the counts;
  every 0.1 s a heartbeat carries the counts;
* a receiver thread in the filter builds the clearance structure over the
  voxels (:meth:`CloudMonitor.snapshot_of`, the code the thread mode runs on
  the same arrays: the replay's snapshot is the same) and swaps it in.

The child dies with the filter: it reads the pipe, and end of file (the
filter exited in any way, SIGKILL included: the kernel closes the pipe) ends
it; it also checks that its parent is still the one that started it, and
ignores SIGINT (the filter stops it). :meth:`CloudProcess.close` stops it
(pipe, then SIGTERM, then SIGKILL).

When the child dies the cloud input is ``stale`` at once with the one-line
reason (the filter commands zero, as for any stale cloud, and does not restart
it: a child that died once is not trusted silently). A child that stalls
sends no heartbeat: its newest cloud ages into ``stale`` after
``cloud_timeout`` and the reason says how long the process has been silent.
"""
from __future__ import annotations

import math
import multiprocessing as mp
import os
import signal
import threading
import time
from collections import deque

import numpy as np

from cbf_filter.core.obstacles.cloud.arm import ArmBodies
from cbf_filter.core.distance.cloud_monitor import CloudMonitor, CloudSettings, CompactCloud
from cbf_filter.nodes.cloud_input import CloudView, lower_priority

#: s between the child's heartbeats; silent 5 heartbeats: reported.
HEARTBEAT = 0.1
SILENT = 5 * HEARTBEAT


class CloudProcess(CloudView):
    """The cloud input as a child process; what the tick reads is :class:`CloudView`'s.

    Args: as :class:`~.cloud_input.CloudInput` (``node``: the filter node;
    ``topic``: the resolved cloud topic, subscribed by the child).
    """

    def __init__(self, node, topic: str, settings: CloudSettings, bodies: ArmBodies,
                 max_bytes: int, best_effort: bool = False) -> None:
        self.node, self.topic_name = node, topic
        self.monitor = CloudMonitor(bodies, settings)  # the mirror of the child's
        self.overwritten, self.last_reason, self.handle_ms = 0, '', math.nan
        self.failed = ''  # one line once the child is gone
        self.heard: float | None = None  # monotonic s of the child's newest message
        self._closing = False
        self._out: deque = deque(maxlen=256)  # to the child: ('q', stamp, q) | ('stop',)
        self._cv = threading.Condition()
        ctx = mp.get_context('spawn')
        self._conn, child_conn = ctx.Pipe(duplex=True)
        spec = {'topic': topic, 'settings': settings, 'bodies': bodies,
                'max_bytes': int(max_bytes), 'best_effort': bool(best_effort),
                'name': f'{node.get_name()}_cloud', 'namespace': node.get_namespace(),
                'parent': os.getpid(),
                # the child's clock judges the cloud stamps: the filter's (sim time too)
                'use_sim_time': bool(node.get_parameter('use_sim_time').value)}
        self.proc = ctx.Process(target=child_main, args=(child_conn, spec), daemon=True,
                                name=f'{node.get_name()}_cloud')
        # started from a thread at normal scheduling: a child forked from an
        # executor under SCHED_FIFO would boot (imports: seconds) above the tick
        starter = threading.Thread(target=self._start, args=(child_conn,), daemon=True)
        starter.start()
        starter.join()
        self._sender = threading.Thread(target=self._send_loop, name='cloud_send', daemon=True)
        self._receiver = threading.Thread(target=self._recv_loop, name='cloud_recv', daemon=True)
        self._sender.start()
        self._receiver.start()

    def _start(self, child_conn) -> None:
        lower_priority()
        try:
            self.proc.start()
        except Exception as exc:  # (pickling the bodies, no fork): the receiver reports it
            self.failed = f'cloud preprocessing process did not start: {type(exc).__name__}: {exc}'
        finally:
            child_conn.close()  # only the child holds its end: its death is our end of file

    # ------------------------------------------------------------ executor side
    def add_joint_state(self, stamp: float, q: np.ndarray) -> None:
        """Queue a joint state for the child (never blocks on the pipe)."""
        with self._cv:
            self._out.append(('q', float(stamp), np.array(q, dtype=float)))
            self._cv.notify()

    def gate(self, now: float):
        """:meth:`CloudView.gate`, ``stale`` with the reason once the child is
        gone, and the child's silence named when the cloud is not fresh."""
        if self.failed:
            return 'stale', self.failed, None
        state, why, snap = super().gate(now)
        silent = time.monotonic() - self.heard if self.heard is not None else 0.0
        if state == 'stale' and silent > SILENT:
            why = f'{why}; preprocessing process silent for {silent:.1f} s'
        return state, why, snap

    def values(self, now: float) -> dict:
        out = super().values(now)
        out['cloud_preprocess'] = 'process' + (f' (pid {self.proc.pid})' if self.proc.pid else '')
        return out

    def close(self) -> None:
        """Stop the child: ask over the pipe, then SIGTERM, then SIGKILL."""
        self._closing = True
        with self._cv:
            self._out.append(('stop',))
            self._cv.notify()
        self.proc.join(3.0)
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join(1.0)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join(1.0)
        with self._cv:
            self._cv.notify()
        self._conn.close()

    # ------------------------------------------------------------ filter threads
    def _send_loop(self) -> None:
        lower_priority()
        while True:
            with self._cv:
                while not self._out and not self._closing:
                    self._cv.wait()
                if not self._out:
                    return
                item = self._out.popleft()
            try:
                self._conn.send(item)
            except (OSError, ValueError):  # the child is gone (the receiver says so)
                return
            if item[0] == 'stop':
                return

    def _recv_loop(self) -> None:
        lower_priority()
        while True:
            try:
                msg = self._conn.recv()
            except (EOFError, OSError, ValueError):
                break
            self.heard = time.monotonic()
            if msg[0] == 'error':
                self.failed = f'cloud preprocessing process failed: {msg[1]}'
                break
            compact, refused, counts, self.overwritten, self.last_reason, self.handle_ms = msg[1:]
            try:
                snap = None if compact is None else self.monitor.snapshot_of(compact)
            except Exception as exc:  # a bad snapshot must not end the receiver
                snap, refused = None, (math.nan, f'cloud snapshot failed: {exc}', 'invalid')
            self.monitor.adopt(snap, refused, counts)
        if self._closing:
            return
        if self.proc.pid is not None:
            self.proc.join(1.0)
        code = self.proc.exitcode
        self.failed = self.failed or (f'cloud preprocessing process (pid {self.proc.pid}) exited '
                                      f'with code {code}: no new cloud')
        self.node.get_logger().error(f'{self.failed}; commanding zero velocity (restart the node)')


# ---------------------------------------------------------------- the child
class _SendingMonitor(CloudMonitor):
    """The child's monitor: keeps each accepted cloud's voxels for the report
    instead of building the clearance structure (the filter builds it)."""

    pending: CompactCloud | None = None

    def make_snapshot(self, compact: CompactCloud) -> None:
        self.pending = compact
        return None


def child_main(conn, spec: dict) -> None:
    """The child process (spawn target): subscribe, preprocess, report; exit
    on ``('stop',)``, on the pipe's end of file, or when the parent changes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    lower_priority()
    lock = threading.Lock()
    try:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        from cbf_filter.nodes.cloud_input import CloudInput
        ctx = rclpy.Context()
        rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
        from rclpy.parameter import Parameter
        node = rclpy.create_node(spec['name'], namespace=spec['namespace'], context=ctx,
                                 start_parameter_services=False, parameter_overrides=[
                                     Parameter('use_sim_time', value=spec['use_sim_time'])])
        monitor = _SendingMonitor(spec['bodies'], spec['settings'])
        holder: list = []

        def report(compact: CompactCloud | None) -> None:
            inp = holder[0]
            with lock:  # one message at a time, its values read together
                conn.send(('status', compact, monitor.refused, dict(monitor.counts),
                           inp.overwritten, inp.last_reason, inp.handle_ms))

        def on_handled(reason: str | None) -> None:
            if reason is None or not reason.startswith('dropped'):  # drops: in the heartbeat
                compact, monitor.pending = monitor.pending, None
                report(compact if reason is None else None)

        holder.append(CloudInput(node, spec['topic'], spec['settings'], spec['bodies'],
                                 spec['max_bytes'], spec['best_effort'], monitor=monitor,
                                 on_handled=on_handled))
    except Exception as exc:  # one line to the filter, then out
        with lock:
            conn.send(('error', f'{type(exc).__name__}: {exc}'))
        os._exit(1)
    stop = threading.Event()
    threading.Thread(target=_child_reader, args=(conn, holder[0], stop), daemon=True).start()
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    nxt = 0.0
    while not stop.is_set():
        if os.getppid() != spec['parent']:
            os._exit(0)  # the filter is gone (its pipe's end of file does the same)
        ex.spin_once(timeout_sec=HEARTBEAT / 2)
        if time.monotonic() >= nxt:
            nxt = time.monotonic() + HEARTBEAT
            try:
                report(None)
            except (OSError, ValueError):
                os._exit(0)
    holder[0].close()
    ex.shutdown()
    node.destroy_node()
    rclpy.shutdown(context=ctx)


def _child_reader(conn, inp, stop: threading.Event) -> None:
    """The child's pipe: joint states into the input, ``stop``, or end of file."""
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            os._exit(0)  # the filter died: no orphan
        if msg[0] == 'q':
            inp.add_joint_state(msg[1], msg[2])
        elif msg[0] == 'stop':
            stop.set()
            return

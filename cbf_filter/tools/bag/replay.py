"""``replay``: publish a bag's messages with their recorded timing."""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from typing import Sequence

from .common import QOS_DURABILITY_KEY, BagError, resolve_topic, topic_table, private_node
from .reader import Bag
from .run import load_run
from .schema import message_class


@dataclass
class ReplayOptions:
    """``cbf-filter replay``'s options (see its ``--help``)."""

    bag: str
    rate: float = 1.0
    topics: Sequence[str] | None = None
    inputs: bool = False
    loop: bool = False
    delay: float = 1.0
    wait_for_subscribers: float = 0.0
    allow_truncated: bool = False


def _replay_topics(opt: ReplayOptions, bag: Bag, topics: dict) -> list[str]:
    """The topics to publish (all, ``opt.topics`` or the filter node's inputs),
    those with messages."""
    if opt.inputs and opt.topics:
        raise BagError("give --inputs or --topics, not both")
    if opt.inputs:
        run = load_run(bag)
        if run is None:
            print(f"warning: {bag.path.name} has no run_info of a filter node: --inputs "
                  "replays the default input topics", file=sys.stderr)
        want = [(run.topic(r) if run else None) or d for r, d in
                (("state", "/joint_states"), ("nominal", "/filter_node/nominal_command"),
                 ("obstacles", "/obstacles"))]
        want = [t for t in want if t in topics]
    elif opt.topics:
        want = [resolve_topic(t) for t in opt.topics]
        missing = [t for t in want if t not in topics]
        if missing:
            raise BagError(f"{bag.path}: has no topic {missing[0]} "
                           f"(topics: {', '.join(sorted(topics)) or 'none'})")
    else:
        want = sorted(topics)
    want = [t for t in want if topics[t].count > 0]
    if not want:
        raise BagError(f"{bag.path}: no messages to replay")
    return want


def _publishers(node, bag: Bag, classes: dict) -> dict:
    """A reliable publisher per topic; latched (transient local) as recorded."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    pubs = {}
    for t, cls in classes.items():
        md = bag.channel_metadata(t)
        latched = md.get(QOS_DURABILITY_KEY) == "transient_local"
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000 if not latched else 100,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                     else DurabilityPolicy.VOLATILE))
        pubs[t] = node.create_publisher(cls, t, qos)
    return pubs


def replay(opt: ReplayOptions) -> int:
    """Publish the bag's messages (all, ``opt.topics`` or the filter node's inputs)."""
    bag = Bag(opt.bag)
    bag.require_complete(opt.allow_truncated)
    topics = bag.topics()
    want = _replay_topics(opt, bag, topics)
    classes = {t: message_class(topics[t].type) for t in want}  # (before ROS starts)

    from rclpy.duration import Duration

    with private_node("replay") as (node, executor, stop):
        pubs = _publishers(node, bag, classes)
        counts = {t: 0 for t in want}
        total = sum(topics[t].count for t in want)

        def wait_until(deadline: float) -> None:
            while stop["why"] is None:
                left = deadline - time.monotonic()
                if left <= 0:
                    return
                executor.spin_once(timeout_sec=min(left, 0.05))

        print(f"replaying {total} messages on {len(want)} topics from {bag.path} "
              f"at rate {opt.rate:g}{' (looping)' if opt.loop else ''}", file=sys.stderr)
        try:
            deadline = time.monotonic() + opt.wait_for_subscribers
            while (stop["why"] is None and time.monotonic() < deadline
                   and any(pub.get_subscription_count() == 0 for pub in pubs.values())):
                executor.spin_once(timeout_sec=0.05)
            lonely = [t for t, pub in pubs.items() if pub.get_subscription_count() == 0]
            if opt.wait_for_subscribers and lonely:
                print(f"warning: no subscriber on {', '.join(lonely)} after "
                      f"{opt.wait_for_subscribers:g} s; replaying anyway", file=sys.stderr)
            wait_until(time.monotonic() + opt.delay)
            while stop["why"] is None:
                t0_bag = t0_wall = None
                for m in bag.raw_messages(want):
                    if stop["why"] is not None:
                        break
                    if t0_bag is None:
                        t0_bag, t0_wall = m.log_time, time.monotonic()
                    wait_until(t0_wall + (m.log_time - t0_bag) / 1e9 / opt.rate)
                    if stop["why"] is not None:
                        break
                    pubs[m.topic].publish(bytes(m.data))
                    counts[m.topic] += 1
                if not opt.loop:
                    break
            for pub in pubs.values():  # let reliable subscribers get the tail
                pub.wait_for_all_acked(Duration(seconds=2.0))
        finally:
            for pub in pubs.values():
                node.destroy_publisher(pub)
    print(f"published {sum(counts.values())} messages")
    print("\n".join(topic_table([(t, topics[t].type, counts[t], "") for t in want])))
    return 0

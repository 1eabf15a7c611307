"""The bag subcommands' command lines (``record``, ``replay``, ``refilter``,
``bag-info``): argparse front ends over the library functions of this package."""
from __future__ import annotations

import argparse
import os
import sys
from typing import Callable

from ..cli import nonneg_float, positive_float  # the CLI's argparse number types
from ..robot_args import add_robot_args
from .common import DEFAULT_TOPICS, BagError, error_line
from .info import info
from .recorder import RecordOptions, record
from .refilter_bag import TOPIC_ROLES, RefilterOptions, refilter_bag
from .replay import ReplayOptions, replay


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2 (argparse's status)
        raise BagError(f"{message} (see {self.prog} --help)")


def _parser(cmd: str, description: str) -> argparse.ArgumentParser:
    return _Parser(prog=f"cbf-filter {cmd}", description=description)


def cmd_info(argv: list[str]) -> int:
    p = _parser("bag-info", "Summarise an MCAP bag: topics, types, counts, time span, and "
                "what ran (a filter node's robot, scene, parameters, topic roles).")
    p.add_argument("bag", metavar="IN.mcap")
    return info(p.parse_args(argv).bag)


def cmd_record(argv: list[str]) -> int:
    p = _parser("record", "Record topics to an MCAP bag (ROS 2 profile, CDR). Ctrl-C or "
                "SIGTERM stops and closes the file.")
    p.add_argument("out", metavar="OUT.mcap")
    p.add_argument("--topics", nargs="+", default=None, metavar="TOPIC",
                   help="topics to record (default: " + " ".join(DEFAULT_TOPICS) + "; and "
                        "once a filter node's run_info arrives, the topics it names and "
                        "/parameter_events)")
    p.add_argument("--duration", type=positive_float, default=None, metavar="T",
                   help="stop after T seconds (default: until Ctrl-C)")
    p.add_argument("--overwrite", action="store_true", help="replace OUT.mcap if it exists")
    return record(RecordOptions(**vars(p.parse_args(argv))))


def cmd_replay(argv: list[str]) -> int:
    p = _parser("replay", "Publish the messages of an MCAP bag with their recorded timing.")
    p.add_argument("bag", metavar="IN.mcap")
    p.add_argument("--rate", type=positive_float, default=1.0, metavar="R",
                   help="time scale: 2 = twice as fast (default 1)")
    p.add_argument("--topics", nargs="+", default=None, metavar="TOPIC",
                   help="replay only these topics (default: all)")
    p.add_argument("--inputs", action="store_true",
                   help="replay only the filter node's inputs (its joint state, nominal and "
                        "obstacle topics, named by the bag's run_info) to feed a fresh node")
    p.add_argument("--loop", action="store_true", help="start over at the end (until Ctrl-C)")
    p.add_argument("--delay", type=nonneg_float, default=1.0, metavar="D",
                   help="seconds between creating the publishers and the first message, "
                        "for discovery (default 1)")
    p.add_argument("--wait-for-subscribers", type=nonneg_float, default=0.0, metavar="S",
                   help="first wait up to S seconds until every replayed topic has a "
                        "subscriber (then --delay)")
    p.add_argument("--allow-truncated", action="store_true",
                   help="replay the complete chunks of a truncated bag")
    return replay(ReplayOptions(**vars(p.parse_args(argv))))


def cmd_refilter(argv: list[str]) -> int:
    p = _parser("refilter", "Re-run the safety filter offline over a recorded bag and compare "
                "with the recorded filtered commands. A bag with the filter node's run_info "
                "and tick records needs no options: robot, scene, parameters and topics come "
                "from the bag; options override them.")
    p.add_argument("bag", metavar="IN.mcap")
    p.add_argument("--method", default=None, metavar="M",
                   help="sampled_cbf | linearized_sdf | passthrough (default: the bag's, "
                        "else sampled_cbf)")
    p.add_argument("--kappa", type=positive_float, default=None, metavar="K",
                   help="CBF gain in 1/s (default: the bag's, else the FilterConfig default)")
    p.add_argument("--scene", default=None, metavar="S",
                   help="scene name or YAML file (default: the bag's scene file; without "
                        "one no static obstacles; recorded markers are applied either way)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="any other FilterConfig field, e.g. --set rate_hz=50 (repeatable; "
                        "overrides every configuration version of the bag)")
    add_robot_args(p)
    p.add_argument("--out", default=None, metavar="OUT.mcap",
                   help="write a copy of the bag plus the refiltered commands")
    p.add_argument("--report", default=None, metavar="FILE.png", help="plot the comparison")
    p.add_argument("--tolerance", type=nonneg_float, default=1e-6, metavar="TOL",
                   help="a tick differs when some joint differs by more (rad/s; default 1e-6)")
    p.add_argument("--check", action="store_true",
                   help="exit 1 when some tick differs beyond the tolerance")
    p.add_argument("--allow-truncated", action="store_true",
                   help="use the complete chunks of a truncated bag")
    for opt, role, default in TOPIC_ROLES:
        p.add_argument(f"--{opt}-topic", default=None, metavar="TOPIC",
                       help=f"(default: the bag's {role} topic, else {default})")
    return refilter_bag(RefilterOptions(**vars(p.parse_args(argv))))


COMMANDS: dict[str, Callable[[list[str]], int]] = {
    "record": cmd_record,
    "replay": cmd_replay,
    "refilter": cmd_refilter,
    "bag-info": cmd_info,
    "info": cmd_info,
}


def main(subcommand: str, argv: list[str]) -> int:
    """Run one bag subcommand; returns the exit status (2 on any BagError)."""
    cmd = COMMANDS.get(subcommand)
    if cmd is None:
        print(f"cbf-filter: unknown bag command '{subcommand}' "
              f"(one of {', '.join(k for k in COMMANDS if k != 'info')})", file=sys.stderr)
        return 2
    try:
        return int(cmd(list(argv)) or 0)
    except BagError as exc:
        print(f"cbf-filter {subcommand}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"cbf-filter {subcommand}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 1
    except Exception as exc:  # the contract: never a traceback
        if os.environ.get("CBF_FILTER_DEBUG"):
            raise
        print(f"cbf-filter {subcommand}: internal error: {error_line(exc)} "
              "(CBF_FILTER_DEBUG=1 shows the traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main(sys.argv[1] if len(sys.argv) > 1 else "", sys.argv[2:]))

"""``cbf-filter``: the command-line front end.

Every subcommand imports its implementation lazily, so ``cbf-filter --help``
does not pay for pinocchio/coal/Clarabel and a subcommand whose module is not
installed (or not written yet) fails with one clean line instead of a trace.

Errors caused by user input (``ValueError`` and its subclasses such as
``RobotLoadError``/``SceneError``, missing files) print one line
``cbf-filter: error: ...`` on stderr and exit with status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import Callable, Sequence

from .robot_args import RobotFiles, add_robot_args

PROG = "cbf-filter"

#: subcommands whose own module parses the rest of the command line
_BAG_COMMANDS = ("record", "replay", "refilter", "bag-info")


class UsageError(Exception):
    """A user-input problem reported as one line with exit status 2."""


def parse_set(items: Sequence[str] | None, config_cls: type) -> dict:
    """``--set FIELD=VALUE`` options as field values of the dataclass
    ``config_cls`` (e.g. FilterConfig), each converted to the type of the
    field's default.

    Raises:
        ValueError: one line naming the option (not FIELD=VALUE, an unknown
            field, a value that is not of the field's type).
    """
    from dataclasses import fields

    defaults = config_cls()
    types = {f.name: type(getattr(defaults, f.name)) for f in fields(config_cls)}
    out: dict = {}
    for item in items or []:
        k, sep, v = item.partition("=")
        k = k.strip()
        if not sep or k not in types:
            raise ValueError(f"--set {item!r}: expected FIELD=VALUE with FIELD one of "
                             f"{', '.join(types)}")
        kind = types[k]
        try:
            if kind is bool:
                if v.lower() not in ("true", "false", "1", "0", "yes", "no"):
                    raise ValueError(v)
                out[k] = v.lower() in ("true", "1", "yes")
            else:
                out[k] = kind(v)
        except (TypeError, ValueError):
            raise ValueError(f"--set {k}={v}: not a valid {kind.__name__}") from None
    return out


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    if isinstance(exc, FileNotFoundError) and exc.filename and str(exc.filename) not in text:
        text = f"{text}: {exc.filename}" if text else f"file not found: {exc.filename}"
    return text or type(exc).__name__


def _load(module: str, attr: str, what: str) -> Callable:
    """Import ``cbf_filter.<module>`` and return its ``attr``, or a clean error."""
    name = f"cbf_filter.{module}"
    try:
        mod = importlib.import_module(name)
    except ModuleNotFoundError as exc:
        if exc.name == name:
            raise UsageError(f"'{what}' is not available: module {name} is not installed") from None
        raise UsageError(f"'{what}' needs the Python module '{exc.name}', which is not installed") from None
    fn = getattr(mod, attr, None)
    if fn is None:
        raise UsageError(f"'{what}' is not available: {name} has no {attr}()")
    return fn


def _finite_float(text: str, minimum: float, strict: bool) -> float:
    """argparse type: a finite number > minimum (strict) or >= minimum."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (v == v and abs(v) != float("inf") and (v > minimum if strict else v >= minimum)):
        what = f"> {minimum:g}" if strict else f">= {minimum:g}"
        raise argparse.ArgumentTypeError(f"must be a finite number {what}, got {text!r}")
    return v


def positive_float(text: str) -> float:
    return _finite_float(text, 0.0, strict=True)


def nonneg_float(text: str) -> float:
    return _finite_float(text, 0.0, strict=False)


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
    return v


class _Parser(argparse.ArgumentParser):
    """argparse that reports a bad command line in one line, exit 2."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{PROG}: error: {' '.join(message.split())}\n")


#: subcommands whose own module parses their options: name -> help line
_DELEGATED = {
    "bench": "benchmark methods on scenes",
    "bench-table": "the README's results table from bench JSON files",
    "record": "record topics to an MCAP bag",
    "replay": "replay an MCAP bag",
    "refilter": "re-run the filter over a recorded bag",
    "bag-info": "summarise an MCAP bag",
    "soak": "long-running reliability test",
    "cloud-bench": "the depth-cloud path on the simulated camera: preprocessing, self-filter, "
                   "distance queries",
    "sweep": "parameter sweep over scenes, methods and seeds on all cores or Ray, resumable",
    "tune": "the parameter set for one arm, as a filter_node params file",
    "params": "the nodes' parameter tables and topic fields, from the code",
}


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser: the subcommands parsed here, then those whose
    module parses the rest of the command line (:data:`_DELEGATED`)."""
    p = _Parser(prog=PROG, description="Sampled control-barrier-function safety filter "
                "(Ding et al., online CBF construction) for robot-arm joint-velocity commands.")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    _add_samples(sub)
    _add_example_2d(sub)
    _add_demo(sub)
    _add_srdf(sub)
    for name, text in _DELEGATED.items():
        sub.add_parser(name, help=f"{text} (options: {PROG} {name} --help)", add_help=False)
    return p


def _add_samples(sub) -> None:
    s = sub.add_parser("samples", help="sample count and risk bounds for a target risk "
                       "(Theorem 2 / Lemma 3 of the paper)")
    s.add_argument("--risk", type=positive_float, required=True, metavar="EPS",
                   help="target violation probability, in (0, 1)")
    s.add_argument("--beta", type=positive_float, default=0.05, metavar="B",
                   help="confidence parameter beta, in (0, 1) (default 0.05)")
    s.add_argument("--dim", type=_positive_int, default=50, metavar="E",
                   help="number of decision variables e (default 50 = n^2+1 for n = 7)")


def _add_example_2d(sub) -> None:
    s = sub.add_parser("example-2d", help="the paper's 2-D numerical example (section IV-A): "
                       "barrier, printed H and d, phase portrait")
    s.add_argument("--out", default="example2d.png", metavar="FILE.png",
                   help="phase-portrait image to write (default example2d.png)")
    s.add_argument("--samples", type=_positive_int, default=368, metavar="N",
                   help="number of SDF samples in the ball (default 368)")
    s.add_argument("--seed", type=int, default=0, help="sampler seed (default 0)")


def _add_demo(sub) -> None:
    s = sub.add_parser("demo", help="run the closed-loop demo on a scene")
    s.add_argument("--scene", default=None, metavar="S", help="scene name or YAML file")
    s.add_argument("--method", default=None, metavar="M",
                   help="sampled_cbf | linearized_sdf | passthrough")
    s.add_argument("--duration", type=positive_float, default=None, metavar="T", help="seconds")
    s.add_argument("--record", default=None, metavar="OUT.mcap", help="record the run to a bag")
    s.add_argument("--out-dir", default=None, metavar="DIR", help="folder for figures and logs")
    _load("tools.demo", "add_demo_args", "demo")(s)
    add_robot_args(s)


def _add_srdf(sub) -> None:
    s = sub.add_parser("srdf", help="write an SRDF (self-collision pairs to disable) the way "
                       "the MoveIt Setup Assistant computes it",
                       description="Disable link pairs that are Adjacent (joined by a joint), "
                       "in contact at the Default pose, or in contact in (almost) Always all "
                       "random configurations; with --never also those Never seen in contact.")
    s.add_argument("urdf", metavar="ROBOT.urdf", help="URDF file or package:// URI")
    s.add_argument("--samples", type=_positive_int, default=1000, metavar="K",
                   help="random configurations for Always/Never (default 1000)")
    s.add_argument("--always-fraction", type=positive_float, default=0.95, metavar="F",
                   help="Always: in contact in at least this fraction of the samples "
                        "(default 0.95, the Setup Assistant's)")
    s.add_argument("--never", action="store_true",
                   help="also disable pairs never in contact over the K samples. RISK: a pair "
                        "that collides only in a small part of the joint space may be missed "
                        "by every sample and is then never checked by the filter; off by "
                        "default, use a large K if you need the speed")
    s.add_argument("--collision-geometry", choices=("hull", "mesh"), default="hull",
                   help="geometry the contacts are computed on; use the filter's "
                        "(collision_geometry, default hull)")
    s.add_argument("--padding", type=nonneg_float, default=0.0, metavar="M",
                   help="bodies closer than this (m) count as in contact (default 0)")
    s.add_argument("--seed", type=int, default=0, help="sampler seed (default 0)")
    s.add_argument("--out", default=None, metavar="FILE.srdf", help="write here (default stdout)")
    s.add_argument("--package-path", action="append", default=[], metavar="DIR",
                   help="folder holding package:// packages (repeatable)")


def _run(args: argparse.Namespace, rest: list[str]) -> int:
    cmd = args.command
    if cmd == "params":
        return int(_load("nodes.reference", "main", cmd)(rest) or 0)
    if cmd == "samples":
        if not args.risk < 1:
            raise UsageError(f"--risk must be in (0, 1), got {args.risk:g}")
        if not args.beta < 1:
            raise UsageError(f"--beta must be in (0, 1), got {args.beta:g}")
        format_report = _load("core.methods.risk", "format_report", cmd)
        print(format_report(args.risk, args.beta, args.dim))
        return 0
    if cmd == "example-2d":
        return int(_load("tools.example2d", "main", cmd)(args) or 0)
    if cmd == "demo":
        run_demo = _load("tools.demo", "run_demo", cmd)
        setup = _load("tools.demo", "DemoSetup", cmd)(
            robot_files=RobotFiles.from_args(args), route=args.route, obstacles=args.obstacles,
            rate_hz=args.rate, tally_to=(args.write, args.block, args.argv) if args.write
            else None)
        ret = run_demo(scene=args.scene, method=args.method, duration=args.duration,
                       record=args.record, out_dir=args.out_dir, load=args.load,
                       runs=args.runs, setup=setup)
        return ret if isinstance(ret, int) else 0
    if cmd == "srdf":
        return int(_load("core.robot.srdf", "main", cmd)(args) or 0)
    if cmd == "bench":
        return int(_load("tools.bench", "main", cmd)(rest) or 0)
    if cmd == "bench-table":
        return int(_load("tools.bench.table", "main", cmd)(rest) or 0)
    if cmd in _BAG_COMMANDS:
        return int(_load("tools.bag", "main", cmd)(cmd, rest) or 0)
    if cmd == "soak":
        return int(_load("tools.soak", "main", cmd)(rest) or 0)
    if cmd == "cloud-bench":
        return int(_load("tools.cloud_bench", "main", cmd)(rest) or 0)
    if cmd == "sweep":
        return int(_load("tools.sweep", "main_sweep", cmd)(rest) or 0)
    if cmd == "tune":
        return int(_load("tools.sweep", "main_tune", cmd)(rest) or 0)
    raise UsageError(f"unknown command {cmd!r}")  # pragma: no cover (argparse catches it)


_PASSTHROUGH = ("bench", "bench-table", "soak", "params", "cloud-bench", "sweep", "tune") + _BAG_COMMANDS


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    # Subcommands owned by other modules get the rest of the line untouched
    # (including their own --help).
    if argv and argv[0] in _PASSTHROUGH:
        args, rest = argparse.Namespace(command=argv[0]), argv[1:]
    else:
        args = parser.parse_args(argv)
        rest = []
    if args.command is None:
        parser.print_help()
        return 2
    args.argv = argv[1:]  # the subcommand's own line (a measured block's stamp)
    try:
        return _run(args, rest)
    except (UsageError, ValueError, FileNotFoundError, IsADirectoryError, NotADirectoryError,
            PermissionError) as exc:
        print(f"{PROG}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `cbf-filter samples ... | head`
        return 0


if __name__ == "__main__":
    sys.exit(main())

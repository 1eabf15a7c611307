"""Measured tables written into the docs by the command that measured them.

A block in a Markdown file::

    <!-- BEGIN measured: <name> -->
    ... (replaced on every --write) ...
    <!-- END measured -->

:func:`write_block` replaces the body of the block called ``name`` (or
appends the block when the file has none) with a table and a stamp line
(:func:`stamp`: the commit, whether the tree had uncommitted changes, the UTC
date, the machine and its load), so that a figure in the docs always says
where it came from.
"""

from __future__ import annotations

import datetime as _dt
import os
import platform
import re
import subprocess
from pathlib import Path

_BLOCK = '<!-- BEGIN measured: {name} -->\n{body}\n<!-- END measured -->'


def _cpu_model() -> str:
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def provenance(repo: Path | None = None) -> dict:
    """Where a measurement is made: ``commit`` (``+``: uncommitted changes of the
    code), ``date`` (UTC), ``machine`` (the CPU and its core count) and ``load``
    (the 1-minute load average now). A bench JSON carries it as ``measured``."""
    repo = repo or Path(__file__).resolve().parents[3]

    def git(*args: str) -> str:
        return subprocess.run(['git', '-C', str(repo), *args], capture_output=True, text=True,
                              check=False).stdout.strip()
    commit = git('rev-parse', '--short', 'HEAD') or 'unknown'
    # (the code only: the docs this writes into may be uncommitted)
    dirty = '+' if git('status', '--porcelain', '--untracked-files=no', '--', 'cbf_filter') else ''
    return {'commit': commit + dirty,
            'date': _dt.datetime.now(_dt.timezone.utc).strftime('%Y-%m-%d %H:%M UTC'),
            'machine': f'{_cpu_model()}, {os.cpu_count()} cores',
            'load': round(os.getloadavg()[0], 1)}


def stamp(repo: Path, command: str) -> str:
    """One line: the command, the commit (``+``: uncommitted changes of the code), the UTC
    time, the CPU, its core count and the 1-minute load average now."""
    m = provenance(repo)
    return (f"`{command}` at `{m['commit']}`, {m['date']}; {m['machine']}, "
            f"load average {m['load']:.1f} at the end")


def write_block(path: Path, name: str, body: str) -> None:
    """Replace the body of the block ``name`` in ``path`` (append the block
    at the end when there is none)."""
    text = path.read_text(encoding='utf-8')
    block = _BLOCK.format(name=name, body=body.rstrip('\n'))
    pattern = re.compile(re.escape(f'<!-- BEGIN measured: {name} -->') + r'\n.*?<!-- END measured -->',
                         re.S)
    if pattern.search(text):
        text = pattern.sub(lambda _m: block, text, count=1)
    else:
        text = text.rstrip('\n') + '\n\n' + block + '\n'
    path.write_text(text, encoding='utf-8')


def markdown_table(header: list[str], rows: list[list[str]]) -> str:
    """A Markdown table of strings."""
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    lines += ['| ' + ' | '.join(r) + ' |' for r in rows]
    return '\n'.join(lines)


def write_table(path: Path, block: str, header: list[str], rows: list[list[str]], module: str,
                argv: list[str] | None, note: str = '') -> None:
    """Write ``rows`` as the block ``block`` of ``path``, stamped with the
    command ``python -m module argv`` (``argv`` None: this process's) and
    this checkout's commit (:func:`stamp`), then ``note``."""
    import shlex
    import sys
    cmd = f'python -m {module} ' + shlex.join(argv if argv is not None else sys.argv[1:])
    repo = Path(__file__).resolve().parents[3]
    write_block(path, block, markdown_table(header, rows) + '\n\n' + stamp(repo, cmd) + note)


def rerun_command(prog: str, argv: list[str]) -> str:
    """``prog`` with ``argv`` as a reader reruns it: without ``--write`` and
    ``--block`` (and their values)."""
    import shlex
    keep, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a in ("--write", "--block"):
            skip = True
        elif not a.startswith(("--write=", "--block=")):
            keep.append(a)
    return f"{prog} {shlex.join(keep)}"


def write_measured(path: Path, block: str, body: str, prog: str, argv: list[str]) -> None:
    """``body`` as the block ``block`` of ``path``, stamped with the command
    that reran it (:func:`rerun_command`), this checkout's commit and the machine."""
    repo = Path(__file__).resolve().parents[3]
    write_block(path, block, body + "\n\n" + stamp(repo, rerun_command(prog, argv)))


def add_write_args(ap, block: str) -> None:
    """``--write FILE.md`` and ``--block NAME`` (default ``block``) of a
    command that prints a measured table (:func:`write_measured`)."""
    ap.add_argument('--write', default=None, metavar='FILE.md',
                    help="also write the table into FILE.md's measured block --block, stamped "
                         'with the command, commit and machine')
    ap.add_argument('--block', default=block, help=f"the block's name (default {block})")


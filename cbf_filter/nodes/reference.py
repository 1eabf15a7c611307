"""The ROS interface reference, generated from the code.

docs/ros-interface.md holds blocks of generated Markdown between markers::

    <!-- BEGIN generated: filter_node parameters -->
    ...
    <!-- END generated -->

Each block is rendered here from the declarations the nodes run with: the
parameter tables from every node's ``PARAMS`` (:class:`params.Param`: name,
type, default, unit, range or choices, read-only or run-time, the stricter
direction), the ``~/status`` fields from ``status.STATUS_FIELDS`` and
``core.states.STATE_CODES``, the ``~/tick_input`` fields from the layout
``run_record`` publishes. The meaning of each status and tick field is kept
below (:data:`STATUS_DOCS`, :data:`TICK_DOCS`); a field added to the code
without a line here (or a line left for a field that is gone) makes the
rendering fail, so the docs cannot silently fall behind.

``cbf-filter params --markdown`` prints every block;
``python -m cbf_filter.nodes.reference --write docs/ros-interface.md``
rewrites the blocks of a file in place, ``--check FILE`` exits 1 when they
differ from the code (test/test_docs.py does the same).
"""
from __future__ import annotations

import argparse
import re
import sys
from typing import Any, Sequence

from cbf_filter.nodes import params_file
from cbf_filter.nodes.catalog import NODES, node_params

#: ``~/status`` fields: label -> (unit, meaning).
STATUS_DOCS: dict[str, tuple[str, str]] = {
    'state': ('code', 'what the tick did; codes in the next table'),
    'time': ('s', 'since the node started'),
    'h': ('m', 'true clearance at the current q (nan when not computed)'),
    'barrier_value': ('m', "b(q) of this tick's barrier (nan on the fast path)"),
    'min_sample_h': ('m', 'smallest sampled clearance'),
    'samples': ('-', 'N used this tick (0 when the Lipschitz bound cleared the ball)'),
    'support': ('-', 'support constraints c*'),
    'risk_bound': ('-', 'a-posteriori violation-probability bound ε̄(c*) (Theorem 2)'),
    'tick_ms': ('ms', 'total filter time this tick'),
    'sampling_ms': ('ms', 'SDF sampling'),
    'construction_ms': ('ms', 'SCSOS-CBF program (barrier construction)'),
    'qp_ms': ('ms', 'SCB-QP (the command)'),
    'fallbacks': ('-', 'running count of fallback ticks'),
    'correction': ('rad/s', '‖u − u_nom‖'),
    'end_h': ('m', 'sampled_cbf: the exactly checked clearance at the end point q + u·T '
              '(less moving-obstacle offsets); nan when not checked'),
    'q_age': ('s', 'age of the joint state the filter predicted over (predict_state)'),
    'horizon': ('s', "how long this command may act (the filter's T: command_validity)"),
    'deadlines': ('', 'running count of ticks answered with the deadline command'),
    'kept': ('', 'running count of constructed ticks that kept the previous barrier, d '
             'refitted (reuse_barrier; support 1)'),
}

#: ``state`` codes of ``~/status`` and of the diagnostics value ``state``.
STATE_DOCS: dict[str, str] = {
    'fast': 'all samples clear (or the Lipschitz bound cleared the ball): u = u_nom',
    'constructed': 'barrier built, QP solved',
    'passthrough': 'method passthrough: u = u_nom, clipped to the limits (no filtering)',
    'fallback': 'the method failed (construction, QP, step check): the fallback command',
    'stale': 'nominal command or joint state older than command_timeout, or frozen; or the '
             'newest cloud older than cloud_timeout: zero',
    'invalid': 'refused input (command, joint state, obstacles, the newest cloud): zero',
    'deadline': 'out of time (tick_budget): the nominal scaled until the Lipschitz bound clears '
                'its step over the horizon (zero inside the margin)',
    'waiting': 'cloud_topic is set and no cloud has been accepted yet: zero (nav2\'s '
               'source_timeout semantics: no data, no motion)',
    'late': 'trajectory route: the tick ran past its command\'s start (start_delay, two '
            'periods after the tick), so its trajectory would be joined late: zero, which '
            'stops the arm on the previous command\'s verified path',
}

#: ``~/tick_input`` fields: label -> meaning (sizes come from the layout).
TICK_DOCS: dict[str, str] = {
    'tick': 'index of the published command since the node started (0, 1, ...)',
    'state': 'the `~/status` state code; 4 (stale), 5 (invalid) and 7 (waiting) mean zero was '
             'sent without running the filter, 8 (late) zero whatever it answered',
    't': "step's `t`: the tick time, which keys the sampler and places moving obstacles [s]",
    'q_age': "step's `q_age`: age of the joint state [s] (nan when step did not run)",
    'horizon': "step's `horizon` [s] (nan when step did not run)",
    'scene_version': 'obstacle set the filter used (+1 per applied obstacles MarkerArray)',
    'config_version': 'the `~/run_info` version in force (+1 per accepted configuration change)',
    'q': 'joint state given to step (measured, in the node\'s joint order) [rad]',
    'u_nom': 'nominal command given to step [rad/s]',
    'u_prev': 'the command the state prediction started from (the last one sent) [rad/s]',
    'q_used': 'the state step filtered: q after the prediction [rad] (nan: step did not run)',
    'u': 'the command published on `~/filtered_command` this tick [rad/s]',
    'cloud_stamp': 'the cloud the tick filtered with: its header stamp as the node read it '
                   '[s] (nan: no cloud)',
    'cloud_t': 'that cloud\'s stamp on the filter clock of `t`, as given to `set_cloud` [s]',
    'cloud_q': 'the joint state that cloud was self-filtered at [rad] (nan: no cloud)',
    'q_cmd': "the first point of the command's trajectory, which joined the filter's plan "
             '[rad] (nan: velocity route)',
    'v_arm': "the joint state's velocities given to step as the arm's velocity [rad/s] (nan: "
             'none; the last command stands for it)',
    'kept_from': 'the barrier the tick kept (reuse_barrier), as it was offered: H row by row, '
                 'g, centre, d, radius, scale (n² + 2n + 3 values; nan: it kept none)',
}

_BEGIN = '<!-- BEGIN generated: {} -->'
_END = '<!-- END generated -->'
_BLOCK = re.compile(r'<!-- BEGIN generated: (?P<name>[^>]*?) -->\n(?P<body>.*?)<!-- END generated -->',
                    re.S)


# ------------------------------------------------------------------ tables
def _type(p) -> str:
    if p.array is not None:
        return 'string[]' if p.array is str else 'double[]'
    return {bool: 'bool', int: 'int', float: 'double', str: 'string'}[type(p.default)]


def _default(p) -> str:
    if isinstance(p.default, bool):
        return str(p.default).lower()
    if isinstance(p.default, str):
        return repr(p.default)
    return str(p.default)


def _cell(text: str) -> str:
    return text.replace('|', '\\|') if text else '-'


def params_table(specs: Sequence[Any]) -> str:
    """One node's parameters as a Markdown table."""
    rows = ['| name | type | default | unit | range / choices | changes | stricter | description |',
            '|---|---|---|---|---|---|---|---|']
    for p in specs:
        rows.append(f'| `{p.name}` | {_type(p)} | `{_default(p)}` | {_cell(p.unit)} | '
                    f'{_cell(p.range_text(", "))} | {"run time" if p.dynamic else "read-only"} | '
                    f'{_cell(p.stricter_text())} | {_cell(p.description)} |')
    return '\n'.join(rows)


def _same_keys(what: str, code: Sequence[str], docs: dict) -> None:
    missing = [k for k in code if k not in docs]
    extra = [k for k in docs if k not in code]
    if missing or extra:
        raise RuntimeError(f'cbf_filter.nodes.reference: {what} out of date with the code: '
                           f'undocumented {missing}, documented but gone {extra}')


def status_table() -> str:
    """The ``~/status`` fields in order (``data[i]`` labelled ``layout.dim[i].label``)."""
    from cbf_filter.nodes.status import STATUS_FIELDS
    _same_keys('STATUS_DOCS', STATUS_FIELDS, STATUS_DOCS)
    rows = ['| i | label | unit | meaning |', '|---|---|---|---|']
    for i, f in enumerate(STATUS_FIELDS):
        unit, meaning = STATUS_DOCS[f]
        rows.append(f'| {i} | `{f}` | {unit} | {meaning} |')
    return '\n'.join(rows)


def state_table() -> str:
    """The ``state`` codes."""
    from cbf_filter.core.filter.states import STATE_CODES
    _same_keys('STATE_DOCS', list(STATE_CODES), STATE_DOCS)
    rows = ['| code | state | meaning |', '|---|---|---|']
    for name, code in sorted(STATE_CODES.items(), key=lambda kv: kv[1]):
        rows.append(f'| {code} | `{name}` | {STATE_DOCS[name]} |')
    return '\n'.join(rows)


def tick_table() -> str:
    """The ``~/tick_input`` fields in order, with their sizes (n = joints)."""
    from cbf_filter.nodes import run_record
    layout = run_record.runinfo.tick_layout(1)
    labels = [k for k, _ in layout]
    _same_keys('TICK_DOCS', labels, TICK_DOCS)
    ri = run_record.runinfo
    vectors = ri.TICK_VECTORS + ri.TICK_CLOUD_VECTORS + ri.TICK_PLAN_VECTORS
    rows = ['| label | size | meaning |', '|---|---|---|']
    for k, _size in layout:
        rows.append(f'| `{k}` | {"n" if k in vectors else "1"}'
                    f' | {TICK_DOCS[k]} |')
    return '\n'.join(rows)


def blocks() -> dict[str, str]:
    """Every generated block, by marker name, in the order of the docs."""
    out = {f'{node} parameters': params_table(node_params(node)) for node in NODES}
    out['status fields'] = status_table()
    out['state codes'] = state_table()
    out['tick_input fields'] = tick_table()
    return out


def render_markdown(only: Sequence[str] = ()) -> str:
    """All blocks (or those named in ``only``), each under a heading, with markers."""
    parts = []
    for name, body in blocks().items():
        if only and name not in only and name.split()[0] not in only:
            continue
        parts.append(f'### {name}\n\n{_BEGIN.format(name)}\n{body}\n{_END}\n')
    return '\n'.join(parts)


# ------------------------------------------------------------------ files
def found_blocks(text: str) -> dict[str, str]:
    """The generated blocks of a document: marker name -> body (without the
    trailing newline)."""
    return {m['name']: m['body'].rstrip('\n') for m in _BLOCK.finditer(text)}


def update(text: str, generated: dict[str, str] | None = None) -> str:
    """``text`` with every generated block replaced by the code's version.
    A block name the code does not know raises ``KeyError``."""
    generated = blocks() if generated is None else generated

    def repl(m: re.Match) -> str:
        name = m['name']
        if name not in generated:
            raise KeyError(f'unknown generated block {name!r}')
        return f'{_BEGIN.format(name)}\n{generated[name]}\n{_END}'
    return _BLOCK.sub(repl, text)


def differences(text: str, generated: dict[str, str] | None = None) -> list[str]:
    """Why the generated blocks of ``text`` disagree with the code ([] if they
    agree): blocks missing from the text, unknown ones, and changed ones."""
    generated = blocks() if generated is None else generated
    found = found_blocks(text)
    out = [f'block {n!r} is missing' for n in generated if n not in found]
    out += [f'block {n!r} is not generated by the code' for n in found if n not in generated]
    for name, body in found.items():
        if name in generated and body != generated[name]:
            old, new = body.splitlines(), generated[name].splitlines()
            first = next((i for i, (a, b) in enumerate(zip(old, new)) if a != b),
                         min(len(old), len(new)))
            out.append(f'block {name!r} differs from the code at its line {first + 1}: '
                       f'docs {old[first] if first < len(old) else "<end>"!r}, '
                       f'code {new[first] if first < len(new) else "<end>"!r}')
    return out


def _params_file(write: str | None, check: str | None) -> int:
    """``--write``/``--check`` of a params file (:mod:`.params_file`)."""
    if write:
        with open(write, 'w', encoding='utf-8') as fh:
            fh.write(params_file.render())
        return 0
    assert check is not None
    with open(check, encoding='utf-8') as fh:
        diffs = params_file.differences(fh.read())
    for d in diffs:
        print(f'{check}: {d}', file=sys.stderr)
    if diffs:
        print(f'regenerate: python -m cbf_filter.nodes.reference --write {check}', file=sys.stderr)
    return 1 if diffs else 0


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog='cbf-filter params',
        description='The ROS interface reference from the code: parameter tables of every '
        'node, ~/status and ~/tick_input fields.')
    ap.add_argument('--markdown', action='store_true',
                    help='print Markdown with the generated-block markers (the default output)')
    ap.add_argument('--node', action='append', default=[], metavar='NAME',
                    help=f'only this block or node ({", ".join(NODES)}; repeatable)')
    ap.add_argument('--write', metavar='FILE.md',
                    help='rewrite the generated blocks of FILE.md in place (a .yaml file: the '
                    'whole params file, config/gen3_filter.yaml)')
    ap.add_argument('--check', metavar='FILE.md',
                    help='exit 1 when the generated blocks of FILE.md (or the .yaml params '
                    'file) differ from the code')
    args = ap.parse_args(argv)
    if (args.write or args.check or '').endswith('.yaml'):
        return _params_file(args.write, args.check)
    if args.write or args.check:
        path = args.write or args.check
        with open(path, encoding='utf-8') as fh:
            text = fh.read()
        if args.check:
            diffs = differences(text)
            for d in diffs:
                print(f'{path}: {d}', file=sys.stderr)
            if diffs:
                print(f'regenerate: python -m cbf_filter.nodes.reference --write {path}',
                      file=sys.stderr)
            return 1 if diffs else 0
        try:
            new = update(text)
        except KeyError as exc:
            print(f'{path}: {exc.args[0]}', file=sys.stderr)
            return 1
        missing = differences(new)
        if new != text:
            with open(path, 'w', encoding='utf-8') as fh:
                fh.write(new)
        for d in missing:
            print(f'{path}: {d}', file=sys.stderr)
        print(f'{path}: {"updated" if new != text else "up to date"}')
        return 1 if missing else 0
    print(render_markdown(args.node), end='')
    return 0


if __name__ == '__main__':
    sys.exit(main())

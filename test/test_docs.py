"""The documentation agrees with the code and the repository.

- docs/ros-interface.md's generated blocks (parameter tables of every node,
  ``~/status``, state codes, ``~/tick_input``) are exactly what
  :mod:`cbf_filter.nodes.reference` renders from the declarations; when this
  fails, run ``python -m cbf_filter.nodes.reference --write docs/ros-interface.md``;
- every relative link and image in README.md and docs/*.md points at a file
  that exists;
- every rosdep key of package.xml is either known to the official rosdistro
  (rosdep/official_keys.txt, with the date it was checked) or defined by the
  shipped rosdep source file rosdep/cbf_filter.yaml;
- config/gen3_filter.yaml sets only parameters the nodes declare.
"""
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml

from cbf_filter.nodes import reference

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / 'docs'
PAGES = sorted(DOCS.glob('*.md'))
INTERFACE = DOCS / 'ros-interface.md'


# ------------------------------------------------------------ generated reference
def test_generated_blocks_match_the_code():
    diffs = reference.differences(INTERFACE.read_text(encoding='utf-8'))
    assert not diffs, ('docs/ros-interface.md disagrees with the code; regenerate with '
                       '`python -m cbf_filter.nodes.reference --write docs/ros-interface.md`:\n'
                       + '\n'.join(diffs))


def test_every_node_has_a_parameter_block():
    found = reference.found_blocks(INTERFACE.read_text(encoding='utf-8'))
    for node in reference.NODES:
        block = found[f'{node} parameters']
        for p in reference.node_params(node):
            assert f'| `{p.name}` |' in block


def test_a_changed_declaration_is_caught():
    text = INTERFACE.read_text(encoding='utf-8')
    gen = reference.blocks()
    changed = dict(gen, **{'filter_node parameters':
                           gen['filter_node parameters'].replace('`0.2`', '`0.25`', 1)})
    assert changed != gen
    assert any('filter_node parameters' in d for d in reference.differences(text, changed))
    assert reference.differences(reference.update(text, changed), changed) == []


def test_undocumented_status_field_fails(monkeypatch):
    from cbf_filter.nodes import status
    monkeypatch.setattr(status, 'STATUS_FIELDS', status.STATUS_FIELDS + ('new_field',))
    with pytest.raises(RuntimeError, match='new_field'):
        reference.status_table()


def test_params_command_prints_the_blocks(capsys):
    import importlib.util
    cli = importlib.import_module('cbf_filter.tools.cli'
                                  if importlib.util.find_spec('cbf_filter.tools') else 'cbf_filter.cli')
    assert cli.main(['params', '--markdown']) == 0
    out = capsys.readouterr().out
    for name in reference.blocks():
        assert f'<!-- BEGIN generated: {name} -->' in out


def test_check_option(tmp_path):
    f = tmp_path / 'x.md'
    f.write_text(INTERFACE.read_text(encoding='utf-8').replace('| `risk` | double | `0.2`',
                                                               '| `risk` | double | `0.3`'))
    assert reference.main(['--check', str(f)]) == 1
    assert reference.main(['--write', str(f)]) == 0
    assert reference.main(['--check', str(f)]) == 0
    assert f.read_text(encoding='utf-8') == INTERFACE.read_text(encoding='utf-8')


# ------------------------------------------------------------ links
_LINK = re.compile(r'!?\[[^\]]*\]\(([^)\s]+)(?:\s+"[^"]*")?\)')


def _links(path: Path):
    text = path.read_text(encoding='utf-8')
    text = re.sub(r'```.*?```', '', text, flags=re.S)  # code blocks hold no links
    text = re.sub(r'(?<!\[)`[^`\n]*`(?!\])', '', text)  # inline code, but not link texts
    for target in _LINK.findall(text):
        if re.match(r'[a-z][a-z0-9+.-]*:', target):
            continue  # http:, mailto:
        yield target


def _anchors(path: Path) -> set[str]:
    """The anchors GitHub makes of a page's headings (and explicit ids)."""
    text = re.sub(r'```.*?```', '', path.read_text(encoding='utf-8'), flags=re.S)
    out, seen = set(re.findall(r'<a id="([^"]+)">', text)), {}
    for title in re.findall(r'^#{1,6} (.+)$', text, flags=re.M):
        slug = re.sub(r'[^\w\- ]', '', title.strip().lower()).replace(' ', '-')
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.add(slug if n == 0 else f'{slug}-{n}')
    return out


@pytest.mark.parametrize('page', [ROOT / 'README.md', *PAGES], ids=lambda p: p.name)
def test_relative_links_exist(page):
    bad = []
    for target in _links(page):
        file, _, anchor = target.partition('#')
        dest = (page.parent / file) if file else page
        if not dest.exists():
            bad.append(f'{target} (no such file)')
        elif anchor and dest.suffix == '.md' and anchor not in _anchors(dest):
            bad.append(f'{target} (no such heading)')
    assert not bad, f'{page.relative_to(ROOT)}: broken links: {bad}'


def test_docs_pages_exist_and_open_with_a_summary():
    names = {p.name for p in PAGES}
    for want in ('method.md', 'ros-interface.md', 'scenes.md', 'robots.md', 'bags.md',
                 'benchmarks.md', 'safety.md', 'development.md'):
        assert want in names
    for p in PAGES:
        lines = p.read_text(encoding='utf-8').splitlines()
        assert lines[0].startswith('# '), p.name
        assert lines[1] == '' and lines[2].strip() and not lines[2].startswith('#'), p.name


def test_readme_is_short():
    assert len((ROOT / 'README.md').read_text(encoding='utf-8').splitlines()) <= 150


# ------------------------------------------------------------ rosdep keys
def _package_keys() -> list[str]:
    root = ET.parse(ROOT / 'package.xml').getroot()
    return [e.text.strip() for e in root if e.tag.endswith('depend') and e.text]


def _official_keys() -> set[str]:
    lines = (ROOT / 'rosdep' / 'official_keys.txt').read_text(encoding='utf-8').splitlines()
    return {ln.split()[0] for ln in lines if ln.strip() and not ln.startswith('#')}


def test_official_key_list_is_dated():
    head = (ROOT / 'rosdep' / 'official_keys.txt').read_text(encoding='utf-8')
    assert re.search(r'checked on\s+(# )?\d{4}-\d{2}-\d{2}', head)


def test_shipped_rosdep_file_format():
    data = yaml.safe_load((ROOT / 'rosdep' / 'cbf_filter.yaml').read_text(encoding='utf-8'))
    assert data
    for key, rule in data.items():
        assert set(rule) >= {'ubuntu'}, key
        for os_name, how in rule.items():
            pkgs = how['pip']['packages']
            assert pkgs and all(isinstance(p, str) and p for p in pkgs), (key, os_name)


def test_every_package_xml_key_resolves():
    shipped = set(yaml.safe_load((ROOT / 'rosdep' / 'cbf_filter.yaml').read_text()))
    official = _official_keys()
    keys = _package_keys()
    assert keys
    unknown = [k for k in keys if k not in official and k not in shipped]
    assert not unknown, f'package.xml keys neither official nor in rosdep/cbf_filter.yaml: {unknown}'
    assert not (shipped & official), 'a shipped key shadows an official one'
    assert not (shipped - set(keys)), 'rosdep/cbf_filter.yaml defines keys package.xml does not use'


def test_setup_installs_the_rosdep_file():
    assert "'rosdep'" in (ROOT / 'setup.py').read_text(encoding='utf-8')


# ------------------------------------------------------------ params file
def _node_blocks() -> dict[str, dict]:
    """config/gen3_filter.yaml's blocks by the node they are for ('/**': all)."""
    data = yaml.safe_load((ROOT / 'config' / 'gen3_filter.yaml').read_text(encoding='utf-8'))
    out = {}
    for key, body in data.items():
        assert key == '/**' or key.startswith('/**/'), f'config/gen3_filter.yaml: key {key!r} ' \
            'applies only to one namespace; use /** or /**/<node>'
        out[key.removeprefix('/**/') if key != '/**' else '/**'] = body['ros__parameters']
    return out


def test_params_file_sets_only_declared_parameters():
    for node, body in _node_blocks().items():
        if node == '/**':
            continue
        declared = {p.name for p in reference.node_params(node)}
        extra = set(body) - declared
        assert not extra, (node, extra)


def test_params_file_is_generated_from_the_parameter_tables():
    """config/gen3_filter.yaml is what the code renders (regenerate with
    ``python -m cbf_filter.nodes.reference --write config/gen3_filter.yaml``),
    and it holds every parameter every node declares: in its node's block, in
    ``/**`` (the robot parameters), or as a commented line (an empty list,
    which a params file cannot hold), each with its default unless the Gen3
    needs its own value."""
    from cbf_filter.nodes import params_file
    text = (ROOT / 'config' / 'gen3_filter.yaml').read_text(encoding='utf-8')
    assert params_file.differences(text) == [], 'regenerate config/gen3_filter.yaml'
    blocks = _node_blocks()
    for node in reference.NODES:
        for p in reference.node_params(node):
            where = blocks['/**'] if p.name in blocks['/**'] else blocks[node]
            if p.name not in where:
                assert isinstance(p.default, list) and not p.default, (node, p.name)
                assert f'# {p.name}: [...]' in text, (node, p.name)
                continue
            want = params_file.GEN3_VALUES.get(node, {}).get(
                p.name, params_file.GEN3_VALUES['/**'].get(p.name, p.default))
            assert where[p.name] == want, (node, p.name, where[p.name], want)
    for block, name, _ in params_file.SET_FOR_YOUR_ARM:  # the list at the top names real ones
        assert any(p.name == name for n in reference.NODES for p in reference.node_params(n)
                   if block in ('/**', n)), (block, name)


def test_params_file_gives_the_lifecycle_node_the_filter_node_values():
    """filter_lifecycle_node (the launch file's lifecycle:=true) is the same
    filter under its own name: its block holds exactly the /**/filter_node values."""
    blocks = _node_blocks()
    assert blocks['filter_lifecycle_node'] == blocks['filter_node']


# The same name, the same meaning in every node that declares it (their
# descriptions differ only in what the joint order is the order of).
_SAME_MEANING = {'joints'}


def test_params_file_shared_block_holds_only_parameters_of_one_meaning():
    """A /** block reaches every node: a parameter in it must mean the same in
    each node that declares it (rate_hz, command_timeout, ... do not)."""
    blocks = _node_blocks()
    shared = blocks['/**']
    assert shared, 'no /** block'
    for name in shared:
        specs = [p for node in reference.NODES for p in reference.node_params(node)
                 if p.name == name]
        assert specs, f'/** sets {name!r}, which no node declares'
        if name not in _SAME_MEANING:
            assert len({(p.description, repr(p.default)) for p in specs}) == 1, name
        for node in reference.NODES:  # not set twice (the later block would win)
            assert name not in blocks.get(node, {}), (node, name)
    for node in reference.NODES:
        assert node in blocks, f'no /**/{node} block'


# ------------------------------------------------------------ paths named in the docs
_PATH = re.compile(r'(?<![\w/.])((?:cbf_filter/)?(?:core|planner|nodes|tools)/[\w/.]*\w/?'
                   r'|cbf_filter/[\w/.]*\w/?|test/test_\w+\.py)')
_MODULE = re.compile(r'`(cbf_filter\.(?:core|planner|nodes|tools)(?:\.\w+)*)')


def _named_paths():
    for page in [ROOT / 'README.md', *PAGES]:
        text = page.read_text(encoding='utf-8')
        for m in _PATH.finditer(text):
            yield page.name, m.group(1)


def test_paths_named_in_the_docs_exist():
    bad = []
    for page, p in _named_paths():
        rel = p if p.startswith(('cbf_filter/', 'test/')) else f'cbf_filter/{p}'
        if rel.startswith('cbf_filter/rosdep/') or rel.startswith('cbf_filter/urdf/'):
            continue  # package:// URIs and the install layout, not source paths
        if not (ROOT / rel).exists():
            bad.append(f'{page}: {p}')
    assert not bad, bad


def test_modules_named_in_the_docs_exist():
    import importlib.util
    bad = []
    for page in [ROOT / 'README.md', *PAGES]:
        for name in set(_MODULE.findall(page.read_text(encoding='utf-8'))):
            parts = name.split('.')
            # the longest importable prefix, the rest an attribute of it
            for k in range(len(parts), 1, -1):
                try:
                    spec = importlib.util.find_spec('.'.join(parts[:k]))
                except ModuleNotFoundError:
                    spec = None
                if spec is not None:
                    obj = importlib.import_module('.'.join(parts[:k]))
                    for attr in parts[k:]:
                        obj = getattr(obj, attr, None)
                    if obj is None:
                        bad.append(f'{page.name}: {name}')
                    break
            else:
                bad.append(f'{page.name}: {name}')
    assert not bad, bad


# ------------------------------------------------------------ citations from the code
#: ``docs/<page>.md, "<heading>"`` (comma optional, may wrap) in a docstring or comment.
_CITATION = re.compile(r'docs/([\w-]+\.md),?\s+(?:#:?\s*)?"([^"\n]+)"')


def _code_files():
    return sorted([*(ROOT / 'cbf_filter').rglob('*.py'), *(ROOT / 'test').glob('*.py')])


def test_sections_cited_by_the_code_exist():
    """Every ``docs/<page>.md, "<section>"`` that code cites names a page of docs/
    and the beginning of one of its headings."""
    bad, found = [], 0
    for path in _code_files():
        for page, section in _CITATION.findall(path.read_text(encoding='utf-8')):
            found += 1
            doc = DOCS / page
            heads = [h.strip() for h in re.findall(r'^#+ (.+)$', doc.read_text(encoding='utf-8'),
                                                    re.M)] if doc.is_file() else []
            if not any(h.startswith(section) for h in heads):
                bad.append(f'{path.relative_to(ROOT)}: docs/{page}, "{section}"')
    assert found >= 5, 'the citation pattern found (almost) nothing: is it out of date?'
    assert not bad, bad


def test_no_reference_to_notes_outside_the_repository():
    """The design notes the project started from are not in the repository:
    nothing may send a reader there (their reasoning is in docs/method.md)."""
    name = 'DESIGN' + '.md'
    hits = [str(p.relative_to(ROOT)) for p in [ROOT / 'README.md', *PAGES, *_code_files()]
            if name in p.read_text(encoding='utf-8')]
    assert not hits, hits


# ------------------------------------------------------------ a manual, not a diary
#: Pages rewritten by their own owner later: checked once they are.
_DIARY_EXEMPT: set[str] = set()
#: Blocks a command writes (``reference --write``, ``doc_block``): their stamps name commits.
_BLOCK = re.compile(r'<!-- BEGIN (generated|measured): [^\n]*?-->.*?<!-- END (generated|measured) -->',
                    re.S)
_ORDINALS = ('first|second|third|fourth|fifth|sixth|seventh|eighth|ninth|tenth|eleventh|'
             'twelfth|thirteenth|fourteenth|fifteenth|this|that|previous|earlier|last|next')
#: How the work was done, not what the package does: rounds of work, the people and
#: machines that did it. (``verify_rounds``, the method's "barrier rounds" and "the short way
#: round" are not matched.)
_SESSION_WORDS = re.compile(r'(?<!barrier )\brounds\b|\b(?:%s) round\b|\bengineers?\b|\bsessions?\b'
                            r'|\bthis machine\b' % _ORDINALS, re.I)
_VM = re.compile(r'\bVMs?\b')
#: A commit hash: 7 to 40 hex digits with at least one letter and one digit, a word of its own.
_HASH = re.compile(r'(?<![\w/.-])(?=[0-9a-f]{0,39}[a-f])(?=[0-9a-f]{0,39}[0-9])[0-9a-f]{7,40}'
                   r'(?![\w-])')


def diary_marks(text: str) -> list[str]:
    """The session vocabulary anywhere in ``text``, and the commit hashes outside its
    generated and measured blocks (whose stamps say where a table was made)."""
    found = [m.group(0) for m in _SESSION_WORDS.finditer(text)]
    found += [m.group(0) for m in _VM.finditer(text)]
    found += [f'commit {m.group(0)}' for m in _HASH.finditer(_BLOCK.sub('', text))]
    return found


@pytest.mark.parametrize('page', [ROOT / 'README.md', *[p for p in PAGES if p.name not in
                                                        _DIARY_EXEMPT]], ids=lambda p: p.name)
def test_pages_speak_of_the_package_not_of_how_it_was_made(page):
    marks = diary_marks(page.read_text(encoding='utf-8'))
    assert not marks, (f'{page.relative_to(ROOT)}: {marks} (history goes to CHANGELOG.rst; a '
                       'figure names its commit only in the stamp of a measured block)')


def test_the_diary_rule_catches_what_it_is_for():
    assert diary_marks('In the ninth round, on this VM, the engineers measured') == [
        'ninth round', 'engineers', 'VM']
    assert diary_marks('measured at `04da50c`, this session') == ['session', 'commit 04da50c']
    stamped = ('<!-- BEGIN measured: x -->\n| a |\n\n`cmd` at `04da50c`\n<!-- END measured -->\n'
               '<!-- BEGIN generated: y -->\nabc1234\n<!-- END generated -->')
    assert diary_marks(stamped) == []
    assert diary_marks('verify_rounds, the short way round, 1e-4, 2026-12-25, 0.4 mm, '
                       'sha256, deadbeef, 1234567, `--ref HEAD`') == []

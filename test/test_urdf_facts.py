"""The URDF facts cache (cbf_filter.core.robot.urdf_facts): a robot loaded from stored facts is
the robot yourdfpy's parse gives, without importing yourdfpy; what cannot be trusted
is parsed again. Every test has a cache folder of its own."""
import json
import subprocess
import sys

import numpy as np
import pytest

from arms import PANDA_JOINTS, UR5_JOINTS, panda_urdf, ur5_urdf
from cbf_filter.core.robot import urdf_facts as uf
from cbf_filter.core.robot.description import PackageResolver, read_xml, resolve_collision_meshes
from cbf_filter.core.paths import default_urdf
from cbf_filter.core.robot.model import Robot, RobotLoadError

ARMS = {'gen3': (default_urdf, None), 'panda': (panda_urdf, PANDA_JOINTS),
        'ur5': (ur5_urdf, UR5_JOINTS)}


@pytest.fixture
def cache(tmp_path, monkeypatch):
    folder = tmp_path / 'cache'
    monkeypatch.setenv(uf.CACHE_ENV, str(folder))
    return folder


def _resolved(path) -> str:
    """The text the robot model hands to yourdfpy (meshes resolved)."""
    return resolve_collision_meshes(read_xml(path), PackageResolver(
        [str(path.parent), str(path.parent.parent)], str(path.parent)), str(path))


def _load(name: str) -> Robot:
    path, joints = ARMS[name]
    return Robot.from_file(path(), joints=joints)


def _same_robot(a: Robot, b: Robot) -> None:
    assert (a.name, a.joint_names, a.notes) == (b.name, b.joint_names, b.notes)
    for f in ('lower', 'upper', 'velocity', 'continuous'):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    assert a.adjacent_pairs == b.adjacent_pairs
    assert a.self_pairs == b.self_pairs
    assert [x.name for x in a.bodies] == [x.name for x in b.bodies]


@pytest.mark.parametrize('name', sorted(ARMS))
def test_stored_facts_are_yourdfpys_and_give_the_same_robot(name, cache, monkeypatch):
    xml = _resolved(ARMS[name][0]())
    fresh = uf.parse_with_yourdfpy(xml)
    assert fresh.joints and fresh.links
    first = _load(name)                           # parses and stores
    assert len(list(cache.glob('urdf-*.json'))) == 1
    assert uf.urdf_facts(xml, parse=pytest.fail) == fresh  # read back, not parsed
    second = _load(name)
    _same_robot(first, second)
    monkeypatch.setenv(uf.CACHE_ENV, 'off')
    _same_robot(first, _load(name))


def test_a_process_loading_a_stored_urdf_does_not_import_yourdfpy(cache):
    code = ('import sys; from cbf_filter.core.robot.model import Robot; '
            'from cbf_filter.core.paths import default_urdf; r = Robot.from_file(default_urdf()); '
            "print(r.n, len(r.self_pairs), 'yourdfpy' in sys.modules)")
    run = [subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          check=True).stdout.split() for _ in range(2)]
    assert run[0] == ['7', '21', 'True']   # the first one parses
    assert run[1] == ['7', '21', 'False']  # the second reads what the first stored


def _altered(facts, **joint0) -> str:
    """``facts`` as stored, with fields of its first joint replaced."""
    doc = json.loads(facts.to_json())
    doc['joints'][0].update(joint0)
    return json.dumps(doc)


def test_an_entry_that_is_not_a_stored_one_is_parsed_again_and_rewritten(cache):
    xml = _resolved(default_urdf())
    good = uf.urdf_facts(xml)
    (entry,) = cache.glob('urdf-*.json')
    for bad in ('{not json', json.dumps({'format': 'another', 'name': 'x'}),
                json.dumps({'format': uf.FORMAT, 'name': 'gen3', 'links': [],
                            'joints': [{'name': 'j'}]}),
                _altered(good, velocity='fast'), _altered(good, mimic=0),
                _altered(good, lower=True), _altered(good, parent=None)):
        with pytest.raises((ValueError, KeyError, TypeError)):
            uf.UrdfFacts.from_json(bad)
        entry.write_text(bad)
        assert uf.urdf_facts(xml) == good
        assert uf.UrdfFacts.from_json(entry.read_text()) == good


def test_a_refused_urdf_is_never_stored(cache):
    bad = '<robot name="r"><link name="a"><inertial><mass value="x"/></inertial></link></robot>'
    msgs = []
    for _ in range(2):
        with pytest.raises(RobotLoadError) as err:
            Robot.from_string(bad, source='bad.urdf')
        msgs.append(str(err.value))
    assert msgs[0] == msgs[1] and msgs[0].startswith('bad.urdf: invalid URDF: ')
    assert not list(cache.glob('urdf-*.json'))


def test_an_unwritable_cache_only_costs_the_speed(tmp_path, monkeypatch):
    blocker = tmp_path / 'file'
    blocker.write_text('')
    monkeypatch.setenv(uf.CACHE_ENV, str(blocker / 'cache'))  # under a file: cannot be made
    _same_robot(_load('gen3'), _load('gen3'))


def test_the_key_changes_with_the_yourdfpy_version(monkeypatch):
    xml = _resolved(default_urdf())
    key = uf._key(xml)
    monkeypatch.setattr('importlib.metadata.version', lambda name: '999.0')
    assert uf._key(xml) != key and uf._key(xml + ' ') != uf._key(xml)


def test_cache_folder(monkeypatch, tmp_path):
    monkeypatch.delenv(uf.CACHE_ENV, raising=False)
    monkeypatch.setenv('XDG_CACHE_HOME', str(tmp_path))
    assert uf.cache_dir() == tmp_path / 'cbf_filter'
    for off in ('off', '', ' '):
        monkeypatch.setenv(uf.CACHE_ENV, off)
        assert uf.cache_dir() is None

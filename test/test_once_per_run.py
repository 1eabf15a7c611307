"""conftest.once_per_run: a fixture's result made once per `make test` run."""
from conftest import once_per_run


def test_made_once_per_shared_directory_and_again_without_it(tmp_path, tmp_path_factory,
                                                             monkeypatch):
    calls = []

    def make(d):
        calls.append(d)
        (d / 'out.txt').write_text('x')
        return {'n': len(calls)}

    monkeypatch.setenv('CBF_TEST_SHARED', str(tmp_path / 'run'))
    d1, r1 = once_per_run('thing', tmp_path_factory, make)
    d2, r2 = once_per_run('thing', tmp_path_factory, make)  # a later pytest of the same run
    assert d1 == d2 and r1 == r2 == {'n': 1} and len(calls) == 1
    assert (d1 / 'out.txt').read_text() == 'x'
    # an interrupted first make left no result: the next one makes it again
    (d1 / 'result.pickle').unlink()
    assert once_per_run('thing', tmp_path_factory, make)[1] == {'n': 2}
    monkeypatch.delenv('CBF_TEST_SHARED')
    d3, r3 = once_per_run('thing', tmp_path_factory, make)
    assert d3 != d1 and r3 == {'n': 3}

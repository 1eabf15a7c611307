"""cbf-filter command line: sample counts, example-2d, one-line errors."""
import subprocess
import sys
from pathlib import Path

import pytest

from cbf_filter.tools import cli

ROOT = Path(__file__).resolve().parent.parent


def _run(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "cbf_filter.tools.cli", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


def _one_error_line(p):
    assert p.returncode == 2, (p.returncode, p.stdout, p.stderr)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    assert lines[0].startswith("cbf-filter: error: ")
    assert "Traceback" not in p.stderr
    return lines[0]


def test_samples_risk_02():
    p = _run("samples", "--risk", "0.2")
    assert p.returncode == 0, p.stderr
    assert "samples N = 368" in p.stdout
    assert "0.2000" in p.stdout


def test_samples_other_dim_and_beta():
    p = _run("samples", "--risk", "0.5", "--beta", "0.05", "--dim", "50")
    assert p.returncode == 0 and "samples N = 138" in p.stdout


def test_console_script_is_installed_and_runs(venv_bin):
    # setup.cfg declares it and `make venv` installs it beside the interpreter:
    # missing, packaging is broken (a skip here would pass over that).
    exe = venv_bin / "cbf-filter"
    assert exe.exists(), f"{exe}: the console script is not installed (make venv)"
    p = subprocess.run([str(exe), "samples", "--risk", "0.1"], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 0 and "samples N = 750" in p.stdout


@pytest.mark.parametrize("args,word", [
    (("samples", "--risk", "2"), "--risk"),
    (("samples", "--risk", "abc"), "--risk"),
    (("samples", "--risk", "0.2", "--beta", "1.5"), "--beta"),
    (("samples",), "--risk"),
    (("nonsense",), "nonsense"),
])
def test_bad_input_exit_2_one_line(args, word):
    assert word in _one_error_line(_run(*args))


def test_missing_module_is_clean(monkeypatch, capsys):
    import importlib

    real = importlib.import_module

    def fake(name, *a, **k):
        if name == "cbf_filter.tools.bench":
            raise ModuleNotFoundError(f"No module named '{name}'", name=name)
        return real(name, *a, **k)

    monkeypatch.setattr(cli.importlib, "import_module", fake)
    assert cli.main(["bench", "--trials", "3"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bench" in err[0] and err[0].startswith("cbf-filter: error:")


def test_value_error_from_a_subcommand_is_one_line(monkeypatch, capsys):
    import types

    from cbf_filter.core.robot.model import RobotLoadError

    def main(argv):
        assert argv == ["--urdf", "x.urdf"]
        raise RobotLoadError("x.urdf: URDF file not found")

    monkeypatch.setitem(sys.modules, "cbf_filter.tools.bench", types.SimpleNamespace(main=main))
    assert cli.main(["bench", "--urdf", "x.urdf"]) == 2
    err = capsys.readouterr().err
    assert err == "cbf-filter: error: x.urdf: URDF file not found\n"


def test_bag_commands_get_their_argv(monkeypatch):
    import types

    seen = []
    monkeypatch.setitem(sys.modules, "cbf_filter.tools.bag",
                        types.SimpleNamespace(main=lambda cmd, rest: seen.append((cmd, rest)) or 0))
    assert cli.main(["refilter", "in.mcap", "--method", "linearized_sdf", "--kappa", "50"]) == 0
    assert cli.main(["bag-info", "in.mcap"]) == 0
    assert seen == [("refilter", ["in.mcap", "--method", "linearized_sdf", "--kappa", "50"]),
                    ("bag-info", ["in.mcap"])]


def test_help_is_fast_and_lists_commands():
    p = _run("--help", timeout=30)
    assert p.returncode == 0
    for c in ("samples", "example-2d", "demo", "bench", "record", "replay", "refilter",
              "bag-info", "soak"):
        assert c in p.stdout
    # --help must not import the heavy core
    code = ("import sys; from cbf_filter.tools import cli\n"
            "try:\n    cli.main(['--help'])\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in ('pinocchio', 'coal', 'clarabel', 'cvxpy') if m in sys.modules))")
    q = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                       timeout=30)
    assert q.stdout.strip().splitlines()[-1] == "[]"


def test_example_2d_writes_png(tmp_path):
    out = tmp_path / "ex.png"
    p = _run("example-2d", "--out", str(out), "--samples", "200")
    assert p.returncode == 0, p.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert out.stat().st_size > 20000
    assert "2.6893" in p.stdout and "-0.9964" in p.stdout  # the paper's values beside ours
    assert "core BarrierBuilder" in p.stdout


def test_example_2d_bad_output_dir(tmp_path):
    line = _one_error_line(_run("example-2d", "--out", str(tmp_path / "no" / "such" / "x.png")))
    assert "x.png" in line or "No such file" in line

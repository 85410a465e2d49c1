"""carom without its optional dependencies: mpmath (``carom[truth]``) is needed only by
:mod:`carom.truth` and :mod:`carom.stress`, which say what to install."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

_WITHOUT_MPMATH = """
import importlib, sys
sys.modules["mpmath"] = None  # import mpmath raises ImportError
import carom
r = carom.impact([1.0, 0.0], [-1.0, 1.0], mass=[1.0, 1.0])
assert r.v.tolist() == [0.0, 1.0], r
assert carom.reference.impact([1.0, 0.0], [-1.0, 1.0], mass=[1.0, 1.0]).v.tolist() == [0.0, 1.0]
carom.scenes.particles(4, m=3, k=0, seed=1)
for name in ("carom.stress", "carom.truth"):
    try:
        importlib.import_module(name)
    except ImportError as e:
        print(name, e)
    else:
        raise AssertionError(name + " imported without mpmath")
"""


def test_carom_works_without_mpmath_and_says_what_to_install():
    run = subprocess.run(
        [sys.executable, "-c", _WITHOUT_MPMATH], capture_output=True, text=True, timeout=120
    )
    assert run.returncode == 0, run.stderr
    lines = run.stdout.splitlines()
    assert len(lines) == 2
    for line, name in zip(lines, ("carom.stress", "carom.truth"), strict=True):
        assert line.startswith(name) and "pip install 'carom[truth]'" in line, line


def test_mpmath_is_an_optional_extra():
    tomllib = pytest.importorskip("tomllib")
    project = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())
    project = project["project"]
    assert not any(d.startswith("mpmath") for d in project["dependencies"])
    extras = project["optional-dependencies"]
    assert any(d.startswith("mpmath") for d in extras["truth"])
    assert any(d.startswith("mpmath") for d in extras["test"])


_CLI_WITHOUT_MPMATH = """
import sys
sys.modules["mpmath"] = None
from carom.__main__ import main
sys.exit(main(["bench", "--quick"]))
"""


def test_the_command_line_says_at_once_what_to_install():
    run = subprocess.run(
        [sys.executable, "-c", _CLI_WITHOUT_MPMATH], capture_output=True, text=True, timeout=120
    )
    assert run.returncode == 2
    assert "Traceback" not in run.stderr, run.stderr
    assert "pip install 'carom[truth]'" in run.stderr, run.stderr


_MONTECARLO_BARE = """
import sys
for name in ("mpmath", "tqdm", "pyarrow", "pandas", "xarray", "dask", "distributed"):
    sys.modules[name] = None
from carom import montecarlo as mc
from carom.montecarlo import experiments
s = mc.run(experiments.wall().sample, 20_000, progress=True, bins=10, quantiles=True)
assert s["v"].count > 19_000 and s["v"].quantile(0.5) > 0
try:
    mc.run(experiments.wall().sample, 10, keep="/nonexistent-dir-for-carom")
except ImportError as e:
    print("keep:", e)
from carom.__main__ import main
sys.exit(main(["montecarlo", "--n", "1000", "--no-progress"]))
"""


def test_montecarlo_needs_none_of_its_extras():
    run = subprocess.run(
        [sys.executable, "-c", _MONTECARLO_BARE], capture_output=True, text=True, timeout=120
    )
    assert run.returncode == 0, run.stderr
    # without tqdm the bar is carom's own line, rewritten in place
    assert "100%" in run.stderr and "/s" in run.stderr, run.stderr
    assert "keep: keep= writes Parquet and needs pyarrow" in run.stdout
    assert "pip install 'carom[montecarlo]'" in run.stdout
    assert "truth" in run.stdout  # the CLI ran without mpmath

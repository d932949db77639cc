"""Imports live at the top of a module. An import inside a function is allowed only where it is named
below with its reason: an optional extra, the command line's start-up time, a heavy library that one
function of a light module needs, or the console script's signal window. Any other one (a module of
the package imported late to dodge a cycle, say) fails here: fix the layering instead."""

import ast
import importlib
import subprocess
import sys
from pathlib import Path

import pytest

from introspect import cli

SRC = Path(cli.__file__).parent.parent  # src/: the package and the console script's module

EXTRA = "an optional extra, imported only when it is used"
HELP = "the command line's start-up: `--help` and a bad flag load no stage"
HEAVY = "a heavy library one function needs: importing its light module stays cheap"
# (file, imported module) -> why it is imported inside a function
ALLOWED = {
    ("_introspect_entry.py", "introspect"): "the console script holds Ctrl-C before the package's imports",
    ("introspect/env/__init__.py", "gymnasium"): "gymnasium's plugin entry point: gymnasium imports this module "
                                                 "while it imports itself",
    ("introspect/experiments/sweep/launchers/ray.py", "ray"): EXTRA,
    ("introspect/introspection/sb3/recording.py", "stable_baselines3.common.vec_env"): EXTRA,
    ("introspect/tblog.py", "torch.utils.tensorboard"): EXTRA,
    ("introspect/machine.py", "torch"): HELP,
    ("introspect/fileio.py", "torch"): HELP,
    ("introspect/loading.py", "torch"): HELP,
    ("introspect/introspection/separation.py", "sklearn.metrics"): HEAVY,
    ("introspect/introspection/separation.py", "sklearn.model_selection"): HEAVY,
    ("introspect/introspection/separation.py", "sklearn.neighbors"): HEAVY,
    ("introspect/introspection/separation.py", "sklearn.manifold"): HEAVY,
    ("introspect/introspection/separation.py", "matplotlib.backends.backend_agg"): HEAVY,
    ("introspect/introspection/separation.py", "matplotlib.figure"): HEAVY,
    ("introspect/monitor/figure.py", "matplotlib.backends.backend_agg"): HEAVY,
    ("introspect/monitor/figure.py", "matplotlib.figure"): HEAVY,
}
CLI = "introspect/cli.py"  # every import of cli.py's functions: HELP (each command loads its own stage)


def _function_imports(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every import statement inside a function of ``path``."""
    found = []
    for fn in ast.walk(ast.parse(path.read_text())):
        if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for node in ast.walk(fn):
                if isinstance(node, ast.Import):
                    found += [(node.lineno, a.name) for a in node.names]
                elif isinstance(node, ast.ImportFrom):
                    found.append((node.lineno, "." * node.level + (node.module or "")))
    return sorted(set(found))


@pytest.mark.parametrize("path", sorted(SRC.rglob("*.py")), ids=lambda p: str(p.relative_to(SRC)))
def test_imports_inside_functions_are_only_the_named_ones(path):
    rel = path.relative_to(SRC).as_posix()
    late = [(line, m) for line, m in _function_imports(path) if (rel, m) not in ALLOWED]
    if rel == CLI:
        late = [(line, m) for line, m in late if not (m.startswith("introspect.") or m in ("tqdm",))]
    assert not late, f"{rel}: imports inside functions not named in ALLOWED: {late}"


def test_every_named_late_import_still_exists():
    """A stale entry would let the same import come back unnoticed."""
    present = {(p.relative_to(SRC).as_posix(), m) for p in SRC.rglob("*.py") for _, m in _function_imports(p)}
    assert set(ALLOWED) <= present, sorted(set(ALLOWED) - present)


def test_the_command_line_help_loads_no_stage():
    """HELP's reason holds: importing the CLI imports no stage and no numeric library."""
    code = ("import sys, introspect.cli; heavy = [m for m in ('torch', 'mujoco', 'matplotlib', 'sklearn', "
            "'introspect.choreographer.train', 'introspect.experiments.sweep.engine') if m in sys.modules]; "
            "print(heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]", out


HEAVY_MODULES = ("torch", "mujoco", "matplotlib", "sklearn", "scipy")


def test_every_commands_help_loads_no_heavy_library():
    """``introspect COMMAND --help`` reads only the command's config module (each stage's ``config.py``), so it
    answers at once: no torch, MuJoCo, matplotlib, scikit-learn or SciPy is imported for any command's help."""
    code = ("import contextlib, io, sys\n"
            "from introspect import cli\n"
            "for name in sorted(cli.COMMANDS):\n"
            "    with contextlib.redirect_stdout(io.StringIO()) as out:\n"
            "        try:\n"
            "            cli.main([name, '--help'])\n"
            "        except SystemExit as exc:\n"
            "            assert exc.code == 0, (name, exc.code)\n"
            "    assert '--help' in out.getvalue(), name\n"
            f"print(sorted(m for m in {HEAVY_MODULES!r} if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]", out


@pytest.mark.parametrize("package", ["introspect.introspection", "introspect.monitor"])
def test_a_lazy_package_exports_what_it_declares(package):
    """The stages whose public names load on first use: every name of ``__all__`` has a home, is the
    object its home module defines, and the type checkers' eager imports name the same set."""
    pkg = importlib.import_module(package)
    assert set(pkg._HOME) == set(pkg.__all__)
    for name, home in pkg._HOME.items():
        assert getattr(pkg, name) is getattr(importlib.import_module(home), name), name
    tree = ast.parse(Path(pkg.__file__).read_text())
    eager = {a.asname or a.name for node in ast.walk(tree) if isinstance(node, ast.If)
             for imp in node.body if isinstance(imp, ast.ImportFrom) for a in imp.names}
    assert eager == set(pkg.__all__)
    with pytest.raises(AttributeError, match="no attribute 'nothing_here'"):
        pkg.nothing_here  # noqa: B018 -- the attribute read is what is tested

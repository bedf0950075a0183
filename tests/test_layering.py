"""The layers: the product never imports analysis/, and the estimation core never
imports Drake (it runs on recorded data and tests in milliseconds)."""

import ast
import os
import subprocess
import sys

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def imported_modules(package):
    """(file, module) for every import in a package's Python files."""
    for root, _, files in os.walk(os.path.join(REPO, package)):
        for name in files:
            if not name.endswith(".py"):
                continue
            path = os.path.join(root, name)
            tree = ast.parse(open(path, encoding="utf-8").read(), path)
            for node in ast.walk(tree):
                if isinstance(node, ast.Import):
                    for alias in node.names:
                        yield os.path.relpath(path, REPO), alias.name
                elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                    yield os.path.relpath(path, REPO), node.module


@pytest.mark.parametrize("package", ["systems", "diagrams", "models"])
def test_the_product_does_not_import_analysis(package):
    bad = [(f, m) for f, m in imported_modules(package) if m.split(".")[0] == "analysis"]
    assert not bad, f"the product imports analysis/: {bad}"


def test_the_estimation_core_does_not_import_drake():
    bad = [
        (f, m)
        for f, m in imported_modules(os.path.join("systems", "estimation"))
        if m.split(".")[0] == "pydrake" or m.startswith(("diagrams", "models"))
    ]
    assert not bad, f"the estimation core imports Drake or the Drake half: {bad}"
    # And at run time: the whole core imports with pydrake blocked.
    code = (
        "import sys; sys.modules['pydrake'] = None\n"
        "import pkgutil, importlib, systems.estimation as p\n"
        "for m in pkgutil.iter_modules(p.__path__):\n"
        "    importlib.import_module(f'{p.__name__}.{m.name}')\n"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr

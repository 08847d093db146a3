"""The layout's rules: dependencies point one way; the live path stays lean; short functions.

Static checks read every module with ``ast`` (imports inside functions count too; relative
imports are resolved against the module's package). Each test reports all its violations at
once.
"""
import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import ROOT

PACKAGE = ROOT / 'train_rough_ros'
TOP = 'train_rough_ros'
# Outside libraries the core must not need: plotting, ROS, and heavy data stacks.
THIRD_PARTY = ('matplotlib', 'rclpy', 'dask', 'pyarrow', 'duckdb')
PRODUCT_SIDE = tuple(f'{TOP}.{name}' for name in ('sim', 'evaluation', 'app', 'ros', 'fleet'))
# Layer -> what its modules must not import (module name prefixes).
FORBIDDEN = {
    'estimation': PRODUCT_SIDE + THIRD_PARTY + (f'{TOP}.pipeline', f'{TOP}.analysis'),
    'analysis': PRODUCT_SIDE + THIRD_PARTY + (f'{TOP}.pipeline',),
    'pipeline': PRODUCT_SIDE + THIRD_PARTY,
    'model': PRODUCT_SIDE + THIRD_PARTY + (f'{TOP}.pipeline', f'{TOP}.estimation',
                                           f'{TOP}.analysis'),
    'io': PRODUCT_SIDE + THIRD_PARTY + (f'{TOP}.pipeline', f'{TOP}.estimation',
                                        f'{TOP}.analysis'),
}
# The shared utilities at the top import no subpackage.
UTILITIES = ('errors', 'paths', 'jit', 'checks')
MAX_FUNCTION_LINES = 60


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix('').parts)
    if parts[-1] == '__init__':
        parts.pop()
    return '.'.join(parts)


def _modules():
    return sorted(PACKAGE.rglob('*.py'))


def imported_names(path: Path):
    """(line, absolute module name) of every import in the file, relative ones resolved.

    ``from . import x`` yields both the package and ``package.x`` (x may be a submodule).
    """
    name = _module_name(path)
    package = name if path.name == '__init__.py' else name.rpartition('.')[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split('.')
                base = base[:len(base) - (node.level - 1)]
                base = '.'.join(base + ([node.module] if node.module else []))
            else:
                base = node.module
            yield node.lineno, base
            for alias in node.names:
                yield node.lineno, f'{base}.{alias.name}'


def _matches(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + '.')


def _violations(files, forbidden):
    found = set()
    for path in files:
        for line, name in imported_names(path):
            for prefix in forbidden:
                if _matches(name, prefix):
                    found.add(f'{path.relative_to(ROOT)}:{line} imports {name}')
    return sorted(found)


def test_relative_imports_resolve_to_modules_of_the_package():
    """The resolution the rules rely on: every internal import names an existing module."""
    known = {_module_name(p) for p in _modules()}
    unknown = set()
    for path in _modules():
        for line, name in imported_names(path):
            # ``from .module import function``: the name's parent is the module.
            if _matches(name, TOP) and name not in known and name.rpartition('.')[0] not in known:
                unknown.add(f'{path.relative_to(ROOT)}:{line} {name}')
    assert not unknown, 'imports of no module: ' + '; '.join(sorted(unknown))
    names = {name for _, name in imported_names(PACKAGE / 'estimation' / 'estimator.py')}
    assert f'{TOP}.model.vehicle' in names and f'{TOP}.estimation.dkf' in names


@pytest.mark.parametrize('layer', sorted(FORBIDDEN))
def test_dependencies_point_one_way(layer):
    files = sorted((PACKAGE / layer).rglob('*.py'))
    assert files, layer
    violations = _violations(files, FORBIDDEN[layer])
    assert not violations, f'{layer} must not import {", ".join(FORBIDDEN[layer])}:\n' + \
        '\n'.join(violations)


def test_shared_utilities_import_no_subpackage():
    files = [PACKAGE / f'{name}.py' for name in UTILITIES if (PACKAGE / f'{name}.py').exists()]
    subpackages = [f'{TOP}.{p.name}' for p in PACKAGE.iterdir() if (p / '__init__.py').exists()]
    violations = _violations(files, subpackages + list(THIRD_PARTY))
    assert not violations, '\n'.join(violations)


def _loaded_after_import(module: str):
    code = ('import json, sys\n'
            f'import {module}\n'
            'print(json.dumps(sorted(sys.modules)))\n')
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get('PYTHONPATH', ''))
    done = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                          text=True, timeout=120)
    if done.returncode:
        # Not an AssertionError: a broken module is not a dependency finding.
        raise RuntimeError(f'import {module} failed:\n{done.stderr[-3000:]}')
    return json.loads(done.stdout.splitlines()[-1])


LEAN = (f'{TOP}.sim', f'{TOP}.evaluation', 'matplotlib')


@pytest.mark.parametrize('module, extra', [
    (f'{TOP}.ros.node', ()),
    (f'{TOP}.pipeline.live', (f'{TOP}.app', f'{TOP}.ros', 'rclpy')),
])
def test_the_live_path_imports_neither_simulator_nor_matplotlib(module, extra):
    if module.endswith('.node'):
        pytest.importorskip('rclpy')
    loaded = _loaded_after_import(module)
    assert module in loaded
    unwanted = [m for m in loaded if any(_matches(m, p) for p in LEAN + extra)]
    assert not unwanted, f'importing {module} loads {", ".join(unwanted)}'


def _is_parser_builder(name: str) -> bool:
    return name in ('build_parser', '_build_parser') or name.endswith('_parser')


def long_functions(limit: int = MAX_FUNCTION_LINES):
    """``path:line name (n lines)`` of every function or method longer than ``limit``."""
    found = []
    for path in _modules():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and \
                    not _is_parser_builder(node.name):
                lines = node.end_lineno - node.lineno + 1
                if lines > limit:
                    found.append((str(path.relative_to(ROOT)), node.lineno, node.name, lines))
    return [f'{p}:{line} {name} ({n} lines)' for p, line, name, n in sorted(found)]


def test_long_function_finder_counts_lines_with_the_docstring(tmp_path, monkeypatch):
    """The rule's own check: 61-line functions are found, a 60-line one and a parser not."""
    def function(name, lines, indent=''):
        body = ['"""Docstring."""'] + ['x = 1'] * (lines - 3) + ['return x']
        return [f'{indent}def {name}():'] + [f'{indent}    {line}' for line in body] + ['']
    source = (function('long', 61) + function('short', 60) + function('build_parser', 80) +
              ['class A:'] + function('method', 61, indent='    '))
    package = tmp_path / 'train_rough_ros'
    package.mkdir()
    (package / 'm.py').write_text('\n'.join(source))
    monkeypatch.setattr(sys.modules[__name__], 'PACKAGE', package)
    monkeypatch.setattr(sys.modules[__name__], 'ROOT', tmp_path)
    method_line = source.index('    def method():') + 1
    assert long_functions() == ['train_rough_ros/m.py:1 long (61 lines)',
                                f'train_rough_ros/m.py:{method_line} method (61 lines)']


def test_no_function_is_longer_than_60_lines():
    offenders = long_functions()
    assert not offenders, (f'{len(offenders)} functions longer than {MAX_FUNCTION_LINES} '
                           'lines (argument parsers excepted):\n' + '\n'.join(offenders))

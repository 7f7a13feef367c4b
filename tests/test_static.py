"""Static checks of the whole repository, run by ``make test`` like ros2/demos' flake8 and mypy tests.

ruff and mypy run with the configuration in ``pyproject.toml`` (strict mypy on ``ftrc_core``); the
checks no linter rule expresses are walked here with :mod:`ast` and :mod:`tokenize`: the size of
functions and modules, the form and number of ``type: ignore`` comments, and the imports of the
ROS-free core.  Each checker is a pure function over source text, tested on scratch sources below
so that a check that can no longer fail is noticed.
"""

from __future__ import annotations

import ast
import io
import os
import re
import subprocess
import sys
import tokenize
import tomllib
from collections.abc import Iterator
from pathlib import Path

import pytest

from .conftest import REPO

MAX_FUNCTION_LINES = 60
MAX_MODULE_LINES = 400
MAX_TYPE_IGNORES = 10
# The folders whose functions and modules are held to the size limits.
SIZED = ('src', 'scripts', 'bench')
# Folders under the repository that hold no project source.
NOT_SOURCE = frozenset({'.git', '.venv', 'ros2_ws', 'out', '.mypy_cache', '.ruff_cache', '.hypothesis',
                        '.pytest_cache', '__pycache__', 'build'})
CORE = REPO / 'src' / 'ftrc_core' / 'ftrc_core'
# Top-level modules of ROS 2, its bag formats and its viewers; message packages match the suffixes.
ROS_MODULES = frozenset({'rclpy', 'rosbags', 'rosbag2_py', 'rosidl_runtime_py', 'rosidl_parser', 'rmw',
                         'rpyutils', 'ament_index_python', 'launch', 'launch_ros', 'mcap', 'mcap_ros2',
                         'foxglove', 'foxglove_websocket', 'std_msgs', 'rcl_interfaces',
                         'builtin_interfaces'})
ROS_SUFFIXES = ('_msgs', '_interfaces', '_srvs')
# The packages above the core (architecture.md: nothing imports upwards).
UPPER_PACKAGES = frozenset({'ftrc_ros', 'ftrc_agent', 'ftrc_adversary', 'ftrc_monitor', 'ftrc_viewer',
                            'ftrc_runner', 'ftrc_cli'})
IGNORE = re.compile(r'#\s*type:\s*ignore(?P<rest>.*)$')
WELL_FORMED_IGNORE = re.compile(r'\[[a-z][a-z-]*(,\s*[a-z][a-z-]*)*\]\s+#\s*\S')


def python_files(*roots: Path) -> Iterator[Path]:
    """Every ``.py`` file under ``roots``, not descending into the folders that hold no project source."""
    for root in roots:
        for folder, children, files in os.walk(root):
            children[:] = sorted(c for c in children if c not in NOT_SOURCE and not c.endswith('.egg-info'))
            yield from (Path(folder) / name for name in sorted(files) if name.endswith('.py'))


def run_tool(*args: str) -> subprocess.CompletedProcess[str]:
    """Run a tool of the venv (``python -m <tool>``) in the repository root."""
    return subprocess.run([sys.executable, '-m', *args], cwd=REPO, capture_output=True, text=True,
                          timeout=300, check=False)


def size_violations(source: str, where: str) -> list[str]:
    """The module if it is over :data:`MAX_MODULE_LINES` physical lines, and every function (from its
    first decorator to its last line) over :data:`MAX_FUNCTION_LINES`."""
    found = []
    lines = len(source.splitlines())
    if lines > MAX_MODULE_LINES:
        found.append(f'{where}: module of {lines} lines (at most {MAX_MODULE_LINES})')
    for node in ast.walk(ast.parse(source, where)):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            first = min([node.lineno, *(d.lineno for d in node.decorator_list)])
            length = (node.end_lineno or node.lineno) - first + 1
            if length > MAX_FUNCTION_LINES:
                found.append(f'{where}:{node.lineno}: {node.name} has {length} lines '
                             f'(at most {MAX_FUNCTION_LINES})')
    return found


def type_ignores(source: str, where: str) -> list[tuple[str, bool]]:
    """Every ``type: ignore`` comment (not text in a string) as (location and text, well formed):
    well formed is ``# type: ignore[code]  # reason``."""
    found = []
    for token in tokenize.generate_tokens(io.StringIO(source).readline):
        match = IGNORE.search(token.string) if token.type == tokenize.COMMENT else None
        if match:
            found.append((f'{where}:{token.start[0]}: {token.string}',
                          WELL_FORMED_IGNORE.match(match['rest']) is not None))
    return found


def imported_modules(source: str, where: str) -> Iterator[tuple[int, str]]:
    """(line, module) of every absolute import, and of every ``importlib.import_module`` or
    ``__import__`` call with a literal name."""
    for node in ast.walk(ast.parse(source, where)):
        if isinstance(node, ast.Import):
            yield from ((node.lineno, alias.name) for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.lineno, node.module
        elif (isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant)
              and isinstance(node.args[0].value, str)
              and ast.unparse(node.func) in ('importlib.import_module', 'import_module', '__import__')):
            yield node.lineno, node.args[0].value


def forbidden_core_imports(source: str, where: str) -> list[str]:
    """The imports of a core module that reach ROS or a package above the core."""
    found = []
    for line, module in imported_modules(source, where):
        top = module.split('.')[0]
        if top in ROS_MODULES or top.endswith(ROS_SUFFIXES) or top in UPPER_PACKAGES:
            found.append(f'{where}:{line}: imports {module}')
    return found


def _relative(path: Path) -> str:
    return str(path.relative_to(REPO))


# --- the repository -------------------------------------------------------------------------------

def test_ruff_is_clean() -> None:
    result = run_tool('ruff', 'check', '--output-format', 'concise', '.')
    print(result.stdout, result.stderr)
    assert result.returncode == 0, f'ruff check found:\n{result.stdout}{result.stderr}'


def test_mypy_is_clean() -> None:
    result = run_tool('mypy')
    print(result.stdout, result.stderr)
    assert result.returncode == 0, f'mypy found:\n{result.stdout}{result.stderr}'


def test_mypy_checks_every_module() -> None:
    """No module is let off: an ``ignore_errors`` override would hide its errors from the test above."""
    config = tomllib.loads((REPO / 'pyproject.toml').read_text(encoding='utf-8'))
    overrides = config['tool']['mypy'].get('overrides', [])
    excused = [o['module'] for o in overrides if o.get('ignore_errors')]
    assert not excused, f'mypy ignores the errors of {excused}'


def test_functions_and_modules_are_short() -> None:
    found = [v for path in python_files(*(REPO / d for d in SIZED))
             for v in size_violations(path.read_text(encoding='utf-8'), _relative(path))]
    assert not found, '\n'.join(found)


def test_type_ignores_name_a_code_and_a_reason_and_are_few() -> None:
    found = [i for path in python_files(REPO)
             for i in type_ignores(path.read_text(encoding='utf-8'), _relative(path))]
    bare = [where for where, well_formed in found if not well_formed]
    assert not bare, 'write `# type: ignore[code]  # reason`:\n' + '\n'.join(bare)
    assert len(found) <= MAX_TYPE_IGNORES, (f'{len(found)} type: ignore comments (at most '
                                            f'{MAX_TYPE_IGNORES}):\n' + '\n'.join(w for w, _ in found))


def test_core_imports_no_ros_module() -> None:
    paths = list(python_files(CORE))
    assert len(paths) > 10, f'the core is not where this test looks: {CORE}'
    found = [v for path in paths
             for v in forbidden_core_imports(path.read_text(encoding='utf-8'), _relative(path))]
    assert not found, '\n'.join(found)


# --- each checker finds what it is there to find --------------------------------------------------

def test_ruff_and_mypy_report_a_scratch_error(tmp_path: Path) -> None:
    scratch = tmp_path / 'scratch.py'
    scratch.write_text('import os\n\nx: int = "text"\n')
    ruff = run_tool('ruff', 'check', '--no-cache', '--output-format', 'concise', str(scratch))
    assert ruff.returncode == 1 and 'F401' in ruff.stdout, ruff.stdout + ruff.stderr
    mypy = run_tool('mypy', '--cache-dir', '/dev/null', '--follow-imports', 'skip', str(scratch))
    assert mypy.returncode == 1 and '[assignment]' in mypy.stdout, mypy.stdout + mypy.stderr


@pytest.mark.parametrize(('body', 'expected'), [(MAX_FUNCTION_LINES - 2, 0), (MAX_FUNCTION_LINES - 1, 1)])
def test_size_check_counts_every_line_of_a_function(body: int, expected: int) -> None:
    # The decorator and the def line count: a body of MAX_FUNCTION_LINES - 1 lines makes one too many.
    source = '@decorator\ndef f():\n' + '    x = 1\n' * body
    assert len(size_violations(source, 'scratch.py')) == expected


def test_size_check_finds_a_long_module_and_a_long_method() -> None:
    method = '    def m(self):\n' + '        pass\n' * MAX_FUNCTION_LINES
    source = 'class C:\n' + method + '\n' * (MAX_MODULE_LINES - MAX_FUNCTION_LINES)
    found = size_violations(source, 'scratch.py')
    assert len(found) == 2 and 'module of' in found[0] and ': m has' in found[1], found


def test_type_ignore_check_reads_comments_only() -> None:
    source = ('a = 1  # type: ignore[assignment]  # the reason\n'
              'b = 2  # type: ignore[assignment]\n'
              'c = 3  # type: ignore  # a reason but no code\n'
              "d = '# type: ignore'\n")
    assert [ok for _, ok in type_ignores(source, 'scratch.py')] == [True, False, False]


def test_core_import_check_finds_ros_and_upward_imports() -> None:
    source = ('import numpy\nimport rclpy.node\nfrom std_msgs.msg import Float64\nimport geometry_msgs\n'
              'from ftrc_ros import qos\nfrom . import bank\nimport importlib\n'
              "importlib.import_module('rosbags.highlevel')\n")
    found = forbidden_core_imports(source, 'scratch.py')
    assert [f.split(': imports ')[1] for f in found] == ['rclpy.node', 'std_msgs.msg', 'geometry_msgs',
                                                         'ftrc_ros', 'rosbags.highlevel']

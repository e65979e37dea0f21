"""Which tests belong to the integration tier, read from the test sources (``python tests/tiers.py`` lists them).

A test is an integration test when it -- its body, the module-level functions it calls or names, the fixtures
it requests (from its module and the conftest.py files above it, autouse ones included) and the helpers it
imports from tests/ -- does any of:

- starts a process: names ``subprocess``, ``multiprocessing`` or ``Popen``, or ``os.fork``, or passes
  ``workers=`` / ``num_workers=`` a count above 1 or a variable (a library's process pool, DataLoader workers);
- runs a command line of ``dvc``, ``git``, ``torchrun`` or ``python``: a list or tuple literal whose first
  element is that string (or ``sys.executable``);
- runs a whole stage: calls ``main``, ``run``, ``train`` or ``detect`` of a stage module (``stages.<name>``
  run by a ``cmd:`` of dvc.yaml), or ``importlib.import_module(...).main(...)``, or lists stage modules (to
  run them in a loop).

Such a test must carry the ``integration`` marker: a module-level ``pytestmark`` that holds
``pytest.mark.integration``, or an ``@pytest.mark.integration`` decorator. tests/test_tiers.py checks it, so
``-m "not integration"`` (the fast tier) stays pure functions.
"""

from __future__ import annotations

import ast
import re
import sys
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TESTS = ROOT / "tests"

PROCESS_NAMES = frozenset({"subprocess", "multiprocessing", "Popen"})
COMMANDS = frozenset({"dvc", "git", "torchrun", "python", "python3"})
STAGE_ENTRIES = frozenset({"main", "run", "train", "detect"})
WORKER_ARGS = frozenset({"workers", "num_workers"})  # a library's process pool / DataLoader workers


@cache
def stage_modules() -> frozenset[str]:
    """The ``stages.<name>`` modules that a ``cmd:`` of dvc.yaml runs."""
    return frozenset(re.findall(r"python -m (stages\.\w+)", (ROOT / "dvc.yaml").read_text()))


def _is_integration_mark(node: ast.AST) -> bool:
    return any(isinstance(n, ast.Attribute) and n.attr == "integration" for n in ast.walk(node))


def _is_fixture(fn: ast.FunctionDef) -> bool:
    for dec in fn.decorator_list:
        target = dec.func if isinstance(dec, ast.Call) else dec
        if isinstance(target, ast.Attribute) and target.attr == "fixture":
            return True
    return False


def _is_autouse(fn: ast.FunctionDef) -> bool:
    return any(isinstance(dec, ast.Call) and any(k.arg == "autouse" and isinstance(k.value, ast.Constant) and k.value.value
                                                 for k in dec.keywords)  # fmt: skip
               for dec in fn.decorator_list)  # fmt: skip


def _params(fn: ast.FunctionDef) -> list[str]:
    return [a.arg for a in (*fn.args.posonlyargs, *fn.args.args, *fn.args.kwonlyargs)]


@dataclass
class Module:
    """One parsed source file under tests/: its functions, fixtures, stage-module names and test helpers."""

    path: Path
    tree: ast.Module
    functions: dict[str, ast.FunctionDef] = field(default_factory=dict)
    stage_names: set[str] = field(default_factory=set)  # names bound to a stage module
    imported: dict[str, tuple[Path, str]] = field(default_factory=dict)  # name -> (tests/ helper file, its name)
    marked: bool = False  # module-level pytestmark holds integration

    @property
    def fixtures(self) -> dict[str, ast.FunctionDef]:
        return {n: f for n, f in self.functions.items() if _is_fixture(f)}


def _helper_file(module: str, near: Path) -> Path | None:
    """The file under tests/ that ``import module`` from ``near`` loads (None: not a tests/ helper)."""
    if module.startswith("tests."):
        path = ROOT.joinpath(*module.split(".")).with_suffix(".py")
    else:  # a helper beside the test (pytest puts the test's folder on sys.path)
        path = near.parent.joinpath(*module.split(".")).with_suffix(".py")
    return path if path.is_file() else None


@cache
def parse(path: Path) -> Module:
    tree = ast.parse(path.read_text(), filename=str(path))
    mod = Module(path, tree)
    for node in tree.body:
        if isinstance(node, ast.FunctionDef):
            mod.functions[node.name] = node
        elif isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "pytestmark" for t in node.targets):
            mod.marked = _is_integration_mark(node.value)
    stages = stage_modules()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            for alias in node.names:
                if f"{node.module}.{alias.name}" in stages:
                    mod.stage_names.add(alias.asname or alias.name)
                elif (helper := _helper_file(node.module, path)) is not None:
                    mod.imported[alias.asname or alias.name] = (helper, alias.name)
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name in stages and alias.asname:
                    mod.stage_names.add(alias.asname)
    return mod


def _first_is_command(node: ast.List | ast.Tuple) -> bool:
    if not node.elts:
        return False
    first = node.elts[0]
    if isinstance(first, ast.Constant) and isinstance(first.value, str):
        return first.value in COMMANDS
    return isinstance(first, ast.Attribute) and first.attr == "executable" and isinstance(first.value, ast.Name) \
        and first.value.id == "sys"  # fmt: skip


def _stage_call(node: ast.Call, mod: Module) -> bool:
    func = node.func
    if not isinstance(func, ast.Attribute) or func.attr not in STAGE_ENTRIES:
        return False
    owner = func.value
    if isinstance(owner, ast.Name):
        return owner.id in mod.stage_names
    if isinstance(owner, ast.Attribute):  # stages.infer_stereo.main(...)
        return ast.unparse(owner) in stage_modules()
    if isinstance(owner, ast.Call) and func.attr == "main":  # importlib.import_module(module).main(...)
        name = owner.func.attr if isinstance(owner.func, ast.Attribute) else getattr(owner.func, "id", "")
        return name == "import_module"
    return False


def _more_than_one(value: ast.expr) -> bool:
    """``workers=2``, or ``workers=workers`` (a parameter: a parametrized count, a helper's argument); not
    ``workers=1`` nor an attribute (``args.workers``: a command line's, 0 unless given)."""
    if isinstance(value, ast.Constant):
        return isinstance(value.value, int) and value.value > 1
    return isinstance(value, ast.Name)


def direct_reasons(fn: ast.FunctionDef, mod: Module) -> list[str]:
    """What ``fn``'s own body (nested functions included) does that makes it an integration test."""
    reasons = []
    for node in ast.walk(fn):
        if isinstance(node, ast.Name) and node.id in PROCESS_NAMES:
            reasons.append(node.id)
        elif isinstance(node, ast.Attribute) and (node.attr in PROCESS_NAMES or node.attr == "fork"):
            reasons.append(ast.unparse(node))
        elif isinstance(node, ast.List | ast.Tuple) and _first_is_command(node):
            reasons.append(f"runs {ast.unparse(node.elts[0])}")
        elif isinstance(node, ast.List | ast.Tuple) and any(isinstance(e, ast.Name) and e.id in mod.stage_names
                                                             for e in node.elts):  # fmt: skip
            reasons.append(f"runs the stages {ast.unparse(node)}")  # for stage in (synthesize, ingest): stage.main()
        elif isinstance(node, ast.Call) and _stage_call(node, mod):
            reasons.append(f"runs stage {ast.unparse(node.func)}")
        elif isinstance(node, ast.keyword) and node.arg in WORKER_ARGS and _more_than_one(node.value):
            reasons.append(f"starts worker processes ({ast.unparse(node)})")
    return sorted(set(reasons))


def _conftests(path: Path) -> list[Module]:
    """The conftest.py modules that apply to the test file ``path``, nearest first."""
    out = []
    folder = path.parent
    while folder == TESTS or TESTS in folder.parents:
        if (folder / "conftest.py").is_file() and folder / "conftest.py" != path:
            out.append(parse(folder / "conftest.py"))
        folder = folder.parent
    return out


def _resolve_fixture(name: str, test_file: Path) -> tuple[Module, ast.FunctionDef] | None:
    for mod in (parse(test_file), *_conftests(test_file)):
        if name in mod.fixtures:
            return mod, mod.fixtures[name]
    return None


def reasons(mod: Module, fn: ast.FunctionDef, test_file: Path | None = None) -> list[str]:
    """Why the function ``fn`` of ``mod`` is an integration test (empty: it is not), following what it calls,
    names and requests (fixtures are resolved from ``test_file``, the test module)."""
    test_file = test_file or mod.path
    seen: set[tuple[Path, str]] = set()
    found: set[str] = set()
    todo: list[tuple[Module, ast.FunctionDef, str]] = [(mod, fn, fn.name)]
    for m in (parse(test_file), *_conftests(test_file)):
        todo += [(m, f, f"autouse fixture {n}") for n, f in m.fixtures.items() if _is_autouse(f)]
    while todo:
        m, f, via = todo.pop()
        if (m.path, f.name) in seen:
            continue
        seen.add((m.path, f.name))
        found.update(f"{via}: {r}" if via != fn.name else r for r in direct_reasons(f, m))
        for node in ast.walk(f):
            if isinstance(node, ast.Name) and node.id != f.name:
                if node.id in m.functions:
                    todo.append((m, m.functions[node.id], node.id))
                elif node.id in m.imported:
                    helper_file, name = m.imported[node.id]
                    helper = parse(helper_file)
                    if name in helper.functions:
                        todo.append((helper, helper.functions[name], f"{helper_file.name}:{name}"))
        if _is_fixture(f) or f is fn:
            for param in _params(f):
                if (hit := _resolve_fixture(param, test_file)) is not None:
                    todo.append((*hit, f"fixture {param}"))
    return sorted(found)


def is_marked(mod: Module, fn: ast.FunctionDef) -> bool:
    return mod.marked or any(_is_integration_mark(dec) for dec in fn.decorator_list)


def test_files() -> list[Path]:
    return sorted(p for p in TESTS.rglob("test_*.py") if "__pycache__" not in p.parts)


def integration_tests() -> dict[str, tuple[bool, list[str]]]:
    """``{"tests/x/test_y.py::test_z": (marked integration, why it is an integration test)}`` for every test
    that is an integration test or is marked as one."""
    out = {}
    for path in test_files():
        mod = parse(path)
        for name, fn in mod.functions.items():
            if not name.startswith("test_"):
                continue
            why = reasons(mod, fn)
            if why or is_marked(mod, fn):
                out[f"{path.relative_to(ROOT).as_posix()}::{name}"] = (is_marked(mod, fn), why)
    return out


if __name__ == "__main__":
    for test, (marked, why) in integration_tests().items():
        print(f"{'ok  ' if marked or not why else 'MISS'} {test}: {'; '.join(why) or '(marked)'}")
    sys.exit(0)

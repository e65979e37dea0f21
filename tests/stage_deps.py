"""The project modules each DVC stage runs: the static import closure of its ``python -m stages.<name>``.

``python tests/stage_deps.py`` prints, for every stage of ``dvc.yaml``, the project files its code
imports (transitively, including package ``__init__`` files and imports inside functions), which is
what its ``deps:`` must cover. ``tests/test_stage_deps.py`` checks ``dvc.yaml`` against it.
"""

from __future__ import annotations

import ast
import re
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("pipeline", "stages")
_MODULE_CMD = re.compile(r"python(?:3(?:\.\d+)?)?\s+-m\s+(stages(?:\.\w+)+)")


def module_file(name: str, root: Path = ROOT) -> Path | None:
    """The file of project module ``name`` (``a.b`` -> ``a/b.py`` or ``a/b/__init__.py``), or None."""
    base = root.joinpath(*name.split("."))
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def _imported_names(path: Path, module: str) -> set[str]:
    """Dotted names of every module ``path`` (module ``module``) imports, anywhere in its body."""
    is_package = path.name == "__init__.py"
    package = module if is_package else module.rpartition(".")[0]
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[: len(parts) - node.level + 1])
                target = f"{base}.{node.module}" if node.module else base
            else:
                target = node.module or ""
            names.add(target)
            names.update(f"{target}.{alias.name}" for alias in node.names)  # `from pkg import submodule`
    return names


def import_closure(module: str, root: Path = ROOT) -> set[str]:
    """Repository-relative paths of every project file that importing ``module`` executes."""
    seen: set[str] = set()
    files: set[str] = set()
    todo = [module]
    while todo:
        name = todo.pop()
        if name in seen or name.split(".")[0] not in PACKAGES:
            continue
        seen.add(name)
        parts = name.split(".")
        todo.extend(".".join(parts[:i]) for i in range(1, len(parts)))  # parent packages run first
        path = module_file(name, root)
        if path is None:
            continue  # an attribute imported from a module, not a module itself
        files.add(path.relative_to(root).as_posix())
        todo.extend(_imported_names(path, name))
    return files


def stage_modules(dvc_yaml: Path = ROOT / "dvc.yaml") -> dict[str, str]:
    """``{stage name: module}`` for every stage whose command runs ``python -m stages.<name>``."""
    stages = yaml.safe_load(dvc_yaml.read_text())["stages"]
    out: dict[str, str] = {}
    for name, stage in stages.items():
        body = stage.get("do", stage)
        match = _MODULE_CMD.search(body["cmd"] if isinstance(body["cmd"], str) else " ".join(body["cmd"]))
        if match:
            out[name] = match.group(1)
    return out


def code_deps(dvc_yaml: Path = ROOT / "dvc.yaml") -> dict[str, list[str]]:
    """``{stage name: [declared deps inside the project's packages]}`` (templated paths left out)."""
    stages = yaml.safe_load(dvc_yaml.read_text())["stages"]
    return {
        name: [d.rstrip("/") for d in stage.get("do", stage).get("deps", []) if d.split("/")[0] in PACKAGES]
        for name, stage in stages.items()
    }


def covered(path: str, deps: list[str]) -> bool:
    """Whether ``path`` is one of ``deps`` or inside a directory of ``deps``."""
    return any(path == d or path.startswith(d + "/") for d in deps)


def main() -> None:
    for stage, module in stage_modules().items():
        print(f"{stage}:")
        for path in sorted(import_closure(module)):
            print(f"  - {path}")


if __name__ == "__main__":
    sys.exit(main())

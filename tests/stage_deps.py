"""The project modules each DVC stage runs: the static import closure of its ``python -m stages.<name>``.

``python tests/stage_deps.py`` prints, for every stage of ``dvc.yaml``, the project files its code
imports (transitively, including package ``__init__`` files and imports inside functions), which is
what its ``deps:`` must cover. ``tests/test_stage_deps.py`` checks ``dvc.yaml`` against it.

After a change to what a stage imports, bring every stage's code deps in ``dvc.yaml`` up to date with

    python -m tests.stage_deps --write

It rewrites only the ``deps:`` entries inside ``pipeline/`` and ``stages/`` (the data deps, written by
hand, stay first and as they are; a package folder whose every module the stage imports is written as
the folder, which DVC records as one entry of ``dvc.lock``) and lays the list out one package per line.
``--check`` exits non-zero when ``dvc.yaml`` is not what ``--write`` would make of it (the test does the
same).
"""

from __future__ import annotations

import argparse
import ast
import json
import re
import sys
from functools import cache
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
    return set(_names_in_source(path.read_text(), str(path), module, path.name == "__init__.py"))


@cache  # keyed by the source text: a file edited (or a test's own tree) is parsed afresh
def _names_in_source(text: str, filename: str, module: str, is_package: bool) -> frozenset[str]:
    package = module if is_package else module.rpartition(".")[0]
    names: set[str] = set()
    for node in ast.walk(ast.parse(text, filename=filename)):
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
    return frozenset(names)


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


def is_code(dep: str) -> bool:
    """Whether a ``deps:`` entry is a project module or package (not data, not templated)."""
    return dep.split("/")[0] in PACKAGES


def package_files(folder: str, root: Path = ROOT) -> list[str]:
    """Repository-relative paths of the modules under ``folder`` (what a folder dep of it covers)."""
    return sorted(f.relative_to(root).as_posix() for f in (root / folder).rglob("*.py"))


def code_entries(closure: set[str], root: Path = ROOT) -> list[str]:
    """The code deps of a stage whose modules are ``closure``: its files, except that a package folder
    (the folder of a module below ``pipeline/``) whose every module is in ``closure`` is one entry. Ordered by folder, then name."""
    candidates = sorted({f.rpartition("/")[0] for f in closure if f.count("/") >= 2})
    folders = [d for d in candidates if set(package_files(d, root)) <= closure]
    files = [f for f in closure if not covered(f, folders)]
    return sorted(folders + files, key=lambda d: (d if d in folders else d.rpartition("/")[0], d))


WIDTH = 120


def _flow(data: list[str], code: list[str], indent: int, root: Path = ROOT) -> str:
    """``deps: [...]``: the data deps quoted from the key's line on, then one line per code folder, each
    wrapped at ``WIDTH`` (the text starts at the key: the caller's line already holds the indentation)."""
    pad = " " * (indent + 2)
    groups: list[list[str]] = [[json.dumps(d) for d in data]] if data else []
    by_folder: dict[str, list[str]] = {}
    for dep in code:
        by_folder.setdefault(dep if (root / dep).is_dir() else dep.rpartition("/")[0], []).append(dep)
    groups += by_folder.values()
    lines = [" " * indent + "deps: ["]
    for n, group in enumerate(groups):
        if n or not data:
            lines.append(pad)
        for item in group:
            if lines[-1].strip() not in ("", "deps: [") and len(lines[-1]) + len(item) + 2 > WIDTH:
                lines[-1] = lines[-1].rstrip()
                lines.append(pad)
            lines[-1] += item + ", "
        lines[-1] = lines[-1].rstrip()
    if len(lines) == 1:
        return "deps: []"
    lines[-1] = lines[-1].rstrip(",") + "]"
    if not data:
        lines[:2] = [lines[0] + "\n" + lines[1]]
    return "\n".join(lines)[indent:]


def render(text: str, root: Path = ROOT) -> str:
    """``dvc.yaml`` text with each stage's code deps set to its import closure (see the module docstring)."""
    doc = yaml.compose(text)
    stages = next(v for k, v in doc.value if k.value == "stages")
    edits: list[tuple[int, int, str]] = []
    for key, node in stages.value:
        body = next((v for k, v in node.value if k.value == "do"), node)
        fields = {k.value: (k, v) for k, v in body.value}
        cmd = yaml.safe_load(yaml.serialize(fields["cmd"][1]))
        match = _MODULE_CMD.search(cmd if isinstance(cmd, str) else " ".join(cmd))
        if not match:
            continue
        declared = yaml.safe_load(yaml.serialize(fields["deps"][1])) or [] if "deps" in fields else []
        data = [d for d in declared if not is_code(d)]
        code = code_entries(import_closure(match.group(1), root), root)
        if "deps" in fields:
            k, v = fields["deps"]
            if v.start_mark.index < k.end_mark.index:
                raise ValueError(f"dvc.yaml: the deps of stage {key.value!r} are a YAML alias: write them out")
            end = v.end_mark.index if v.flow_style or not v.value else v.value[-1].end_mark.index
            edits.append((k.start_mark.index, end, _flow(data, code, k.start_mark.column, root)))
        else:
            k, v = fields["cmd"]
            pad = " " * k.start_mark.column
            edits.append((v.end_mark.index, v.end_mark.index, "\n" + pad + _flow(data, code, len(pad), root)))
    for start, end, new in sorted(edits, reverse=True):
        text = text[:start] + new + text[end:]
    return text


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--write", action="store_true", help="rewrite the code deps of dvc.yaml")
    mode.add_argument("--check", action="store_true", help="exit 1 when dvc.yaml's code deps are not current")
    args = parser.parse_args(argv)
    path = ROOT / "dvc.yaml"
    if args.write or args.check:
        text = path.read_text()
        new = render(text)
        if args.check:
            print("dvc.yaml deps are current" if new == text else "dvc.yaml deps are stale: python -m tests.stage_deps --write")
            return int(new != text)
        if new != text:
            path.write_text(new)
        print(f"{'rewrote' if new != text else 'unchanged'}: {path.relative_to(ROOT)}")
        return 0
    for stage, module in stage_modules().items():
        print(f"{stage}:")
        for path in sorted(import_closure(module)):
            print(f"  - {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

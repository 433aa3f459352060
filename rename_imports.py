#!/usr/bin/env python3
"""Rewrite imports of the deleted ``pantograph_control.core.config`` to ``core.schema`` / ``core.settings``.

Issue 18 merged ``config.py``, ``schema.py`` and ``settings.py`` into ``schema.py`` (the declaration
mechanism and the checks) and ``settings.py`` (the loaded values and the parameter files). Run from
the repository root, after merging a branch written against the old modules::

    python rename_imports.py            # rewrite in place, print the files changed
    python rename_imports.py --check    # exit 1 if something is left to rewrite

It is idempotent. In ``.py`` files every ``from pantograph_control.core.config import ...`` (one line
or parenthesised, at any indentation) is split by name into the two modules, merged into an import
of that module already in the same block; in ``.py`` and ``.md`` files every one-line import of a
code snippet, every import inside a string (``python -c`` code) and every dotted reference
``pantograph_control.core.config.NAME`` (docstrings, docs) is rewritten too. A name neither module
has any more is reported and left alone.
"""

from __future__ import annotations

import argparse
import ast
import re
import sys
from pathlib import Path

OLD = "pantograph_control.core.config"
SCHEMA = "pantograph_control.core.schema"
SETTINGS = "pantograph_control.core.settings"

#: Where each name of the old config.py lives now.
MODULE_OF = {
    **dict.fromkeys(("ConfigError", "require_finite", "require_positive", "require_int", "finite_vector3",
                     "finite_floats3", "mapping_to_dataclass", "dataclass_to_mapping"), SCHEMA),
    **dict.fromkeys(("GRAVITY_M_S2", "MAX_PAYLOAD_KG", "PACKAGE_NAME", "DEFAULT_CONFIG", "require_payload_kg",
                     "Geometry", "LumpedMasses", "TABLE1_MASSES", "Rates", "ActuatorLimits", "find_share_file",
                     "ALL_NODES_SECTION", "read_parameter_file", "read_parameter_sections", "section_applies",
                     "read_parameter_files", "flatten_parameters", "_source_tree_root", "_deep_merge",
                     "_undotted"), SETTINGS),
}
ROOTS = ("pantograph_control", "pantograph_sim", "bench", "launch", "test", "docs", "tools")
TOP_FILES = ("setup.py", "README.md")
DOTTED = re.compile(re.escape(OLD) + r"\.(\w+)")
ONE_LINE = re.compile(r"^(?P<indent>[ \t]*)from " + re.escape(OLD) + r" import (?P<names>[\w ,]+?)"
                      r"(?P<comment>[ \t]*#.*)?$", re.M)
INLINE = re.compile(r"from " + re.escape(OLD) + r" import (\w+(?:, \w+)*)")
WIDTH = 110


def module_name(path: Path) -> str:
    return ".".join(path.with_suffix("").parts)


def ordered(names: list[str]) -> list[str]:
    """isort's order: CONSTANTS, Classes, functions, each alphabetical."""
    def kind(text: str) -> tuple:
        name = text.split(" as ")[0].lstrip("_")
        return (0 if name.isupper() else 1 if name[:1].isupper() else 2, text)
    return sorted(dict.fromkeys(names), key=kind)


def statement(indent: str, module: str, names: list[str], comment: str = "") -> str:
    """``from module import names`` on one line if it fits, else one name per line in parentheses."""
    names = ordered(names)
    line = f"{indent}from {module} import {', '.join(names)}{comment}"
    if len(line) <= WIDTH or len(names) == 1:
        return line
    body = "".join(f"{indent}    {name},\n" for name in names)
    return f"{indent}from {module} import ({comment}\n{body}{indent})"


def alias_text(alias: ast.alias) -> str:
    return alias.name if alias.asname is None else f"{alias.name} as {alias.asname}"


def split_names(names: list[str], unknown: set[str]) -> dict[str, list[str]]:
    """``{target module: names}`` in their order; names no module has go to ``unknown``."""
    out: dict[str, list[str]] = {SCHEMA: [], SETTINGS: []}
    for text in names:
        target = MODULE_OF.get(text.split(" as ")[0].strip())
        if target is None:
            unknown.add(text)
            target = OLD
        out.setdefault(target, []).append(text)
    return {target: group for target, group in out.items() if group}


def blocks(tree: ast.AST):
    """Every list of statements (module body, function bodies, if/try branches)."""
    for node in ast.walk(tree):
        for name in ("body", "orelse", "finalbody"):
            value = getattr(node, name, None)
            if isinstance(value, list) and value and isinstance(value[0], ast.stmt):
                yield value


def trailing_comment(lines: list[str], stmt: ast.stmt) -> str:
    """The comment after a one-line import, or after the ``(`` or ``)`` of a parenthesised one."""
    first, last = lines[stmt.lineno - 1], lines[stmt.end_lineno - 1]
    for line in ((first,) if stmt.lineno == stmt.end_lineno else (first, last)):
        found = re.search(r"[ \t]*#.*$", line.rstrip("\n"))
        if found:
            return found.group(0)
    return ""


def rewrite_python(text: str, own_module: str, unknown: set[str]) -> str:
    tree = ast.parse(text)
    lines = text.splitlines(keepends=True)
    edits: dict[int, tuple[int, str]] = {}  # first line (0-based) -> (last line, new text)
    for body in blocks(tree):
        old = [s for s in body if isinstance(s, ast.ImportFrom) and s.module == OLD and s.level == 0]
        if not old:
            continue
        existing = {s.module: s for s in body if isinstance(s, ast.ImportFrom) and s.level == 0
                    and s.module in (SCHEMA, SETTINGS)}
        added: dict[str, list[str]] = {}
        for stmt in old:
            indent = re.match(r"[ \t]*", lines[stmt.lineno - 1]).group(0)
            comment = trailing_comment(lines, stmt)
            new_lines = []
            for target, names in split_names([alias_text(a) for a in stmt.names], unknown).items():
                names = [n for n in names if not (target == own_module and " as " not in n)]
                if names and target in existing:
                    added.setdefault(target, []).extend(names)
                elif names:
                    new_lines.append(statement(indent, target, names, comment) + "\n")
            edits[stmt.lineno - 1] = (stmt.end_lineno - 1, "".join(new_lines))
        for target, names in added.items():
            stmt = existing[target]
            indent = re.match(r"[ \t]*", lines[stmt.lineno - 1]).group(0)
            have = [alias_text(a) for a in stmt.names]
            merged = have + [n for n in names if n not in have]
            edits[stmt.lineno - 1] = (stmt.end_lineno - 1,
                                      statement(indent, target, merged, trailing_comment(lines, stmt)) + "\n")
    for first in sorted(edits, reverse=True):
        last, new = edits[first]
        lines[first:last + 1] = [new] if new else []
    return "".join(lines)


def rewrite_text(text: str, unknown: set[str]) -> str:
    """One-line imports (code snippets in docs) and dotted references."""

    def one_line(match: re.Match) -> str:
        names = [n.strip() for n in match.group("names").split(",") if n.strip()]
        parts = split_names(names, unknown)
        comment = match.group("comment") or ""
        return "\n".join(statement(match.group("indent"), target, group, comment) for target, group in parts.items())

    def dotted(match: re.Match) -> str:
        target = MODULE_OF.get(match.group(1))
        if target is None:
            unknown.add(match.group(1))
            return match.group(0)
        return f"{target}.{match.group(1)}"

    def inline(match: re.Match) -> str:  # inside a string: all its names must move to one module
        targets = {MODULE_OF.get(name) for name in match.group(1).split(", ")}
        if len(targets) != 1 or None in targets:
            unknown.add(match.group(0))
            return match.group(0)
        return f"from {targets.pop()} import {match.group(1)}"

    return DOTTED.sub(dotted, INLINE.sub(inline, ONE_LINE.sub(one_line, text)))


def files(root: Path):
    for top in ROOTS:
        base = root / top
        if base.is_dir():
            yield from (p for p in sorted(base.rglob("*")) if p.suffix in (".py", ".md") and ".venv" not in p.parts)
    yield from (root / name for name in TOP_FILES if (root / name).is_file())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="change nothing; exit 1 if a file needs rewriting")
    parser.add_argument("--root", type=Path, default=Path(__file__).resolve().parent, help="repository root")
    args = parser.parse_args(argv)
    changed, unknown = [], set()
    for path in files(args.root):
        text = path.read_text(encoding="utf-8")
        if OLD not in text:
            continue
        new = text
        if path.suffix == ".py":
            new = rewrite_python(new, module_name(path.relative_to(args.root)), unknown)
        new = rewrite_text(new, unknown)
        if new != text:
            changed.append(path.relative_to(args.root))
            if not args.check:
                path.write_text(new, encoding="utf-8")
    for path in changed:
        print(("needs rewriting: " if args.check else "rewritten: ") + str(path))
    if unknown:
        print(f"names neither {SCHEMA} nor {SETTINGS} has (left as they were): {sorted(unknown)}", file=sys.stderr)
    return 1 if (args.check and changed) or unknown else 0


if __name__ == "__main__":
    sys.exit(main())

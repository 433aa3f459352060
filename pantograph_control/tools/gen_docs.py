"""Generate the parameter tables of ``docs/ros_interface.md`` from the one schema.

Between ``<!-- BEGIN GENERATED PARAMETERS: <node> -->`` and ``<!-- END ... -->``; defaults: ``--config``'s.

    python -m pantograph_control.tools.gen_docs           # rewrite the tables
    python -m pantograph_control.tools.gen_docs --check   # exit 1 if they are stale
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from pantograph_control.core.schema import ALL_NODES, parameter_specs
from pantograph_control.core.settings import Settings
from pantograph_control.tools.config_args import add_config_argument, settings_from_args

#: The documentation file of the source tree.
DOCS = Path(__file__).resolve().parents[2] / "docs" / "ros_interface.md"
_BLOCK = re.compile(
    r"(<!-- BEGIN GENERATED PARAMETERS: (?P<node>\w+) -->\n).*?(<!-- END GENERATED PARAMETERS: (?P=node) -->)",
    re.DOTALL,
)


def write_generated(path: Path, text: str, check: bool, module: str) -> int:
    """Write ``text`` to ``path`` if it differs; with ``check`` only say whether it is stale (exit code 1)."""
    current = path.read_text(encoding="utf-8") if path.is_file() else None
    if current == text:
        return 0
    if check:
        print(f"{path} is stale: run python -m {module}", file=sys.stderr)
        return 1
    path.write_text(text, encoding="utf-8")
    print(f"wrote {path}")
    return 0


def markdown_table(node_kind: str, settings: Settings) -> str:
    """One node's parameters as a Markdown table (type, default, settable, range, description)."""
    lines = [
        "| parameter | type | default | settable | range | description |",
        "|---|---|---|---|---|---|",
    ]
    for spec in (spec for spec in parameter_specs(settings) if node_kind in spec.nodes):
        default = spec.default if isinstance(spec.default, list) else repr(spec.default)
        constraints, description = (text.replace("|", "\\|") for text in (spec.constraints_text(), spec.description))
        lines.append(f"| `{spec.name}` | {spec.info.kind.replace('_', ' ')} | `{default}` | "
                     f"{'no' if spec.read_only else 'yes'} | {constraints} | {description} |")
    return "\n".join(lines) + "\n"


def render(text: str, settings: Settings) -> str:
    """``text`` with every generated block replaced by the current table (ValueError if a node has none)."""
    found = {match.group("node") for match in _BLOCK.finditer(text)}
    missing = [node for node in ALL_NODES if node not in found]
    if missing:
        raise ValueError(f"no generated-parameters block for {missing}; expected the markers "
                         "'<!-- BEGIN GENERATED PARAMETERS: <node> -->' ... '<!-- END ... -->'")
    return _BLOCK.sub(lambda m: m.group(1) + markdown_table(m.group("node"), settings) + m.group(3), text)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--docs", type=Path, default=DOCS,
                        help="the Markdown file holding the tables (default: docs/ros_interface.md)")
    add_config_argument(parser, "parameter file of the defaults")
    parser.add_argument("--check", action="store_true", help="exit 1 if the file is not current")
    args = parser.parse_args(argv)
    new = render(args.docs.read_text(encoding="utf-8"), settings_from_args(args, parser=parser))
    return write_generated(args.docs, new, args.check, __spec__.name)


if __name__ == "__main__":
    sys.exit(main())

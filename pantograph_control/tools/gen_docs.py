"""Generate the parameter tables of ``docs/ros_interface.md`` from the one schema.

Each node's table sits between the marker comments
``<!-- BEGIN GENERATED PARAMETERS: <node> -->`` and ``<!-- END GENERATED PARAMETERS: <node> -->``;
the text around them is left alone. Defaults are the values of ``config/pantograph.yaml``.

    python -m pantograph_control.tools.gen_docs           # rewrite the tables
    python -m pantograph_control.tools.gen_docs --check   # exit 1 if they are stale
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from pantograph_control.core.schema import ALL_NODES
from pantograph_control.core.parameter_specs import ParameterSpec, parameter_specs
from pantograph_control.core.settings import Settings, load_settings

__all__ = ["markdown_table", "render", "main"]

#: The documentation file of the source tree.
DOCS = Path(__file__).resolve().parents[2] / "docs" / "ros_interface.md"
_BLOCK = re.compile(
    r"(<!-- BEGIN GENERATED PARAMETERS: (?P<node>\w+) -->\n).*?(<!-- END GENERATED PARAMETERS: (?P=node) -->)",
    re.DOTALL,
)


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def _default_text(spec: ParameterSpec) -> str:
    value = spec.default
    return f"`{value}`" if isinstance(value, list) else f"`{value!r}`"


def markdown_table(node_kind: str, settings: Settings) -> str:
    """One node's parameters as a Markdown table (type, default, settable, range, description)."""
    lines = [
        "| parameter | type | default | settable | range | description |",
        "|---|---|---|---|---|---|",
    ]
    for spec in parameter_specs(settings):
        if node_kind not in spec.nodes:
            continue
        rule = spec.constraints_text()
        lines.append(
            f"| `{spec.name}` | {spec.info.kind.replace('_', ' ')} | {_default_text(spec)} | "
            f"{'no' if spec.read_only else 'yes'} | {_cell(rule)} | {_cell(spec.description)} |"
        )
    return "\n".join(lines) + "\n"


def render(text: str, settings: Settings) -> str:
    """``text`` with every generated block replaced by the current table.

    Raises
    ------
    ValueError
        If a node has no block (the markers were removed).
    """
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
    parser.add_argument("--config", type=Path, default=None, help="parameter file of the defaults")
    parser.add_argument("--check", action="store_true", help="exit 1 if the file is not current")
    args = parser.parse_args(argv)
    settings = load_settings(args.config)
    text = args.docs.read_text(encoding="utf-8")
    new = render(text, settings)
    if args.check:
        if new != text:
            print(f"{args.docs} is stale: run python -m pantograph_control.tools.gen_docs", file=sys.stderr)
            return 1
        return 0
    if new != text:
        args.docs.write_text(new, encoding="utf-8")
        print(f"updated {args.docs}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""``pantograph_param``: list, get, set and dump the nodes' parameters (the pip install's ``ros2 param``).

It calls the node's own parameter services, so a value set here is validated as by ``ros2 param set``:
a refused value prints the node's reason and changes nothing. Values are read as YAML; a whole number
given for a double (``80``, ``[80, 80, 80]``) is sent as a double. Several ``NAME VALUE`` pairs go in
one request (``Kp`` and ``Ki`` together against Choi's condition).

Examples::

    pantograph_param list controller_node
    pantograph_param get controller_node controller.type controller.ffopid.Kp
    pantograph_param set controller_node controller.ffopid.Kp "[80, 80, 80]" controller.ffopid.Ki "[2000, 2000, 2000]"
    pantograph_param dump controller_node > tuned.yaml   # a --params-file

Exit codes: 0 done; 1 the node did not answer within ``--wait`` seconds; 2 a value refused
or a name unknown (the reason is printed), or a usage error.
"""

from __future__ import annotations

import argparse
import os
import sys

#: Exit codes (see the module).
NO_ANSWER, REFUSED = 1, 2


def node_path(node: str, namespace: str) -> str:
    """The node's full name: ``node`` if absolute, else ``namespace/node``."""
    if not node or node.endswith("/"):
        raise ValueError(f"a node name is expected (e.g. controller_node), got {node!r}")
    return node if node.startswith("/") else f"{namespace.rstrip('/')}/{node}"


def parse_value(text: str, current):
    """``text`` read as YAML (as ``ros2 param set`` reads it), in the type of the parameter's ``current`` value."""
    import yaml

    from pantograph_sim.foxglove_view import ParameterMap

    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        value = text
    return ParameterMap.to_ros(text if value is None else value, current)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pantograph_param", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="\n\n".join(__doc__.split("\n\n")[1:]))
    p.add_argument("--namespace", default="/pantograph", help="namespace of a relative node name (default %(default)s)")
    p.add_argument("--wait", type=float, default=5.0, help="how long to wait for the node's services [s]")
    verbs = p.add_subparsers(dest="verb", required=True)
    verbs.add_parser("list", help="every parameter of NODE, with its type and read-only flag").add_argument("node")
    get = verbs.add_parser("get", help="the current values of NAME ...")
    get.add_argument("node")
    get.add_argument("names", nargs="+", metavar="NAME")
    put = verbs.add_parser("set", help="set NAME VALUE [NAME VALUE ...] in one request")
    put.add_argument("node")
    put.add_argument("pairs", nargs="+", metavar="NAME VALUE")
    verbs.add_parser("dump", help="every value of NODE as a parameter file (YAML)").add_argument("node")
    return p


class _Client:
    """One parameter client on its own node and executor; each call waits for its answer or ``wait_s``."""

    def __init__(self, target: str, wait_s: float, context):
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.parameter_client import AsyncParameterClient

        self.target, self.wait_s = target, wait_s
        self.node = Node("pantograph_param", context=context, start_parameter_services=False)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.client = AsyncParameterClient(self.node, target)

    def call(self, future):
        self.executor.spin_until_future_complete(future, timeout_sec=self.wait_s)
        if not future.done():
            raise TimeoutError(f"{self.target} did not answer within {self.wait_s:g} s")
        return future.result()

    def values(self, names: list[str]) -> dict:
        from pantograph_control.nodes.parameters import answered_values

        return answered_values(names, self.call(self.client.get_parameters(names)))

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()


def _run(args, client: _Client, out) -> int:
    import yaml
    from rclpy.parameter import Parameter

    from pantograph_sim.foxglove_view import ParameterMap

    plain = ParameterMap.to_foxglove  # a parameter value as plain YAML data (arrays as lists)

    if args.verb in ("list", "dump"):
        names = sorted(client.call(client.client.list_parameters()).result.names)
        if args.verb == "dump":
            from pantograph_control.nodes.parameters import nest

            nested = nest({name: plain(value) for name, value in client.values(names).items()})
            print(yaml.safe_dump({client.target: {"ros__parameters": nested}}, sort_keys=False), end="", file=out)
            return 0
        for d in client.call(client.client.describe_parameters(names)).descriptors:
            kind = Parameter.Type(d.type).name.lower()
            print(f"{d.name}  ({kind}{', read-only' if d.read_only else ''})"
                  + (f"  {d.description}" if d.description else ""), file=out)
        return 0
    if args.verb == "get":
        found = client.values(args.names)
        for name in args.names:
            print(f"{name}: {plain(found[name])}" if name in found else f"{name}: not set (unknown parameter)",
                  file=out)
        return 0 if len(found) == len(args.names) else REFUSED
    if len(args.pairs) % 2:
        raise ValueError(f"set takes NAME VALUE pairs, got an odd count ({len(args.pairs)}): {args.pairs}")
    names, texts = args.pairs[0::2], args.pairs[1::2]
    current = client.values(names)
    unknown = [n for n in names if n not in current]
    if unknown:
        print(f"{client.target}: unknown parameter(s) {unknown}: `pantograph_param list "
              f"{client.target}` lists them", file=sys.stderr)
        return REFUSED
    request = [Parameter(n, value=parse_value(t, current[n])) for n, t in zip(names, texts)]
    results = client.call(client.client.set_parameters(request)).results
    code = 0
    for parameter, result in zip(request, results):
        if result.successful:
            print(f"{parameter.name} = {plain(parameter.value)}: set", file=out)
        else:
            print(f"{parameter.name} = {plain(parameter.value)}: refused: {result.reason}", file=sys.stderr)
            code = REFUSED
    return code


def main(argv=None, context=None) -> int:
    """Entry point of ``pantograph_param``; ``context``: an initialised rclpy context to use (tests)."""
    import rclpy
    from rclpy.context import Context

    args = _parser().parse_args(argv)
    try:
        target = node_path(args.node, args.namespace)
    except ValueError as exc:
        print(f"pantograph_param: {exc}", file=sys.stderr)
        return REFUSED
    own = context is None
    if own:
        context = Context()
        rclpy.init(context=context)
    client = _Client(target, args.wait, context)
    try:
        if not client.client.wait_for_services(timeout_sec=args.wait):
            print(f"pantograph_param: no node {target} answers within {args.wait:g} s (is it running, in this "
                  f"ROS_DOMAIN_ID? `--namespace` for another instance)", file=sys.stderr)
            return NO_ANSWER
        return _run(args, client, sys.stdout)
    except BrokenPipeError:  # `pantograph_param list NODE | head`: the reader has what it wanted
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (TimeoutError, TypeError, ValueError) as exc:  # no answer; a value rclpy cannot carry, an odd list
        print(f"pantograph_param: {exc}", file=sys.stderr)
        return NO_ANSWER if isinstance(exc, TimeoutError) else REFUSED
    finally:
        client.close()
        if own:
            rclpy.try_shutdown(context=context)


if __name__ == "__main__":
    sys.exit(main())

"""
``nnftsmc param list|get|set|describe|dump|load``: a node's parameters, like ``ros2 param``.

Usage::

    nnftsmc param list [NODE] [--param-type]      # every node's (or NODE's) parameters
    nnftsmc param get /controller nnftsmc.kd      # Double value is: 160.0
    nnftsmc param set /controller nnftsmc.kd 120  # Set parameter successful
    nnftsmc param describe /arm_sim torque_limit  # type, description, read-only
    nnftsmc param dump /controller > ctl.yaml     # ros2's params-file format
    nnftsmc param load /controller ctl.yaml       # set what the file changes, all at once

A NODE is ``/name`` (``name`` alone is taken as ``/name``).  A value on the command line is
read as YAML, as ``ros2 param set`` reads it (``120`` an integer, ``120.0`` a double,
``true`` a bool, ``[1.0, 2.0]`` a double array, anything else a string).  Type checks, before
anything is sent: the value must fit the parameter's type (an integer is taken for a double,
as ``120`` for ``nnftsmc.kd``; ``abc`` for a double is refused with both types named) unless
the node declares it dynamically typed; read-only parameters are refused by the node.
``load`` reads ``ros2 param dump``'s format (``/node: {ros__parameters: {...}}``, also
``/**`` for every node, nested names joined with ``.``; rclpy's own reader), leaves out the
values equal to the node's, and sets the rest in one ``set_parameters_atomically`` call: all
or nothing, so a dump loads back into the node it came from.  Exit code 0 done, 1 refused
or not found, 2 bad command line, 130 Ctrl-C.
"""

import argparse
import array
import os
import sys
import time
from typing import Dict, List, Optional

from nnftsmc_ros.param_values import cut
from nnftsmc_ros.tools.topics import RosSession, run_session_verb, split_ros_args, ToolError
import yaml

#: ParameterType number -> (name in messages, ``get``'s word), as ros2param prints them.
TYPES = {0: ('not set', None), 1: ('bool', 'Boolean'), 2: ('integer', 'Integer'),
         3: ('double', 'Double'), 4: ('string', 'String'), 5: ('byte_array', 'Byte'),
         6: ('bool_array', 'Boolean'), 7: ('integer_array', 'Integer'),
         8: ('double_array', 'Double'), 9: ('string_array', 'String')}


def build_parser() -> argparse.ArgumentParser:
    """Return the command-line parser of ``param``."""
    from nnftsmc_ros.tools.cli import HelpFormatter, sub_verb_parser
    parser, verbs = sub_verb_parser(
        'param', "A node's parameters, like ros2 param (list, get, set, describe, dump, load).",
        ['list', 'get', 'set', 'describe', 'dump', 'load'])

    def verb(name, text, *positionals):
        sub = verbs.add_parser(name, help=text, description=text,
                               formatter_class=HelpFormatter)
        for positional, help_text in positionals:
            sub.add_argument(positional, help=help_text)
        sub.add_argument('--timeout', type=float, default=10.0, metavar='S',
                         help="seconds to wait for the node's parameter services")
        return sub

    listing = verb('list', 'list the parameters of every node, or of NODE')
    listing.add_argument('node', nargs='?', default=None, help='e.g. /controller')
    listing.add_argument('--param-type', action='store_true', help='show each type')
    listing.add_argument('--filter', default='', metavar='PREFIX',
                         help='only the parameters whose name starts with PREFIX')
    listing.add_argument('--spin-time', type=float, default=1.0, metavar='S',
                         help='without NODE: seconds to look at the graph first')
    get = verb('get', 'print the value of a parameter', ('node', 'e.g. /controller'),
               ('name', 'parameter name'))
    get.add_argument('--hide-type', action='store_true', help='print the value only')
    set_ = verb('set', 'set a parameter (the value is read as YAML)',
                ('node', 'e.g. /controller'), ('name', 'parameter name'),
                ('value', 'e.g. 120, 0.5, true, abc, "[1.0, 2.0]"'))
    set_.add_argument('--no-type-check', action='store_true',
                      help='send the value as parsed, without checking it against the '
                      "parameter's type first")
    verb('describe', "a parameter's type, description and constraints",
         ('node', 'e.g. /controller'), ('name', 'parameter name'))
    dump = verb('dump', "print the node's parameters as a params file (YAML)",
                ('node', 'e.g. /controller'))
    dump.add_argument('--output', '-o', default=None, metavar='FILE',
                      help='write the YAML to FILE instead of standard output')
    verb('load', 'set the parameters of a params file (all at once)',
         ('node', 'e.g. /controller'), ('file', 'params file (ros2 param dump format)'))
    return parser


# ------------------------------------------------------------------ values (no rclpy needed)

def parse_value(text: str):
    """
    Return the Python value of a command-line value, as ``ros2 param set`` reads it (YAML).

    A scalar stays what YAML makes of it (int, float, bool, str); a list of one scalar type
    is an array (integers in a list with floats become floats); anything else, or text YAML
    cannot read, is the text itself.
    """
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        return text
    if value is None or isinstance(value, dict):
        return text
    if isinstance(value, list):
        kinds = {type(v) for v in value}
        if kinds == {int, float}:
            return [float(v) for v in value]
        if len(kinds) > 1 or any(isinstance(v, (list, dict)) or v is None for v in value):
            return text
    return value


def python_type(value) -> int:
    """Return the ParameterType number of a Python value (0 for None)."""
    if value is None:
        return 0
    if isinstance(value, (list, tuple, array.array)):
        items = list(value)
        if isinstance(value, (bytes, bytearray)):
            return 5
        first = items[0] if items else 0.0
        return {bool: 6, int: 7, float: 8, str: 9}.get(type(first), 8)
    return {bool: 1, int: 2, float: 3, str: 4, bytes: 5}.get(type(value), 4)


def fit_type(name: str, value, declared: int, dynamic: bool):
    """
    Return ``value`` as the declared type ``declared`` (a ParameterType number); else raise.

    An integer (or a list of integers, an empty list) is taken for a double (array), and so
    is a text that is a number for Python (``1e9``, ``nan``: YAML 1.1 reads them as text).  A
    dynamically typed parameter whose value now is a double or a list of doubles (a gain, one
    number or one per joint; arm_sim's ``torque_limit``) takes a number or a list of numbers,
    as doubles; any other dynamically typed one takes any value.  ToolError names both types.
    """
    if declared == 0:
        return value
    if dynamic and declared in (3, 8):
        return fit_type(name, value, 8 if isinstance(value, list) else 3, False)
    if dynamic:
        return value
    given = python_type(value)
    if declared == 3 and given == 2:
        return float(value)
    if declared == 3 and given == 4:  # YAML 1.1 reads 1e9 or .NaN-less 'nan' as text
        try:
            return float(value)
        except ValueError:
            pass
    if declared == 8 and isinstance(value, list) and given in (7, 8):
        return [float(v) for v in value]
    if isinstance(value, list) and not value and declared in (6, 7, 8, 9):
        return value
    if given != declared:
        raise ToolError(f'{name} is {_a(TYPES[declared][0])}; {cut(repr(value), 80)} is '
                        f'{_a(TYPES[given][0])} (--no-type-check sends it anyway)')
    return value


def _a(word: str) -> str:
    return ('an ' if word[:1] in 'aeiou' else 'a ') + word


def format_get(value, type_number: int, hide_type: bool = False) -> str:
    """Return ``ros2 param get``'s line for a value (``Double value is: 160.0``)."""
    if isinstance(value, array.array):
        value = list(value)
    text = _flow(value)
    if hide_type:
        return text
    word = TYPES.get(type_number, ('', 'Unknown'))[1] or 'Unknown'
    return f'{word} values are: {text}' if isinstance(value, list) else \
        f'{word} value is: {text}'


def _flow(value) -> str:
    if isinstance(value, list):
        return '[' + ', '.join(_flow(v) for v in value) + ']'
    if isinstance(value, bool):
        return 'true' if value else 'false'
    return str(value)


def plain(value):
    """Return a parameter value as plain YAML data (arrays as lists)."""
    if isinstance(value, (array.array, tuple)):
        return list(value)
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    return value


def dump_document(node: str, values: Dict[str, object]) -> str:
    """Return ``ros2 param dump``'s YAML: ``node: {ros__parameters: ...}``, names nested by '.'."""
    tree: Dict[str, object] = {}
    for name in sorted(values):
        level = tree
        parts = name.split('.')
        for part in parts[:-1]:
            nested = level.setdefault(part, {})
            if not isinstance(nested, dict):  # 'a' and 'a.b' both set: keep the dotted one
                nested = level[part] = {}
            level = nested
        level[parts[-1]] = plain(values[name])
    return yaml.safe_dump({node: {'ros__parameters': tree}}, default_flow_style=False,
                          sort_keys=True, width=99)


def node_name(text: str) -> str:
    """Return the fully qualified node name of a command-line NODE (``/`` prefixed)."""
    text = text.strip()
    if not text or text == '/':
        raise ToolError(f'{text!r} is not a node name (e.g. /controller)')
    return text if text.startswith('/') else '/' + text


# ------------------------------------------------------------------ the services

class ParamClient:
    """Calls of one node's parameter services through a RosSession (bounded waits)."""

    def __init__(self, session: RosSession, node: str, timeout: float):
        """Remember the session, the node (``/ns/name``) and the wait (s) per call."""
        self.session, self.node, self.timeout = session, node, timeout
        self._clients = {}

    def _client(self, service: str, srv_type):
        if service not in self._clients:
            self._clients[service] = self.session.node.create_client(
                srv_type, f'{self.node}/{service}')
        return self._clients[service]

    def call(self, service: str, srv_type, request):
        """Call ``<node>/<service>``; return the response or raise ToolError (bounded)."""
        client = self._client(service, srv_type)
        end = time.monotonic() + max(0.0, self.timeout)
        while not client.service_is_ready():
            if time.monotonic() >= end:
                raise ToolError(f'node {self.node!r} not found: no {service} service within '
                                f'{self.timeout:g} s (ROS_DOMAIN_ID? nnftsmc param list)')
            self.session.spin_once(0.1)
        future = client.call_async(request)
        while not future.done():
            if time.monotonic() >= end + self.timeout:
                raise ToolError(f'{self.node}/{service} did not answer within '
                                f'{self.timeout:g} s')
            self.session.spin_once(0.1)
        return future.result()

    def names(self, prefix: str = '') -> List[str]:
        """Return the names of the node's parameters that start with ``prefix``, sorted."""
        from rcl_interfaces.srv import ListParameters
        response = self.call('list_parameters', ListParameters, ListParameters.Request())
        return sorted(n for n in response.result.names if n.startswith(prefix))

    def describe(self, names: List[str]):
        """Return the ParameterDescriptors of ``names`` (ToolError: one is not declared)."""
        from rcl_interfaces.srv import DescribeParameters
        response = self.call('describe_parameters', DescribeParameters,
                             DescribeParameters.Request(names=list(names)))
        if len(response.descriptors) != len(names):
            self._not_declared(names)
        return list(response.descriptors)

    def get(self, names: List[str]) -> List[object]:
        """Return the values of ``names`` (Python values; ToolError: one is not declared)."""
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python
        response = self.call('get_parameters', GetParameters,
                             GetParameters.Request(names=list(names)))
        if len(response.values) != len(names):
            self._not_declared(names)
        return [(parameter_value_to_python(v), v.type) for v in response.values]

    def set_atomically(self, values: Dict[str, object]):
        """Set ``values`` {name: Python value} at once; return (ok, reason)."""
        from rcl_interfaces.srv import SetParametersAtomically
        from rclpy.parameter import Parameter
        params = [Parameter(name, value=value).to_parameter_msg()
                  for name, value in values.items()]
        response = self.call('set_parameters_atomically', SetParametersAtomically,
                             SetParametersAtomically.Request(parameters=params))
        return response.result.successful, response.result.reason

    def _not_declared(self, names):
        known = set(self.names())
        missing = [n for n in names if n not in known] or list(names)
        raise ToolError(f'parameter {missing[0]!r} is not declared on {self.node} '
                        f'(nnftsmc param list {self.node})')


def nodes_with_parameters(session: RosSession, spin_time: float) -> List[str]:
    """Return the nodes (``/ns/name``) offering parameter services, after ``spin_time`` s."""
    session.spin_for(max(0.0, spin_time))
    services = {name for name, _ in session.node.get_service_names_and_types()}
    found = []
    for name, namespace in session.node.get_node_names_and_namespaces():
        full = (namespace.rstrip('/') + '/' + name) if namespace else '/' + name
        if f'{full}/list_parameters' in services:
            found.append(full)
    return sorted(set(found))


# ------------------------------------------------------------------ verbs

def param_list(args, session) -> int:
    """Print the parameter names (``--param-type``: with their types); return 0."""
    nodes = ([node_name(args.node)] if args.node
             else nodes_with_parameters(session, args.spin_time))
    for node in nodes:
        client = ParamClient(session, node, args.timeout)
        names = client.names(args.filter)
        print(f'{node}:')
        types = ([TYPES.get(t, ('?',))[0] for _, t in client.get(names)]
                 if args.param_type and names else None)
        for i, name in enumerate(names):
            print(f'  {name}' + (f' (type: {types[i]})' if types else ''))
    return 0


def param_get(args, session) -> int:
    """Print one parameter's value; return 0."""
    client = ParamClient(session, node_name(args.node), args.timeout)
    (value, type_number), = client.get([args.name])
    if type_number == 0:
        raise ToolError(f'parameter {args.name!r} is not set on {client.node}')
    print(format_get(value, type_number, args.hide_type))
    return 0


def param_set(args, session) -> int:
    """Check the value against the parameter's type, set it; return 0, or 1 if refused."""
    client = ParamClient(session, node_name(args.node), args.timeout)
    value = parse_value(args.value)
    if not args.no_type_check:
        descriptor, = client.describe([args.name])
        (current, current_type), = client.get([args.name])
        declared = descriptor.type or current_type
        value = fit_type(args.name, value, declared, descriptor.dynamic_typing)
    ok, reason = client.set_atomically({args.name: value})
    if not ok:
        sys.stderr.write(f'Setting parameter failed: {cut(reason)}\n')
        return 1
    print('Set parameter successful')
    return 0


def param_describe(args, session) -> int:
    """Print a parameter's descriptor; return 0."""
    client = ParamClient(session, node_name(args.node), args.timeout)
    descriptor, = client.describe([args.name])
    print(f'Parameter name: {descriptor.name or args.name}')
    print(f'  Type: {TYPES.get(descriptor.type, ("?",))[0]}'
          + (' (dynamic typing)' if descriptor.dynamic_typing else ''))
    if descriptor.description:
        print(f'  Description: {descriptor.description}')
    print('  Constraints:')
    if descriptor.read_only:
        print('    Read only: true')
    for ranges, word in ((descriptor.floating_point_range, 'Min'),
                         (descriptor.integer_range, 'Min')):
        for r in ranges:
            print(f'    {word} value: {r.from_value}\n    Max value: {r.to_value}'
                  + (f'\n    Step: {r.step}' if r.step else ''))
    if descriptor.additional_constraints:
        print(f'    {descriptor.additional_constraints}')
    return 0


def param_dump(args, session) -> int:
    """Print (or write) the node's parameters as a params file; return 0."""
    client = ParamClient(session, node_name(args.node), args.timeout)
    names = client.names()
    values = {name: value for name, (value, type_number) in zip(names, client.get(names))
              if type_number != 0}
    text = dump_document(client.node, values)
    if args.output:  # its folder made if needed, as every tool's --output
        os.makedirs(os.path.dirname(args.output) or '.', exist_ok=True)
        with open(args.output, 'w', encoding='utf-8') as handle:
            handle.write(text)
        print(f'wrote {len(values)} parameters of {client.node} to {args.output}')
    else:
        sys.stdout.write(text)
    return 0


#: Bytes a params file may have (a dump of a node is a few KB).
MAX_PARAMS_FILE = 10_000_000


def read_params_file(path: str, node: str) -> Dict[str, object]:
    """
    Return {name: Python value} for ``node`` from a params file, as rcl would give them.

    The file's ``/**`` entry, then the node's own (``/name`` or ``name``), which wins; nested
    names joined with ``.`` and the types as rclpy's ``parameter_dict_from_yaml_file``
    reads them.  ToolError for a file that is missing, not a regular file, too large, not
    YAML or without an entry for the node.
    """
    import tempfile
    from nnftsmc_ros.param_values import check_regular_file
    from rclpy.parameter import parameter_dict_from_yaml_file, parameter_value_to_python
    try:
        check_regular_file('params file', path)
        with open(path, 'rb') as handle:
            raw = handle.read(MAX_PARAMS_FILE + 1)
    except FileNotFoundError:
        raise ToolError(f'params file {path!r} does not exist') from None
    except (OSError, ValueError) as exc:
        raise ToolError(f'params file {path!r}: {cut(exc)}') from None
    if len(raw) > MAX_PARAMS_FILE:
        raise ToolError(f'params file {path!r} is larger than {MAX_PARAMS_FILE} bytes')
    try:
        data = yaml.safe_load(raw)
    except (yaml.YAMLError, ValueError, RecursionError) as exc:
        raise ToolError(f'params file {path!r} is not YAML: {cut(exc)}') from None
    keys = [k for k in ('/**', node.lstrip('/'), node) if isinstance(data, dict) and k in data]
    if not keys:
        listed = ', '.join(str(k) for k in data) if isinstance(data, dict) else 'none'
        raise ToolError(f'params file {path!r} has no entry for {node} (nor /**); entries: '
                        f'{cut(listed, 120)}')
    with tempfile.NamedTemporaryFile('w', suffix='.yaml') as selected:
        yaml.safe_dump({str(k): data[k] for k in keys}, selected)
        selected.flush()
        try:
            found = {}
            for key in keys:  # in order: the node's own entry wins over /**
                found.update(parameter_dict_from_yaml_file(selected.name,
                                                           target_nodes=[str(key)]))
        except (RuntimeError, ValueError, TypeError, AttributeError) as exc:
            raise ToolError(f'params file {path!r}: {cut(exc)}') from None
    return {name: parameter_value_to_python(msg.value) for name, msg in found.items()}


def _same(a, b) -> bool:
    return plain(a) == plain(b)


def param_load(args, session) -> int:
    """Set what the file changes in one atomic call; return 0, or 1 if refused."""
    client = ParamClient(session, node_name(args.node), args.timeout)
    wanted = read_params_file(args.file, client.node)
    declared = set(client.names())
    unknown = sorted(set(wanted) - declared)
    if unknown:
        raise ToolError(f'{len(unknown)} parameter(s) of {args.file} are not declared on '
                        f'{client.node}: {cut(", ".join(unknown), 120)}')
    names = sorted(wanted)
    current = dict(zip(names, client.get(names)))
    changes = {n: wanted[n] for n in names if not _same(wanted[n], current[n][0])}
    if not changes:
        print(f'{client.node}: all {len(names)} parameters of {args.file} already have '
              'these values')
        return 0
    descriptors = dict(zip(changes, client.describe(list(changes))))
    changes = {n: fit_type(n, v, descriptors[n].type or current[n][1],
                           descriptors[n].dynamic_typing) for n, v in changes.items()}
    ok, reason = client.set_atomically(changes)
    if not ok:
        sys.stderr.write(f'Setting parameters failed (none set): {cut(reason)}\n')
        return 1
    print(f'Set {len(changes)} parameter(s) of {client.node} successful: '
          f'{cut(", ".join(changes), 150)}')
    return 0


def main(args: Optional[List[str]] = None) -> int:
    """Run ``param``; return the exit code (0 done, 1 refused / not found, 2 usage, 130)."""
    tool_args, ros_args = split_ros_args(args)
    parsed = build_parser().parse_args(tool_args)
    run = {'list': param_list, 'get': param_get, 'set': param_set,
           'describe': param_describe, 'dump': param_dump, 'load': param_load}
    return run_session_verb('param', ros_args, run[parsed.verb], parsed,
                            (ToolError, ValueError, OSError))


if __name__ == '__main__':
    from nnftsmc_ros.tools.cli import run_tool
    sys.exit(run_tool(main))

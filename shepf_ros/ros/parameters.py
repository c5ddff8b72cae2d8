"""ROS parameters of a node from its settings (declared in ``shepf_ros/estimation/params.py``, on
the schema of ``shepf_ros/estimation/settings.py``).

Each :class:`~shepf_ros.estimation.settings.Setting` becomes one statically typed parameter
(``dynamic_typing`` off) whose ``ParameterDescriptor`` carries the description with its unit,
the range (``FloatingPointRange`` / ``IntegerRange``; an open bound is closed there and stated in
``additional_constraints``, as the choices and further rules are) and ``read_only`` unless the
node supports a change at run time. A list setting is a ``double array``, also when it is empty
(rclpy would type an empty default as a byte array).

Values given at start-up (``--ros-args -p``, ``--params-file``, ``parameter_overrides``) are
checked against the schema before rclpy sees them, so a bad one is one sentence naming the
setting (``ValueError``); an integer given for a real (``rate_hz:=5``, ``datum:=[29, 90, 3000]``)
is taken as that real, at start-up and at run time.
"""
from __future__ import annotations

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..estimation.settings import Setting

ROS_TYPES = {bool: Parameter.Type.BOOL, int: Parameter.Type.INTEGER, float: Parameter.Type.DOUBLE,
             str: Parameter.Type.STRING, list: Parameter.Type.DOUBLE_ARRAY}
# Parameters rclpy or launch give every node; not a node's own, never "unknown".
ROS_OWNED = ("use_sim_time", "start_type_description_service")
ROS_OWNED_PREFIXES = ("qos_overrides.",)


def descriptor(s: Setting) -> ParameterDescriptor:
    """The ``ParameterDescriptor`` of a setting."""
    d = ParameterDescriptor(name=s.name, type=ROS_TYPES[s.kind].value, description=s.describe(),
                            additional_constraints=s.constraints_text(), read_only=s.read_only,
                            dynamic_typing=False)
    if s.low is not None and s.high is not None:
        if s.kind is float:
            d.floating_point_range = [FloatingPointRange(from_value=float(s.low), to_value=float(s.high),
                                                         step=0.0)]
        elif s.kind is int:
            d.integer_range = [IntegerRange(from_value=int(s.low), to_value=int(s.high), step=1)]
    return d


def to_setting(s: Setting, value):
    """A ROS parameter value in the setting's Python type where that is lossless (arrays to
    lists, integers to reals); else unchanged (the schema's check names the problem)."""
    if hasattr(value, "tolist") and not isinstance(value, (str, bytes)):
        value = value.tolist()
    return s.coerce(value)


def ros_parameter(s: Setting, value) -> Parameter:
    """``value`` (valid for ``s``) as the rclpy Parameter of the setting's ROS type."""
    return Parameter(s.name, ROS_TYPES[s.kind], list(value) if s.kind is list else value)


def declare(node: Node, settings: dict[str, Setting]) -> dict:
    """Declare ``settings`` on ``node``; returns ``{name: value}`` (the start-up values, in the
    settings' Python types). ``ValueError`` names the first bad start-up value."""
    # The node's start-up values: rclpy keeps them in this dict (rclpy 7 / Jazzy) and reads each
    # one when its parameter is declared; put them in the declared type first.
    overrides = node._parameter_overrides
    values = {}
    for s in settings.values():
        if s.name in overrides:
            value = to_setting(s, overrides[s.name].value)
            s.check(value)
            if s.kind is list and not value:
                del overrides[s.name]  # an empty array: declared below as the empty default is
            else:
                overrides[s.name] = ros_parameter(s, value)
        if s.kind is list:
            # rclpy types a default [] as a byte array: declare the type, then set the default
            declared = node.declare_parameter(s.name, ROS_TYPES[list], descriptor(s))
            if declared.type_ == Parameter.Type.NOT_SET:
                assert not s.read_only, f"{s.name}: a list setting must be writable"
                node.set_parameters([ros_parameter(s, s.default)])
        else:
            node.declare_parameter(s.name, s.default, descriptor(s))
        values[s.name] = to_setting(s, node.get_parameter(s.name).value)
    for name in sorted(set(overrides) - set(settings)):
        if name not in ROS_OWNED and not name.startswith(ROS_OWNED_PREFIXES):
            node.get_logger().warning(f"parameter '{name}' is not a parameter of {node.get_name()}: ignored")
    return values


def typed(settings: dict[str, Setting], params: list[Parameter]) -> list[Parameter]:
    """A pre-set callback: run-time values in the settings' types (``ros2 param set /estimator
    datum "[29, 90, 3000]"`` gives an integer array, ``"[]"`` a bool array)."""
    out = []
    for p in params:
        s = settings.get(p.name)
        if s is not None and p.type_ != ROS_TYPES[s.kind] and p.type_ != Parameter.Type.NOT_SET:
            value = to_setting(s, p.value)
            if s.problem(value) is None:
                p = ros_parameter(s, value)
        out.append(p)
    return out

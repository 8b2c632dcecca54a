"""ROS parameter and command-line helpers shared by every node of the stack.

Parameters live in one YAML file per node (`/**: ros__parameters:`); a node declares every key
of it (`yaml_defaults` + `declare_params`, types checked against the defaults), rclpy.init gets
that file as its first, lowest-priority params file (`ros_args_with_defaults`), and a node's
own command-line options become `-p name:=value` overrides (`split_cli`, `overrides_from`,
`with_overrides`); tools without a parameter file split their argv with `split_ros_args` (and
read `use_sim_time:=false` with `wants_wall_time`); `run_ros_node` starts rclpy, runs a node and ends rclpy. Tools that stop
on SIGINT / SIGTERM themselves start and end rclpy with `init_ros_stoppable` / `close_ros`.
ROS is imported only in the functions that start or end it: the rest serves tests and tools
without rclpy.
"""
from __future__ import annotations

import argparse
import re
import signal
import sys
from pathlib import Path
from typing import Sequence

import yaml


def yaml_defaults(path: Path) -> dict:
    """The `/**` ros__parameters of a defaults file, flattened to ROS names ("grid.gap")."""
    with open(path) as f:
        doc = yaml.safe_load(f) or {}
    params = (doc.get("/**") or {}).get("ros__parameters") or {}
    flat: dict = {}

    def walk(prefix, d):
        for k, v in d.items():
            if isinstance(v, dict):
                walk(f"{prefix}{k}.", v)
            else:
                flat[prefix + k] = v

    walk("", params)
    return flat


def declare_params(node, defaults: dict, flexible: tuple = ()) -> dict:
    """Declare every parameter of `defaults` (flattened YAML) on `node` and return their values,
    coerced to the default's type: an int where a float is expected is fine (YAML `30`), a
    wrong type raises ValueError naming the parameter. Names starting with one of `flexible`
    may also be lists (e.g. NOD parameters given per slot)."""
    from rcl_interfaces.msg import ParameterDescriptor

    out = {}
    for name, default in defaults.items():
        if name == "use_sim_time":
            continue
        v = node.declare_parameter(name, default, ParameterDescriptor(dynamic_typing=True)).value
        out[name] = _coerce(name, v, default, any(name.startswith(f) for f in flexible))
    return out


def _coerce(name, v, default, flexible):
    def bad():
        return ValueError(f"parameter {name}: expected {type(default).__name__} like {default!r}, got {v!r}")

    if flexible and isinstance(v, (list, tuple)):
        return [float(x) for x in v]
    if isinstance(default, bool):
        if not isinstance(v, bool):
            raise bad()
        return v
    if isinstance(default, int):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or v != int(v):
            raise bad()
        return int(v)
    if isinstance(default, float):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise bad()
        return float(v)
    if isinstance(default, str):
        if not isinstance(v, str):
            raise bad()
        return v
    if isinstance(default, (list, tuple)):
        if not isinstance(v, (list, tuple)):
            raise bad()
        return list(v)
    return v


def ros_args_with_defaults(ros_args: list[str], defaults_file: Path) -> list[str]:
    """rclpy.init args with `defaults_file` as the first (lowest-priority) params file: later
    params files and -p overrides win."""
    args = list(ros_args)
    if "--ros-args" in args:
        i = args.index("--ros-args") + 1
        return args[:i] + ["--params-file", str(defaults_file)] + args[i:]
    return args + ["--ros-args", "--params-file", str(defaults_file)]


def split_cli(parser: argparse.ArgumentParser, argv: list[str] | None):
    """argparse before rclpy: known options for us, everything else (and --ros-args ...)
    for ROS. Returns (namespace, ros_args)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        ours, ros = argv[:i], argv[i:]
    else:
        ours, ros = argv, []
    ns, unknown = parser.parse_known_args(ours)
    return ns, unknown + ros


def split_ros_args(argv: Sequence[str] | None) -> tuple[list[str], list[str]]:
    """(own arguments, ROS arguments) of argv (None: sys.argv[1:]): ``--ros-args ... [--]``
    blocks go to ROS, as ``rclpy.utilities.remove_ros_args`` does, without rclpy."""
    own, ros, in_ros = [], [], False
    for arg in (sys.argv[1:] if argv is None else argv):
        if arg == "--ros-args":
            in_ros = True
            ros.append(arg)
        elif in_ros and arg == "--":
            in_ros = False
            ros.append(arg)
        else:
            (ros if in_ros else own).append(arg)
    return own, ros


def wants_wall_time(ros_args: Sequence[str]) -> bool:
    """True if the ROS arguments set ``use_sim_time:=false``."""
    return any(re.fullmatch(r"use_sim_time:=(false|False|FALSE|0)", a) for a in ros_args)


def overrides_from(ns: argparse.Namespace, names: dict[str, str]) -> list[str]:
    """-p name:=value for every option given (not None). names: dest -> parameter name."""
    out = []
    for dest, param in names.items():
        v = getattr(ns, dest, None)
        if v is None:
            continue
        if isinstance(v, bool):
            v = "true" if v else "false"
        elif isinstance(v, (list, tuple)):
            v = "[" + ",".join(str(x) for x in v) + "]"
        out += ["-p", f"{param}:={v}"]
    return out


def with_overrides(ros: list[str], params_file: str | None, overrides: list[str]) -> list[str]:
    """ROS args plus a --params-file (if given) and `-p` overrides, after --ros-args."""
    extra = (["--params-file", params_file] if params_file else []) + overrides
    if not extra:
        return ros
    return ros + (["--ros-args"] if "--ros-args" not in ros else []) + extra


def run_ros_node(prog: str, ros: list[str], defaults_file: Path, make) -> int:
    """rclpy.init with `defaults_file` as the lowest-priority params file, then node = make()
    and node.run(). Ctrl-C or an external shutdown: node.interrupted() (if it has one), exit 0;
    a ValueError (bad parameters, unknown track): the message on stderr, exit 2. node.close()
    and the end of rclpy always follow."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    rclpy.init(args=ros_args_with_defaults(ros, defaults_file))
    node = None
    try:
        node = make()
        node.run()
        return 0
    except (KeyboardInterrupt, ExternalShutdownException):
        if node is not None and hasattr(node, "interrupted"):
            node.interrupted()
        return 0
    except ValueError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.close()
        if rclpy.ok():
            rclpy.shutdown()


def init_ros_stoppable(prog: str, ros: list[str]) -> list:
    """rclpy.init for a tool that ends on SIGINT / SIGTERM by itself (rclpy's handlers off):
    returns a list that each such signal appends to, so `while not stop:` is the main loop."""
    import rclpy  # ROS only where a node starts
    from rclpy.signals import SignalHandlerOptions

    stop: list = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: stop.append(signum))
    rclpy.init(args=[prog, *ros], signal_handler_options=SignalHandlerOptions.NO)
    return stop


def close_ros(node, executor=None) -> None:
    """Shut the executor down (if any), destroy the node and end rclpy."""
    import rclpy

    if executor is not None:
        executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()

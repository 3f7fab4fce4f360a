"""A ROS 2 node that runs one robot's stratagem controller (paper Section III; DESIGN.md §3).

It wraps ``stratagem.executor.AgentExecutor``, the on-robot piece: load a
controller file (plain or fused), feed it macro-observations, send the
macro-actions it chooses as goals, and publish which stratagem a fused
controller is following. Run it with ROS 2 sourced::

    python3 examples/ros2_controller_node.py --ros-args \\
        -p controller_file:=/path/to/team.json -p agent:=blue1 \\
        -p vantage_poses:=/path/to/vantage_poses.yaml

What it assumes
---------------
* **One node per robot.** Every robot runs this node with the same team
  controller file and its own ``agent`` name. The controllers are decentralised:
  robots never exchange messages for the controller's sake.
* **Something on the robot executes macro-actions.** The node publishes each
  macro-action as a goal on ``macro_action`` (``std_msgs/String``, JSON, below);
  your behaviour layer runs it: ``Move(p)`` is a navigation goal to vantage
  point p, ``Sentry(loop)`` a patrol loop, ``Pincer(p)`` the pincer route, ``Tag``
  a short pursuit. A macro-action *ends* when that behaviour finishes (the
  navigation goal completes, the loop is done, the tag succeeds or times out),
  and also when the robot is tagged.
* **The robot's perception produces the macro-observation when the
  macro-action ends**, and publishes exactly one message for it on
  ``macro_observation``: a name from the controller file (``std_msgs/String``,
  e.g. ``a0b1c0d0e1f0`` in capture the flag) or its index (``std_msgs/Int32``,
  parameter ``observation_format: index``). Each message means "my macro-action
  ended and this is what I saw"; the node answers it with the next goal. The
  decision is event-driven and asynchronous: no clock, no waiting for teammates.
* A malformed or unknown observation is logged as an error and ignored; the
  controller stays where it was, and the previous goal stands.
* **Reset**: the service ``~/reset`` (``std_srvs/Trigger``) starts a new mission:
  the controller goes back to its start node and the first goal is sent again.
  The first goal is also sent when the node starts.
* **Fused controllers** publish the stratagem of the current node on
  ``stratagem`` (``std_msgs/String``, transient-local QoS so late subscribers get
  the latest) at start and whenever it changes.

Parameters: ``controller_file`` (path, required), ``agent`` (name or index,
required), ``seed`` (int, -1 for none; used by stochastic controllers only),
``observation_format`` (``name`` or ``index``), ``vantage_poses`` (optional path
to a JSON or YAML file mapping vantage point names to ``[x, y, yaw]`` in
``frame_id``; they are attached to ``Move`` goals), ``frame_id`` (``map``).

The goal message is a ``std_msgs/String`` holding JSON, for example
``{"agent": "blue1", "macro_action": "Move(bF1)", "kind": "Move", "args": ["bF1"],
"pose": [1.0, -1.0, 1.57], "frame_id": "map", "decision": 3}``.

Swapping in an action client (nav2's NavigateToPose for ``Move(p)``): replace
the ``send_goal`` callable that ``attach`` gives the bridge. Sketch::

    from math import cos, sin
    from rclpy.action import ActionClient
    from nav2_msgs.action import NavigateToPose

    client = ActionClient(node, NavigateToPose, "navigate_to_pose")

    def send_goal(goal: Goal) -> None:
        if goal.kind != "Move" or goal.pose is None:
            topic_sender(goal)          # Sentry / Pincer / Tag stay with your behaviour layer
            return
        msg = NavigateToPose.Goal()
        msg.pose.header.frame_id = goal.frame_id
        msg.pose.header.stamp = node.get_clock().now().to_msg()
        x, y, yaw = goal.pose
        msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
        msg.pose.pose.orientation.z, msg.pose.pose.orientation.w = sin(yaw / 2), cos(yaw / 2)
        client.send_goal_async(msg)     # the result callback marks the macro-action's end;
                                        # perception then publishes the macro-observation

Everything but the last section (``ControllerNode``, ``main``) is plain Python
that needs only ``stratagem.executor`` (the standard library and numpy), so it
is unit-tested with a fake node (``tests/test_ros_node.py``) and this file
imports without ROS installed.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from stratagem.errors import ValidationError
from stratagem.executor import AgentExecutor

try:  # ROS 2 is optional: without it only the plain-Python part below is usable
    import rclpy
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from std_msgs.msg import Int32, String
    from std_srvs.srv import Trigger
except ImportError:  # pragma: no cover - depends on the machine
    rclpy = None
    Node = object

Pose = tuple[float, float, float]  # x, y, yaw (radians) in the goal's frame

_MACRO = re.compile(r"^\s*([A-Za-z_][\w-]*)\s*(?:\((.*)\))?\s*$")


@dataclass(frozen=True)
class Goal:
    """One macro-action to execute, as sent to the robot's behaviour layer."""

    agent: str  # the robot's agent name in the controller file
    macro_action: str  # the full name, e.g. "Move(bF1)"
    kind: str  # "Move", "Sentry", "Pincer", "Tag", ...
    args: tuple[str, ...]  # the arguments in the name, e.g. ("bF1",)
    pose: Pose | None  # for a Move to a known vantage point: where to go
    frame_id: str  # frame of ``pose``
    decision: int  # macro-observations handled since the reset (0: the first goal)

    def to_json(self) -> str:
        """The payload of the goal message."""
        return json.dumps({"agent": self.agent, "macro_action": self.macro_action,
                           "kind": self.kind, "args": list(self.args),
                           "pose": None if self.pose is None else list(self.pose),
                           "frame_id": self.frame_id, "decision": self.decision})


def parse_macro_action(name: str) -> tuple[str, tuple[str, ...]]:
    """``"Move(bF1)"`` -> ``("Move", ("bF1",))``; ``"Tag"`` -> ``("Tag", ())``."""
    m = _MACRO.match(name)
    if m is None:
        return name, ()
    kind, inner = m.group(1), m.group(2)
    args = tuple(a.strip() for a in inner.split(",")) if inner and inner.strip() else ()
    return kind, args


def load_poses(path: str | Path) -> dict[str, Pose]:
    """Vantage point name -> ``(x, y, yaw)`` from a JSON or YAML file (``{"bF1": [1, -1, 0]}``)."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as err:
        raise ValidationError(f"{p}: cannot read the vantage poses ({err.strerror})") from None
    try:
        if p.suffix.lower() in (".yaml", ".yml"):
            import yaml  # PyYAML ships with ROS 2

            doc = yaml.safe_load(text)
        else:
            doc = json.loads(text)
    except Exception as err:  # noqa: BLE001 - json.JSONDecodeError, yaml.YAMLError
        kind = "YAML" if p.suffix.lower() in (".yaml", ".yml") else "JSON"
        raise ValidationError(f"{p}: not valid {kind}: {err}") from None
    if not isinstance(doc, dict):
        raise ValidationError(f"{p}: expected a mapping from vantage point names to [x, y, yaw]")
    poses = {}
    for name, value in doc.items():
        ok = isinstance(value, (list, tuple)) and len(value) in (2, 3) and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
        if not ok:
            raise ValidationError(f"{p}: pose of {name!r} is {value!r}; expected [x, y] or "
                                  "[x, y, yaw]")
        x, y, *rest = (float(v) for v in value)
        poses[str(name)] = (x, y, rest[0] if rest else 0.0)
    return poses


class _Silent:
    def info(self, msg: str) -> None:
        pass

    def warning(self, msg: str) -> None:
        pass

    def error(self, msg: str) -> None:
        pass


class ControllerBridge:
    """The node's logic without ROS: observations in, goals and stratagems out.

    ``send_goal(goal)`` is called with every macro-action the controller chooses;
    ``publish_stratagem(name)`` (optional) whenever a fused controller's current
    stratagem changes. ``logger`` needs ``info``, ``warning`` and ``error``.
    """

    def __init__(self, executor: AgentExecutor, send_goal: Callable[[Goal], None],
                 publish_stratagem: Callable[[str], None] | None = None, logger: Any = None,
                 poses: dict[str, Pose] | None = None, frame_id: str = "map"):
        self.executor = executor
        self.send_goal = send_goal
        self.publish_stratagem = publish_stratagem
        self.logger = logger if logger is not None else _Silent()
        self.poses = dict(poses or {})
        self.frame_id = frame_id
        self.current_goal: Goal | None = None
        self._stratagem: str | None = None

    def start(self) -> Goal:
        """Begin a mission: the start node's macro-action goes out as the first goal."""
        self.executor.reset()
        self._stratagem = None
        self.logger.info(f"{self.executor.agent_name}: mission start")
        return self._emit()

    reset = start

    def on_observation(self, observation: int | str) -> Goal | None:
        """The running macro-action ended with ``observation``: send the next goal.

        A bad observation is logged and ignored (returns None; nothing changes).
        """
        try:
            self.executor.act(observation)
        except ValidationError as err:
            self.logger.error(f"ignored macro-observation {observation!r}: {err}")
            return None
        return self._emit()

    def goal_for(self, macro_action: str) -> Goal:
        """The goal message of a macro-action (with the vantage point's pose for a Move)."""
        kind, args = parse_macro_action(macro_action)
        pose = None
        if kind == "Move" and len(args) == 1 and self.poses:
            pose = self.poses.get(args[0])
            if pose is None:
                self.logger.warning(f"no pose for vantage point {args[0]!r} in vantage_poses; "
                                    "the goal goes out without one")
        return Goal(self.executor.agent_name, macro_action, kind, args, pose, self.frame_id,
                    self.executor.decisions)

    def _emit(self) -> Goal:
        goal = self.goal_for(self.executor.current_action)
        self.current_goal = goal
        self.send_goal(goal)
        stratagem = self.executor.current_stratagem
        if stratagem is not None and stratagem != self._stratagem:
            self._stratagem = stratagem
            if self.publish_stratagem is not None:
                self.publish_stratagem(stratagem)
            self.logger.info(f"{self.executor.agent_name}: following stratagem {stratagem}")
        return goal


@dataclass(frozen=True)
class Interfaces:
    """The message and service types ``attach`` uses (ROS's, or fakes in tests)."""

    String: Any  # std_msgs/msg/String
    Int32: Any  # std_msgs/msg/Int32
    Trigger: Any  # std_srvs/srv/Trigger
    latched_qos: Any = 1  # QoS of the stratagem topic (transient local under ROS)


PARAMETERS = {  # name -> default (declared on the node)
    "controller_file": "",
    "agent": "",
    "seed": -1,
    "observation_format": "name",
    "vantage_poses": "",
    "frame_id": "map",
}


def attach(node: Any, interfaces: Interfaces) -> ControllerBridge:
    """Read the node's parameters, build the bridge, create its topics and service.

    ``node`` needs only ``declare_parameter``, ``create_publisher``,
    ``create_subscription``, ``create_service`` and ``get_logger`` (rclpy's
    ``Node`` has them; the tests pass a fake). Sends the first goal.
    """
    p = {name: node.declare_parameter(name, default).value for name, default in PARAMETERS.items()}
    if not p["controller_file"]:
        raise ValidationError("parameter controller_file is required (the controller JSON file)")
    if p["agent"] in ("", None):
        raise ValidationError("parameter agent is required (this robot's agent name in the file)")
    fmt = p["observation_format"]
    if fmt not in ("name", "index"):
        raise ValidationError(f"parameter observation_format is {fmt!r}; expected 'name' or 'index'")
    agent = int(p["agent"]) if str(p["agent"]).isdigit() else p["agent"]
    seed = None if int(p["seed"]) < 0 else int(p["seed"])
    executor = AgentExecutor.from_file(p["controller_file"], agent, seed=seed)
    poses = load_poses(p["vantage_poses"]) if p["vantage_poses"] else None
    log = node.get_logger()
    goal_pub = node.create_publisher(interfaces.String, "macro_action", 10)
    stratagem_pub = node.create_publisher(interfaces.String, "stratagem", interfaces.latched_qos)

    def send_goal(goal: Goal) -> None:
        goal_pub.publish(interfaces.String(data=goal.to_json()))
        log.info(f"goal {goal.decision}: {goal.macro_action}")

    def publish_stratagem(name: str) -> None:
        stratagem_pub.publish(interfaces.String(data=name))

    bridge = ControllerBridge(executor, send_goal, publish_stratagem, log, poses, p["frame_id"])

    def on_observation(msg: Any) -> None:
        bridge.on_observation(msg.data if fmt == "name" else int(msg.data))

    def on_reset(request: Any, response: Any) -> Any:
        goal = bridge.reset()
        response.success = True
        response.message = goal.macro_action
        return response

    obs_type = interfaces.String if fmt == "name" else interfaces.Int32
    node.create_subscription(obs_type, "macro_observation", on_observation, 10)
    node.create_service(interfaces.Trigger, "~/reset", on_reset)
    bridge.start()
    return bridge


# --- ROS 2 ----------------------------------------------------------------------------


class ControllerNode(Node):
    """The ROS 2 node: ``attach`` on an rclpy node named ``stratagem_controller``."""

    def __init__(self):
        super().__init__("stratagem_controller")
        qos = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.bridge = attach(self, Interfaces(String, Int32, Trigger, qos))


def main(args: list[str] | None = None) -> None:
    """Spin the node until Ctrl-C."""
    if rclpy is None:
        raise SystemExit("this node needs ROS 2 (rclpy, std_msgs, std_srvs): source your ROS 2 "
                         "setup, e.g. `source /opt/ros/humble/setup.bash`")
    rclpy.init(args=args)
    node = ControllerNode()
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()

"""The ROS 2 node example's logic, with a fake node: no ROS needed."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

from stratagem.controller_io import FORMAT
from stratagem.errors import ValidationError

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "ros2_controller_node.py"


def load_example():
    spec = importlib.util.spec_from_file_location("ros2_controller_node", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


node_mod = load_example()

# R1: Move(bF1) -> on "enemy" Tag, on "clear" Move(rB2); after either, the next node's action.
TEAM = {
    "format": FORMAT, "kind": "deterministic", "domain": "ctf",
    "agents": [
        {"name": "blue1", "actions": ["Move(bF1)", "Move(rB2)", "Sentry(left)", "Tag"],
         "observations": ["clear", "enemy"], "start": 0,
         "nodes": [{"action": 0, "next": [1, 2]}, {"action": 1, "next": [0, 2]},
                   {"action": 3, "next": [0, 0]}]},
        {"name": "blue2", "actions": ["Move(bF1)", "Move(rB2)", "Sentry(left)", "Tag"],
         "observations": ["clear", "enemy"], "start": 2,
         "nodes": [{"action": 0, "next": [0, 0]}, {"action": 1, "next": [1, 1]},
                   {"action": 2, "next": [2, 2]}]},
    ],
}


class FakeMsg:
    def __init__(self, data=None):
        self.data = data


class FakeTrigger:
    class Request:
        pass

    class Response:
        success = False
        message = ""


class FakePublisher:
    def __init__(self, msg_type, topic):
        self.msg_type, self.topic, self.sent = msg_type, topic, []

    def publish(self, msg):
        assert isinstance(msg, self.msg_type)
        self.sent.append(msg.data)


class FakeLogger:
    def __init__(self):
        self.lines = {"info": [], "warning": [], "error": []}

    def info(self, msg):
        self.lines["info"].append(msg)

    def warning(self, msg):
        self.lines["warning"].append(msg)

    def error(self, msg):
        self.lines["error"].append(msg)


class FakeParameter:
    def __init__(self, value):
        self.value = value


class FakeNode:
    """The parts of rclpy.node.Node that ``attach`` uses, recording what it creates."""

    def __init__(self, **params):
        self.params = params
        self.publishers, self.subscriptions, self.services = {}, {}, {}
        self.logger = FakeLogger()

    def declare_parameter(self, name, default):
        return FakeParameter(self.params.get(name, default))

    def create_publisher(self, msg_type, topic, qos):
        self.publishers[topic] = FakePublisher(msg_type, topic)
        return self.publishers[topic]

    def create_subscription(self, msg_type, topic, callback, qos):
        self.subscriptions[topic] = (msg_type, callback)

    def create_service(self, srv_type, name, callback):
        self.services[name] = (srv_type, callback)

    def get_logger(self):
        return self.logger

    # helpers for the tests
    def observe(self, data):
        msg_type, callback = self.subscriptions["macro_observation"]
        callback(msg_type(data=data))

    def goals(self):
        return [json.loads(g) for g in self.publishers["macro_action"].sent]


INTERFACES = node_mod.Interfaces(String=type("String", (FakeMsg,), {}),
                                 Int32=type("Int32", (FakeMsg,), {}), Trigger=FakeTrigger)


@pytest.fixture
def team_file(tmp_path):
    path = tmp_path / "team.json"
    path.write_text(json.dumps(TEAM))
    return path


@pytest.fixture
def poses_file(tmp_path):
    path = tmp_path / "poses.json"
    path.write_text('{"bF1": [1.0, -1.0, 1.57], "rB2": [5, 4]}')
    return path


def test_poses_from_yaml(tmp_path, poses_file):
    pytest.importorskip("yaml")
    path = tmp_path / "poses.yaml"
    path.write_text("bF1: [1.0, -1.0, 1.57]\nrB2: [5, 4]\n")
    assert node_mod.load_poses(path) == node_mod.load_poses(poses_file)
    assert node_mod.load_poses(path) == {"bF1": (1.0, -1.0, 1.57), "rB2": (5.0, 4.0, 0.0)}
    path.write_text("bF1: [1, 2\n")
    with pytest.raises(ValidationError, match="not valid YAML"):
        node_mod.load_poses(path)


def test_observations_in_macro_actions_out(team_file, poses_file):
    node = FakeNode(controller_file=str(team_file), agent="blue1",
                    vantage_poses=str(poses_file))
    bridge = node_mod.attach(node, INTERFACES)
    assert node.subscriptions["macro_observation"][0] is INTERFACES.String
    node.observe("clear")
    node.observe("enemy")
    node.observe("clear")
    goals = node.goals()
    assert [g["macro_action"] for g in goals] == ["Move(bF1)", "Move(rB2)", "Tag", "Move(bF1)"]
    assert goals[0] == {"agent": "blue1", "macro_action": "Move(bF1)", "kind": "Move",
                        "args": ["bF1"], "pose": [1.0, -1.0, 1.57], "frame_id": "map",
                        "decision": 0}
    assert goals[1]["pose"] == [5.0, 4.0, 0.0] and goals[2]["pose"] is None
    assert [g["decision"] for g in goals] == [0, 1, 2, 3]
    assert bridge.current_goal.macro_action == "Move(bF1)"
    assert node.publishers["stratagem"].sent == []  # not a fused controller
    assert node.logger.lines["error"] == []


def test_index_observations_and_agent_by_index(team_file):
    node = FakeNode(controller_file=str(team_file), agent="1", observation_format="index")
    node_mod.attach(node, INTERFACES)
    assert node.subscriptions["macro_observation"][0] is INTERFACES.Int32
    node.observe(1)
    assert [g["macro_action"] for g in node.goals()] == ["Sentry(left)", "Sentry(left)"]
    assert node.goals()[0]["agent"] == "blue2" and node.goals()[0]["pose"] is None


def test_fused_controller_publishes_its_stratagem(tmp_path):
    doc = json.loads(json.dumps(TEAM))
    doc["stratagems"] = ["vs-E1", "vs-E2"]
    for block in doc["agents"]:
        for q, node in enumerate(block["nodes"]):
            node["stratagem"] = 0 if q == 0 else 1
    path = tmp_path / "fused.json"
    path.write_text(json.dumps(doc))
    node = FakeNode(controller_file=str(path), agent="blue1")
    node_mod.attach(node, INTERFACES)
    assert node.publishers["stratagem"].sent == ["vs-E1"]
    node.observe("clear")  # node 1: vs-E2
    node.observe("enemy")  # node 2: still vs-E2, nothing new to publish
    node.observe("clear")  # node 0: back to vs-E1
    assert node.publishers["stratagem"].sent == ["vs-E1", "vs-E2", "vs-E1"]
    assert any("following stratagem vs-E2" in line for line in node.logger.lines["info"])


@pytest.mark.parametrize("bad", ["Enemy", "", "a0b1c0d0e1f0"])
def test_bad_observation_is_logged_and_ignored(team_file, bad):
    node = FakeNode(controller_file=str(team_file), agent="blue1")
    bridge = node_mod.attach(node, INTERFACES)
    node.observe(bad)
    assert len(node.goals()) == 1  # only the first goal: nothing new was sent
    assert bridge.executor.current_node == 0
    (line,) = node.logger.lines["error"]
    assert f"ignored macro-observation {bad!r}" in line and "is not one of" in line
    node.observe("enemy")  # and the node carries on
    assert node.goals()[-1]["macro_action"] == "Tag"


def test_bad_index_observation_is_logged(team_file):
    node = FakeNode(controller_file=str(team_file), agent="blue1", observation_format="index")
    node_mod.attach(node, INTERFACES)
    node.observe(7)
    assert "observation index 7 is not in [0, 2)" in node.logger.lines["error"][0]
    assert len(node.goals()) == 1


def test_reset_service_restarts_the_mission(team_file):
    node = FakeNode(controller_file=str(team_file), agent="blue1")
    bridge = node_mod.attach(node, INTERFACES)
    node.observe("enemy")
    assert bridge.executor.current_node == 2
    srv_type, callback = node.services["~/reset"]
    response = callback(srv_type.Request(), srv_type.Response())
    assert response.success and response.message == "Move(bF1)"
    assert bridge.executor.current_node == 0 and bridge.executor.decisions == 0
    assert [g["decision"] for g in node.goals()] == [0, 1, 0]


def test_bridge_alone_with_plain_callables(team_file):
    from stratagem.executor import AgentExecutor

    sent, strategies = [], []
    bridge = node_mod.ControllerBridge(AgentExecutor.from_file(team_file, "blue1"), sent.append,
                                       strategies.append)
    assert bridge.start().macro_action == "Move(bF1)"
    assert bridge.on_observation("enemy").kind == "Tag"
    assert bridge.on_observation(None) is None  # silent logger by default
    assert [g.macro_action for g in sent] == ["Move(bF1)", "Tag"] and strategies == []


def test_missing_or_bad_parameters_are_clear_errors(team_file, tmp_path):
    with pytest.raises(ValidationError, match="controller_file is required"):
        node_mod.attach(FakeNode(agent="blue1"), INTERFACES)
    with pytest.raises(ValidationError, match="agent is required"):
        node_mod.attach(FakeNode(controller_file=str(team_file)), INTERFACES)
    with pytest.raises(ValidationError, match="no agent named 'red1'"):
        node_mod.attach(FakeNode(controller_file=str(team_file), agent="red1"), INTERFACES)
    with pytest.raises(ValidationError, match="observation_format is 'bits'"):
        node_mod.attach(FakeNode(controller_file=str(team_file), agent="blue1",
                                 observation_format="bits"), INTERFACES)
    bad = tmp_path / "poses.json"
    bad.write_text('{"bF1": [1, "north"]}')
    with pytest.raises(ValidationError, match=r"pose of 'bF1' is \[1, 'north'\]"):
        node_mod.attach(FakeNode(controller_file=str(team_file), agent="blue1",
                                 vantage_poses=str(bad)), INTERFACES)


def test_parse_macro_action():
    assert node_mod.parse_macro_action("Move(bF1)") == ("Move", ("bF1",))
    assert node_mod.parse_macro_action("Pincer(rB1, rB2)") == ("Pincer", ("rB1", "rB2"))
    assert node_mod.parse_macro_action("Tag") == ("Tag", ())
    assert node_mod.parse_macro_action("listen") == ("listen", ())


def test_the_file_imports_without_ros():
    code = (f"import importlib.util, sys; sys.modules['rclpy'] = None; "
            f"spec = importlib.util.spec_from_file_location('n', {str(EXAMPLE)!r}); "
            "m = importlib.util.module_from_spec(spec); sys.modules['n'] = m; "
            "spec.loader.exec_module(m); assert m.rclpy is None; "
            "bad = [x for x in ('numba', 'matplotlib') if x in sys.modules]; assert not bad, bad\n"
            "try:\n    m.main()\nexcept SystemExit as e:\n    print(e)\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0, result.stderr
    assert "needs ROS 2" in result.stdout

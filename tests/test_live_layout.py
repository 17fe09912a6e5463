"""The shipped viewer layout names only what live mode serves: topics, fields, services."""
import json
import re

from muaori_ros.io import topics
from muaori_ros.io.typestore import typestore
from muaori_ros.live import schemas
from muaori_ros.live.gate import CLIENT_TOPICS, RESET_SERVICE, STOP_SERVICE
from tests.conftest import ROOT

LAYOUT = ROOT / "config" / "layouts" / "muaori_live.json"
SERVED = {t.name: t.type for t in topics.TOPICS}
PANELS = {"Plot", "StateTransitions", "RawMessages", "Table", "3D", "Publish", "CallService"}


def layout():
    return json.loads(LAYOUT.read_text())


def tree_panels(node):
    if isinstance(node, str):
        return [node]
    assert node["direction"] in ("row", "column") and 0 < node["splitPercentage"] < 100
    return tree_panels(node["first"]) + tree_panels(node["second"])


def field_exists(typename: str, path: list[str]) -> bool:
    store = typestore()
    for name in path:
        fields = dict(store.fielddefs[typename][1])
        if name not in fields:
            return False
        kind, detail = fields[name]
        typename = detail if isinstance(detail, str) else None
        if typename is None:
            return name == path[-1]
    return True


def test_every_panel_in_the_tree_has_a_config_and_every_config_is_shown():
    data = layout()
    shown = tree_panels(data["layout"])
    assert sorted(shown) == sorted(data["configById"])
    assert {panel.split("!")[0] for panel in shown} == PANELS


def test_plotted_and_listed_paths_are_fields_of_the_served_topics():
    paths = []
    for panel, config in layout()["configById"].items():
        paths += [p["value"] for p in config.get("paths", [])]
        if "topicPath" in config:
            paths.append(config["topicPath"])
        for topic in config.get("topics", {}):
            paths.append(topic)
    assert paths
    for path in paths:
        topic, *fields = re.split(r"\.", path)
        assert topic in SERVED, f"{path}: {topic} is not a topic live mode serves"
        assert field_exists(SERVED[topic], fields), f"{path}: no such field in {SERVED[topic]}"


def test_the_control_panels_use_what_clients_may_publish_and_call():
    configs = layout()["configById"]
    published = {c["topicName"]: c["datatype"] for p, c in configs.items() if p.startswith("Publish!")}
    assert published == CLIENT_TOPICS
    for panel, config in configs.items():
        if panel.startswith("Publish!"):
            value = json.loads(config["value"])
            assert set(value) == {name for name, _ in typestore().fielddefs[config["datatype"]][1]}
    assert {c["serviceName"] for p, c in configs.items() if p.startswith("CallService!")} == \
        {STOP_SERVICE, RESET_SERVICE}
    assert configs["3D!markers"]["followTf"] == "muaori_base"
    assert schemas.STRING == CLIENT_TOPICS["/muaori/target_state"]

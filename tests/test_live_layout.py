"""The shipped viewer layout: a file Foxglove and Lichtblick import, naming only what live mode
serves (topics, fields, services).

The format is the apps' own, read from their public sources: an imported file must be an
object with `configById` and `globalVariables` objects and `playbackConfig.speed` a number,
`userNodes` an object if present, `layout` a mosaic tree of `{direction, first, second,
splitPercentage}` whose leaves are panel ids `Type!id` (Lichtblick's `validateLayoutData`, the
same rules as Foxglove's import). Each panel's config keys are those its panel type reads
(Lichtblick `suite-base/src/panels/*/types.ts`, Foxglove Studio `studio-base/src/panels/*`),
and the custom title is `foxglovePanelTitle` in Foxglove and `lichtblickPanelTitle` in
Lichtblick, so the layout sets both.
"""
import json
import re

from muaori_ros.io import topics
from muaori_ros.io.typestore import typestore
from muaori_ros.live import schemas
from muaori_ros.live.gate import CLIENT_TOPICS, RESET_SERVICE, STOP_SERVICE, TARGET_STATE_TOPIC
from tests.conftest import ROOT

LAYOUT = ROOT / "config" / "layouts" / "muaori_live.json"
SERVED = {t.name: t.type for t in topics.TOPICS} | {TARGET_STATE_TOPIC: schemas.STRING}
TITLES = {"foxglovePanelTitle", "lichtblickPanelTitle"}
# panel type -> the config keys the panel reads (both apps)
PANEL_KEYS = {
    "Plot": {"paths", "minXValue", "maxXValue", "minYValue", "maxYValue", "showLegend", "legendDisplay",
             "showPlotValuesInLegend", "showXAxisLabels", "showYAxisLabels", "isSynced", "xAxisVal",
             "xAxisPath", "xAxisLabel", "yAxisLabel", "followingViewWidth", "sidebarDimension"},
    "StateTransitions": {"paths", "isSynced", "xAxisMaxValue", "xAxisMinValue", "xAxisRange",
                         "xAxisLabel", "showPoints"},
    "RawMessages": {"diffEnabled", "diffMethod", "diffTopicPath", "expansion", "showFullMessageForDiff",
                    "topicPath", "fontSize"},
    "Table": {"topicPath"},
    "3D": {"cameraState", "followTf", "followMode", "scene", "publish", "transforms", "topics", "layers",
           "imageMode"},
    "Publish": {"topicName", "datatype", "buttonText", "buttonTooltip", "buttonColor", "advancedView", "value"},
    "CallService": {"serviceName", "datatype", "requestPayload", "layout", "buttonText", "buttonTooltip",
                    "buttonColor"},
}
PATH_KEYS = {"Plot": {"value", "enabled", "timestampMethod", "label", "color", "showLine", "lineSize"},
             "StateTransitions": {"value", "enabled", "timestampMethod", "label", "color"}}
CHOICES = {"legendDisplay": {"floating", "top", "left", "none"},
           "xAxisVal": {"timestamp", "index", "custom", "currentCustom"},
           "timestampMethod": {"receiveTime", "headerStamp"},
           "followMode": {"follow-pose", "follow-position", "follow-none"},
           "diffMethod": {"custom", "previous message"}, "layout": {"vertical", "horizontal"}}
CAMERA_KEYS = {"distance", "perspective", "phi", "target", "targetOffset", "targetOrientation",
               "thetaOffset", "fovy", "near", "far"}
GRID_KEYS = {"visible", "frameLocked", "label", "instanceId", "layerId", "frameId", "size", "divisions",
             "lineWidth", "color", "position", "rotation"}


def layout():
    return json.loads(LAYOUT.read_text())


def tree_panels(node):
    if isinstance(node, str):
        return [node]
    assert set(node) == {"direction", "first", "second", "splitPercentage"}
    assert node["direction"] in ("row", "column") and 0 < node["splitPercentage"] < 100
    return tree_panels(node["first"]) + tree_panels(node["second"])


def field_exists(typename: str, path: list[str]) -> bool:
    fields = dict(typestore().fielddefs[typename][1])
    for name in path:
        if name not in fields:
            return False
        kind, detail = fields[name]
        if not isinstance(detail, str):     # a leaf (a number, a string, an array of them)
            return name == path[-1]
        fields = dict(typestore().fielddefs[detail][1])
    return True


def test_the_file_passes_the_apps_import_checks():
    data = layout()
    assert set(data) <= {"configById", "globalVariables", "playbackConfig", "userNodes", "layout", "version"}
    assert isinstance(data["configById"], dict) and isinstance(data["globalVariables"], dict)
    assert isinstance(data["playbackConfig"]["speed"], (int, float))
    assert isinstance(data.get("userNodes", {}), dict)


def test_every_panel_in_the_tree_has_a_config_and_every_config_is_shown():
    data = layout()
    shown = tree_panels(data["layout"])
    assert sorted(shown) == sorted(data["configById"])
    assert all(re.fullmatch(r"[A-Za-z0-9]+![A-Za-z0-9_-]+", panel) for panel in shown)
    assert {panel.split("!")[0] for panel in shown} == set(PANEL_KEYS)


def test_each_panel_config_uses_only_keys_and_values_its_panel_type_reads():
    for panel, config in layout()["configById"].items():
        kind = panel.split("!")[0]
        assert TITLES <= set(config), f"{panel}: a title for each app"
        assert config["foxglovePanelTitle"] == config["lichtblickPanelTitle"]
        assert set(config) - TITLES <= PANEL_KEYS[kind], f"{panel}: {set(config) - TITLES - PANEL_KEYS[kind]}"
        for path in config.get("paths", []):
            assert set(path) <= PATH_KEYS[kind] and "value" in path and "timestampMethod" in path, path
            assert path["timestampMethod"] in CHOICES["timestampMethod"]
        for key, allowed in CHOICES.items():
            if key in config:
                assert config[key] in allowed, f"{panel}: {key} = {config[key]!r}"
        if kind == "3D":
            assert set(config["cameraState"]) == CAMERA_KEYS
            for instance, layer in config["layers"].items():
                assert set(layer) <= GRID_KEYS and layer["layerId"] == "foxglove.Grid"
                assert layer["instanceId"] == instance
        if kind == "CallService":
            json.loads(config["requestPayload"])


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
    for topic, typename in published.items():
        # a viewer builds the message from the schema of the channel it is offered for the topic
        assert SERVED[topic] == typename
    for panel, config in configs.items():
        if panel.startswith("Publish!"):
            value = json.loads(config["value"])
            assert set(value) == {name for name, _ in typestore().fielddefs[config["datatype"]][1]}
    assert {c["serviceName"] for p, c in configs.items() if p.startswith("CallService!")} == \
        {STOP_SERVICE, RESET_SERVICE}
    assert configs["3D!markers"]["followTf"] == "muaori_base"

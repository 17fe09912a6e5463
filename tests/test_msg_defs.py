"""msg_defs/ is a valid rosidl interface package and the typestore sees exactly its types."""
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from muaori_ros.errors import MessageError
from muaori_ros.io import messages
from muaori_ros.io.rosidl_names import name_problems
from muaori_ros.io.typestore import Interface, build_typestore, read_interfaces

ROOT = Path(__file__).resolve().parent.parent
MSG_DEFS = ROOT / "msg_defs"
INTERFACES = read_interfaces(MSG_DEFS)


@pytest.mark.parametrize("interface", INTERFACES, ids=lambda i: i.path.name)
def test_every_interface_name_follows_rosidl_rules(interface):
    assert name_problems(interface, "muaori_msgs") == []


def _fake(tmp_path, text, name="GoodName", kind="msg"):
    path = tmp_path / f"{name}.{kind}"
    path.write_text(text)
    return Interface(kind, name, path, {f"muaori_msgs/{kind}/{name}": text})


@pytest.mark.parametrize("text, name, complaint", [
    ("float64 fooBar\n", "GoodName", "fooBar"),
    ("float64 foo__bar\n", "GoodName", "foo__bar"),
    ("float64 trailing_\n", "GoodName", "trailing_"),
    ("float64 class\n", "GoodName", "keyword"),
    ("int32 sequence\n", "GoodName", "keyword"),
    ("uint8 lower=1\n", "GoodName", "constant 'lower'"),
    ("float64 x\nfloat64 x\n", "GoodName", "twice"),
    ("float64 x\n", "Bad_Name", "CamelCase"),
    ("float64 x\n", "lowerName", "CamelCase"),
])
def test_the_name_check_rejects_what_colcon_build_would(tmp_path, text, name, complaint):
    problems = name_problems(_fake(tmp_path, text, name), "muaori_msgs")
    assert any(complaint in p for p in problems), problems


def test_rosbags_alone_accepts_a_name_rosidl_rejects(tmp_path):
    # Why the check exists: the typestore happily registers a camelCase field.
    (tmp_path / "msg").mkdir()
    (tmp_path / "msg" / "Odd.msg").write_text("float64 fooBar\n")
    store = build_typestore(tmp_path)
    assert "muaori_msgs/msg/Odd" in store.fielddefs
    assert name_problems(read_interfaces(tmp_path)[0], "muaori_msgs")


def test_typestore_holds_every_part_of_services_and_actions():
    store = messages.typestore()
    for part in ("_Request", "_Response"):
        assert f"muaori_msgs/srv/PlanPath{part}" in store.fielddefs
    for part in ("_Goal", "_Result", "_Feedback", "_SendGoal_Request", "_SendGoal_Response",
                 "_GetResult_Request", "_GetResult_Response", "_FeedbackMessage"):
        assert f"muaori_msgs/action/ReachTarget{part}" in store.fielddefs
    assert "sensor_msgs/msg/FluidPressure" in store.fielddefs


def test_a_service_field_with_a_bare_type_resolves_to_this_packages_msg():
    _, fields = messages.typestore().fielddefs["muaori_msgs/srv/PlanPath_Response"]
    assert dict(fields)["path"][1] == "muaori_msgs/msg/PressurePath"


def test_a_malformed_service_file_is_refused_with_its_path(tmp_path):
    (tmp_path / "msg").mkdir()
    (tmp_path / "srv").mkdir()
    (tmp_path / "srv" / "Broken.srv").write_text("bool a\n---\nbool b\n---\nbool c\n")
    with pytest.raises(MessageError, match="Broken.srv"):
        read_interfaces(tmp_path)


def test_a_field_of_an_undefined_type_is_refused(tmp_path):
    (tmp_path / "msg").mkdir()
    (tmp_path / "msg" / "Lonely.msg").write_text("NoSuchType thing\n")
    with pytest.raises(MessageError, match="Lonely"):
        build_typestore(tmp_path)


def test_package_xml_is_an_interface_package_depending_on_every_used_package():
    root = ET.parse(MSG_DEFS / "package.xml").getroot()
    assert root.findtext("name") == "muaori_msgs"
    assert root.findtext("member_of_group") == "rosidl_interface_packages"
    assert root.find("export").findtext("build_type") == "ament_cmake"
    declared = {e.text for e in root.iter() if e.tag in ("depend", "build_depend", "exec_depend")}
    used = set()
    for interface in INTERFACES:
        used |= set(re.findall(r"^\s*([a-z_]+)/[A-Z]", interface.path.read_text(), re.M))
    if any(i.kind == "action" for i in INTERFACES):
        used |= {"action_msgs"}
    used |= {"builtin_interfaces"}
    assert used - {"muaori_msgs"} <= declared, used - declared
    cmake = (MSG_DEFS / "CMakeLists.txt").read_text()
    assert "rosidl_generate_interfaces" in cmake
    for package in used - {"muaori_msgs"}:
        assert package in cmake

"""Configuration files that cannot be read: one error line naming the file and the line."""
import pytest

from muaori_ros.estimation.calibration import calibrated_library_data
from muaori_ros.errors import DesignError, LibraryError, ParameterError, SceneError
from muaori_ros.model.design import load_design
from muaori_ros.model.library import ModuleLibrary, load_library
from muaori_ros.paths import config_dir
from muaori_ros.runtime.params import load_parameter_file
from muaori_ros.scene import load_scene
from muaori_ros.yaml_file import read_yaml, unknown_key_message
from tests.cli import muaori

BAD_YAML = "design: '[2//3;4//6]'\nname: [unclosed\nsource: paper\n"


def bad_file(tmp_path, text=BAD_YAML):
    path = tmp_path / "broken.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("load, error, what", [
    (load_library, LibraryError, "library"),
    (lambda p: load_design(str(p)), DesignError, "design file"),
    (load_scene, SceneError, "scene"),
    (load_parameter_file, ParameterError, "parameter file"),
    (lambda p: calibrated_library_data(ModuleLibrary(1, 1, 1, 1, {}, path=p), {}), LibraryError,
     "library"),
])
def test_bad_yaml_is_one_line_naming_the_file_and_the_line(tmp_path, load, error, what):
    path = bad_file(tmp_path)
    with pytest.raises(error) as caught:
        load(path)
    message = str(caught.value)
    assert "\n" not in message and "<unicode string>" not in message
    assert message.startswith(f"{what} {path}: not valid YAML: line 3")


@pytest.mark.parametrize("load, error", [(load_library, LibraryError),
                                         (load_parameter_file, ParameterError)])
def test_an_unreadable_file_is_one_line_naming_it(tmp_path, load, error):
    folder = tmp_path / "a_folder.yaml"
    folder.mkdir()
    with pytest.raises(error, match=f"{folder}: cannot read it") as caught:
        load(folder)
    assert "\n" not in str(caught.value)


def test_a_binary_file_is_not_text(tmp_path):
    path = tmp_path / "x.yaml"
    path.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(LibraryError, match="not a text file"):
        read_yaml(path, LibraryError, "library")


def test_a_design_file_typo_gets_a_did_you_mean(tmp_path):
    path = bad_file(tmp_path, "desgin: '[2//3;4//6]'\n")
    with pytest.raises(DesignError, match=r"unknown key 'desgin' \(did you mean 'design'\?"):
        load_design(str(path))


def test_an_unknown_design_name_lists_the_shipped_designs():
    with pytest.raises(DesignError) as caught:
        load_design("paper_2unt", config_dir() / "designs")
    assert "paper_2unit" in str(caught.value) and "paper_3unit" in str(caught.value)


def test_the_library_keeps_its_did_you_mean(tmp_path):
    text = (config_dir() / "modules.yaml").read_text().replace("edge_mm:", "edge_nm:", 1)
    with pytest.raises(LibraryError, match="unknown key 'edge_nm' \\(did you mean 'edge_mm'\\?"):
        load_library(bad_file(tmp_path, text))


def test_a_scene_key_typo_gets_a_did_you_mean(tmp_path):
    path = bad_file(tmp_path, "name: t\ndesgin: paper_2unit\nduration_s: 1\n")
    with pytest.raises(SceneError, match="did you mean 'design'"):
        load_scene(path)


def test_unknown_key_message_without_a_close_match_lists_what_is_allowed():
    assert unknown_key_message("zzz", ["design", "name"]) == "unknown key 'zzz' (allowed: design, name)"


@pytest.mark.parametrize("value", ["nan", "-1", "inf"])
def test_states_names_the_option_the_user_typed(value):
    result = muaori("states", "paper_2unit", "--margin-sigma", value)
    assert result.returncode == 2 and result.stderr.count("\n") == 1
    assert "--margin-sigma must be a finite number >= 0" in result.stderr
    assert "k_sigma" not in result.stderr

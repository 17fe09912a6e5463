"""The `design` and `library` parameters every model-using node declares, and the actuator they name."""
from __future__ import annotations

from ..errors import MuaoriError, ParameterError
from ..model.actuator import Actuator, load_actuator
from ..runtime.port import Runtime


def actuator_from_parameters(rt: Runtime, node_name: str, default_design: str = "paper_2unit") -> Actuator:
    """Declare `design` and `library` on the node and load the actuator they name; a bad design
    or library is a ParameterError naming the node."""
    design = rt.parameter("design", default_design,
                          "design text such as [2//3;4//6], a design file or a shipped name")
    library = rt.parameter("library", "", "module library YAML ('' = the shipped one)")
    if not design:
        raise ParameterError(f"node {node_name}: parameter 'design' must name a design")
    try:
        return load_actuator(design, library)
    except ParameterError:
        raise   # already names the node and the parameter
    except MuaoriError as exc:
        raise ParameterError(f"node {node_name}: {exc}") from exc

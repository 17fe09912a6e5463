"""Every rate a verb or node takes is checked against the pump model's limit, read from the
model (not copied), in the same words everywhere."""
import pytest

from muaori_ros.cli import main
from muaori_ros.control.planner import PlannerSettings
from muaori_ros.control.sequencer import SequencerSettings
from muaori_ros.errors import MuaoriError, PlanError, SequencerError
from muaori_ros.pump_rates import check_rate, max_rate_ml_min


def test_the_limit_is_the_pump_models_own():
    """One source: the users' ceiling, the simulated plant's and the pump models' are one
    number, and no model's twin offers a rate the plant refuses."""
    from muaori_ros.drivers.pump_models import PUMP_MODELS, SIMULATED_MODEL, model_limits
    from sim_driver.parameters import PlantParameters
    assert max_rate_ml_min() == PlantParameters().max_flow_ml_min \
        == model_limits(SIMULATED_MODEL).fastest_ml_min
    assert all(limits.fastest_ml_min <= max_rate_ml_min() for limits in PUMP_MODELS.values())
    assert PUMP_MODELS["elite"].fastest_ml_min < max_rate_ml_min()   # 33 mm: 136 mL/min


@pytest.mark.parametrize("rate", [1e12, -1.0, 0.0, float("nan"), float("inf"), True])
def test_a_rate_no_pump_runs_at_is_refused(rate):
    with pytest.raises(MuaoriError, match=r"--flow must be > 0 and at most the pump's"):
        check_rate("--flow", rate)
    assert check_rate("--flow", max_rate_ml_min()) == max_rate_ml_min()


@pytest.mark.parametrize("argv", ["plan paper_2unit --state 01 --flow 1e12",
                                  f"plan paper_2unit --state 01 --flow {max_rate_ml_min() * 1.001:g}",
                                  "sim paper_2unit --rate 1e12", "sim paper_2unit --rate 0"])
def test_the_verbs_refuse_it_in_one_line(argv, capsys):
    assert main(argv.split()) == 2
    err = capsys.readouterr().err
    assert f"at most the pump's {max_rate_ml_min():g} mL/min" in err and len(err.splitlines()) == 1


def test_the_planner_and_sequencer_settings_and_the_sweep_node_refuse_it():
    with pytest.raises(PlanError, match="planner setting flow_ml_min"):
        PlannerSettings(flow_ml_min=1e12).check()
    with pytest.raises(SequencerError, match="sequencer setting flow_ml_min"):
        SequencerSettings(flow_ml_min=1e12).check()
    from muaori_ros.errors import ParameterError
    from muaori_ros.nodes.sweep import SweepNode
    from muaori_ros.runtime.local import LocalGraph
    graph = LocalGraph(parameters={"sweep": {"rate_ml_min": 1e12}})
    with pytest.raises(ParameterError, match="node sweep: rate_ml_min must be > 0 and at most"):
        graph.add_node(SweepNode, "sweep")
    graph.shutdown()

"""`muaori replay` on any log: a result or one line of error, never an internal error.

Hypothesis builds CSV logs with what real rigs and broken loggers write: clipped and flat
stretches, constant pressure, a few rows, huge gaps, jittered and repeated time stamps, NaN,
pump rates that change at every sample, snaps and reversals."""
import numpy as np
from hypothesis import HealthCheck, given, settings, strategies as st

from muaori_ros.cli import main


@st.composite
def logs(draw):
    seed = draw(st.integers(0, 2 ** 32 - 1))
    rng = np.random.default_rng(seed)
    n = draw(st.integers(0, 400))
    period = draw(st.sampled_from([0.001, 0.02, 0.1, 1.0]))
    dt = np.full(n, period)
    if draw(st.booleans()):                       # jittered stamps
        dt *= rng.uniform(0.2, 1.8, n)
    if draw(st.booleans()):                       # repeated stamps
        dt[rng.random(n) < 0.1] = 0.0
    if draw(st.booleans()) and n:                 # huge gaps
        dt[rng.integers(0, n, 3)] = draw(st.sampled_from([60.0, 1e4, 1e7]))
    t = np.cumsum(dt)
    if draw(st.booleans()):                       # a rate that changes at every sample
        flow = rng.uniform(-40.0, 40.0, n)
    else:
        flow = np.where(np.arange(n) < n // 2, 20.0, -20.0) * draw(st.sampled_from([0.0, 0.01, 1.0]))
    volume = np.round(np.cumsum(flow * dt / 60.0), draw(st.sampled_from([3, 6])))
    pressure = draw(st.sampled_from([0.5, 1.0, 5.0])) * volume + rng.normal(0, draw(
        st.sampled_from([0.0, 0.01, 0.3])), n)
    pressure -= np.where(np.arange(n) > n // 3, draw(st.sampled_from([0.0, 1.0, 3.0])), 0.0)  # a snap
    if draw(st.booleans()):                       # clipped
        pressure = np.minimum(pressure, np.quantile(pressure, 0.7) if n else 0.0)
    if draw(st.booleans()):                       # constant pressure
        pressure[:] = draw(st.sampled_from([0.0, 12.5, 200.0]))
    if draw(st.booleans()) and n:                 # a flat stretch
        a = rng.integers(0, n)
        pressure[a:a + 50] = pressure[a]
    if draw(st.booleans()):                       # quantised on a coarse grid
        pressure = np.round(pressure / 0.25) * 0.25
    if draw(st.booleans()) and n:                 # NaN in any column
        for column in (t, volume, pressure):
            column[rng.random(n) < 0.05] = np.nan
    rows = "\n".join(f"{a!r},{b!r},{c!r}" for a, b, c in zip(t.tolist(), volume.tolist(),
                                                               pressure.tolist()))
    return "t_s,volume_ml,pressure_kpa\n" + rows + ("\n" if n else "")


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=logs())
def test_any_log_gives_a_result_or_one_line_of_error(text, tmp_path, capsys):
    path = tmp_path / "log.csv"
    path.write_text(text)
    code = main(["replay", str(path), "--design", "paper_2unit", "--json"])
    err = capsys.readouterr().err
    assert "internal error" not in err, err
    assert code in (0, 2), err
    if code == 2:
        errors = [line for line in err.splitlines() if "error" in line]
        assert len(errors) == 1, err

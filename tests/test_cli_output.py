"""The rule every verb follows for files it writes and the status it exits with: nothing is
overwritten unless asked (--force), never the file being read; every refusal is one line,
exit 2, and comes before the work (so it is quick); the help says all of it."""
import hashlib
import time

import pytest

from tests.cli import muaori, muaori_here
from tests.conftest import ROOT


def _digest(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _one_line_refusal(result, fragment):
    assert result.returncode == 2, result.stderr
    assert fragment in result.stderr and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr


@pytest.mark.parametrize("verb", [
    ("sim", "paper_2unit", "--csv"),
    ("states", "paper_2unit", "--plot"),
    ("design", "--target", "1,2,40", "--n-u", "1", "--n-max", "1", "--plot"),
])
def test_an_existing_output_file_is_kept_unless_force(tmp_path, verb):
    kept = tmp_path / ("out.csv" if verb[0] == "sim" else "out.png")
    kept.write_text("the user's data\n")
    result = muaori(*verb, kept)
    _one_line_refusal(result, "exists already; pass --force")
    assert kept.read_text() == "the user's data\n"
    assert muaori(*verb, kept, "--force").returncode in (0, 1)
    assert kept.read_bytes() != b"the user's data\n"


def test_sim_refuses_a_missing_folder_before_simulating(tmp_path):
    start = time.monotonic()
    result = muaori("sim", "paper_3unit", "--csv", tmp_path / "missing" / "x.csv")
    _one_line_refusal(result, "folder")
    assert "inflate" not in result.stderr            # no progress: nothing was simulated


@pytest.mark.parametrize("suffix", ["txt", "xyz", ""])
def test_a_plot_in_a_format_matplotlib_does_not_write_is_refused_first(tmp_path, suffix):
    result = muaori("states", "paper_2unit", "--plot", tmp_path / f"fig.{suffix}".rstrip("."))
    _one_line_refusal(result, "--plot")
    assert not list(tmp_path.iterdir())


def test_replay_never_writes_the_library_over_the_one_it_reads(tmp_path):
    log = tmp_path / "run.csv"   # a sample every 50 ms: a fifth of the rows for the one replay
    assert muaori("sim", "paper_2unit", "--period", "0.05", "--csv", log).returncode == 0
    library = tmp_path / "mine.yaml"
    library.write_text((ROOT / "config" / "modules.yaml").read_text())
    before = _digest(library)
    # the first refusal as a user meets it (a process of its own), the rest through main()
    for run, target in ((muaori, library), (muaori_here, tmp_path / "." / "mine.yaml")):
        result = run("replay", log, "--design", "paper_2unit", "--library", library,
                     "--write-library", target, "--force")
        _one_line_refusal(result, "is the file this command reads")
    result = muaori_here("replay", log, "--design", "paper_2unit", "--write-library",
                         ROOT / "config" / "modules.yaml", "--force")
    _one_line_refusal(result, "is the file this command reads")
    assert _digest(library) == before
    written = tmp_path / "calibrated.yaml"
    assert muaori("replay", log, "--design", "paper_2unit", "--library", library,
                  "--write-library", written).returncode == 0
    _one_line_refusal(muaori_here("replay", log, "--design", "paper_2unit", "--write-library",
                                  written), "exists already")


def test_run_refuses_an_out_that_is_a_file_or_holds_a_bag(tmp_path):
    (tmp_path / "file").write_text("x")
    _one_line_refusal(muaori("run", "sweep", "--out", tmp_path / "file"), "is a file")
    (tmp_path / "old" / "bag").mkdir(parents=True)
    _one_line_refusal(muaori("run", "sweep", "--out", tmp_path / "old"), "already holds 'bag'")


def test_plot_keeps_an_existing_figure_unless_force(tmp_path):
    (tmp_path / "bag").mkdir()
    figure = tmp_path / "run.png"
    figure.write_text("kept")
    _one_line_refusal(muaori("plot", tmp_path), "exists already")
    assert figure.read_text() == "kept"


@pytest.mark.parametrize("args, fragment", [
    (("design", "--target", "1e300,0,50"), "1e+300 mm from the base"),
    (("plan", "paper_2unit", "--target", "1e308,0,50"), "1e+308 mm from the base"),
    (("plan", "paper_2unit", "--target=1e308,1e308,1e308"), "mm from the base"),
])
def test_absurd_targets_get_one_short_line_and_no_numpy_warning(args, fragment):
    result = muaori(*args)
    _one_line_refusal(result, fragment)
    assert "RuntimeWarning" not in result.stderr and len(result.stderr) < 200


@pytest.mark.parametrize("args, fragment", [
    (("sim", "paper_2unit", "--leak", "1e308"), "--leak must be a finite number >= 0 and <= 1e+06"),
    (("replay", "x.csv", "--design", "paper_2unit", "--columns", "a,b"), "expected three"),
    (("sim",), "the following arguments are required: DESIGN"),
    (("serve-sim", "paper_2unit", "--pump-link", "p", "--sensor-link", "s", "--duration", "nan"),
     "--duration must be a finite number > 0"),
])
def test_usage_errors_and_absurd_numbers_are_one_line_too(args, fragment):
    _one_line_refusal(muaori(*args, timeout=60), fragment)


def test_a_binary_file_given_as_a_log_is_refused_without_echoing_it(tmp_path):
    garbage = tmp_path / "random.csv"
    garbage.write_bytes(bytes(range(256)) * 8)
    result = muaori("replay", garbage, "--design", "paper_2unit")
    _one_line_refusal(result, "binary data, not a CSV pump log")
    assert all(c.isprintable() or c == "\n" for c in result.stderr)


def test_skipped_rows_are_reported_once_as_a_summary(tmp_path):
    log = tmp_path / "nan.csv"
    rows = ["t_s,volume_ml,pressure_kpa"] + [
        f"{0.1 * i:.2f},{0.01 * i:.4f},{'nan' if 50 <= i < 70 else f'{0.05 * i:.3f}'}"
        for i in range(200)]
    log.write_text("\n".join(rows) + "\n")
    result = muaori("replay", log, "--design", "paper_2unit")
    assert result.returncode == 0, result.stderr
    assert "skipped 20 rows NaN or infinite: lines 52-71" in result.stdout
    assert "line 52" not in result.stderr and result.stdout.count("NaN") == 1


def test_every_verb_help_shows_defaults_an_example_and_the_exit_statuses():
    top = muaori("--help")
    assert "130 interrupted" in top.stdout and "2 bad input" in top.stdout
    # `muaori --help` as a user runs it; each verb's help through main() (the same parser)
    for verb in (["states"], ["sim"], ["design"], ["serve-sim"], ["hw", "check"], ["hw", "zero"],
                 ["run"], ["replay"], ["plan"], ["plot"]):
        text = muaori_here(*verb, "--help").stdout
        assert "`" not in text, verb
        assert "\nexample" in text and "exit status: 0 done as asked" in text, verb
    serve = muaori_here("serve-sim", "--help").stdout
    for option in ("--adc-bits BITS", "--noise-kpa KPA", "--rate-hz HZ", "--syringe-ml ML",
                   "--seed S"):
        entry = serve.split("options:", 1)[1].split("\n  " + option, 1)[1].split("\n  -", 1)[0]
        assert "default" in entry, option
    check = muaori_here("hw", "check", "--help").stdout
    assert "(default 115200)" in check and "(default 0)" in check and "(default 1)" in check
    assert "where the sensor reads" in muaori_here("sim", "--help").stdout


def test_replay_never_writes_into_the_bag_it_reads(tmp_path):
    # A bag is a folder: its metadata.yaml and its recording are what replay reads.
    assert muaori("run", "sweep", "--out", tmp_path / "run").returncode == 0
    bag = tmp_path / "run" / "bag"
    inside = sorted(p for p in bag.iterdir() if p.is_file())
    before = {p: _digest(p) for p in inside}
    # the first refusal as a user meets it (a process of its own), the rest through main()
    for k, target in enumerate(inside):
        result = (muaori if k == 0 else muaori_here)(
            "replay", bag, "--design", "paper_2unit", "--write-library", target, "--force")
        _one_line_refusal(result, "which this command reads")
    for option, name in (("--write-library", "new.yaml"), ("--plot", "new.png")):
        _one_line_refusal(muaori_here("replay", bag, "--design", "paper_2unit", option, bag / name),
                          "which this command reads")
    assert {p: _digest(p) for p in inside} == before
    assert sorted(p for p in bag.iterdir() if p.is_file()) == inside

"""flock-report on bad inputs: one line on stderr and a non-zero exit, never a traceback, nothing half-written;
one damaged run is skipped with a warning naming it, not the end of the report."""
import logging
from pathlib import Path

import pytest
import yaml
from torch.utils.tensorboard import SummaryWriter

import flock_torchrl.files as files
from flock_torchrl.report import main
from tests.helpers import one_line_error, run_cli

QUICK = ["--eval-episodes", "0"]  # the runs' own last evaluation: no episodes flown


def _run(root: Path, name: str, seed: int = 0, config: str | None = None, events: bool = True) -> Path:
    """A run directory as flock-train leaves it, as far as flock-report reads it: its config and event files."""
    run = root / name
    (run / ".hydra").mkdir(parents=True)
    (run / "tensorboard").mkdir()
    if config is None:
        config = yaml.safe_dump({"seed": seed, "env": {"scenario": "free"}, "algorithm": {"name": "maddpg"}})
    (run / ".hydra" / "config.yaml").write_text(config)
    if events:
        writer = SummaryWriter(str(run / "tensorboard"))
        for step in range(0, 600, 100):
            writer.add_scalar("train/episode_return", -100.0 + step / 10 + seed, step)
            writer.add_scalar("eval/success", min(1.0, step / 400), step)
        writer.close()
    return run


def _one_line_error(capsys, argv: list[str]) -> str:
    return one_line_error(capsys, main, argv)


def _warnings(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]


def _row(out: str) -> str:
    (row,) = [line for line in out.splitlines() if line.startswith("| free | maddpg |")]
    return row


# --------------------------------------------------------------------------- options
@pytest.mark.parametrize("value", ["-3", "0"])
def test_a_window_below_one_is_refused_naming_the_value(tmp_path, capsys, value):
    with pytest.raises(SystemExit) as stop:
        main([str(_run(tmp_path, "r")), "--out", str(tmp_path / "figs"), *QUICK, f"--window={value}"])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert err.strip().splitlines()[-1] == f"flock-report: error: argument --window: must be an integer >= 1, got {value!r}"
    assert not (tmp_path / "figs").exists()


@pytest.mark.parametrize("option", ["--eval-episodes", "--eval-seed"])
def test_a_negative_evaluation_option_is_refused_naming_the_value(tmp_path, capsys, option):
    with pytest.raises(SystemExit) as stop:
        main([str(_run(tmp_path, "r")), "--out", str(tmp_path / "figs"), f"{option}=-5"])
    assert stop.value.code == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        f"flock-report: error: argument {option}: must be an integer >= 0, got '-5'")


# --------------------------------------------------------------------------- runs
@pytest.mark.parametrize(("config", "reason"), [
    ("seed: [1, 2\nenv: {\n", "it is not valid YAML: expected ',' or ']', but got ':' at line 2, column 4"),
    ("", "it is empty"),
    ("- a list\n", "it holds a list, not a mapping"),
    ("seed: x\nenv: {scenario: free}\nalgorithm: {name: maddpg}\n", "its seed is missing or not an integer (seed: 'x')"),
    ("seed: 1\nalgorithm: {name: maddpg}\n", "its env.scenario is missing or not a name (env: None)"),
    ("seed: 1\nenv: {scenario: free}\nalgorithm: maddpg\n",
     "its algorithm.name is missing or not a name (algorithm: 'maddpg')"),
    (b"\xff\xfe not utf-8", "cannot read it: "),
])
def test_a_run_with_a_corrupt_config_is_skipped_with_a_warning_naming_it(tmp_path, capsys, caplog, config, reason):
    good = _run(tmp_path / "sweep", "good")
    bad = _run(tmp_path / "sweep", "bad", config="" if isinstance(config, bytes) else config)
    if isinstance(config, bytes):
        (bad / ".hydra" / "config.yaml").write_bytes(config)
    with caplog.at_level(logging.WARNING):
        main([str(tmp_path / "sweep"), "--out", str(tmp_path / "figs"), *QUICK])
    (warning,) = _warnings(caplog)
    assert warning.startswith(f"skipped the run {bad}: {bad / '.hydra' / 'config.yaml'}: {reason}")
    assert "| free | maddpg | 1 |" in capsys.readouterr().out and good.is_dir()
    assert (tmp_path / "figs" / "learning_curves_free.png").is_file()


def test_a_run_found_under_two_given_paths_counts_once(tmp_path, capsys):
    run = _run(tmp_path / "sweep", "seed0")
    _run(tmp_path / "sweep", "seed1", seed=1)
    main([str(tmp_path / "sweep"), str(run), str(run), "--out", str(tmp_path / "figs"), *QUICK])
    assert _row(capsys.readouterr().out).startswith("| free | maddpg | 2 |")


def test_a_run_without_event_files_is_named_in_a_warning(tmp_path, capsys, caplog):
    _run(tmp_path / "sweep", "seed0")
    empty = _run(tmp_path / "sweep", "seed1", seed=1, events=False)
    with caplog.at_level(logging.WARNING):
        main([str(tmp_path / "sweep"), "--out", str(tmp_path / "figs"), *QUICK])
    assert _warnings(caplog) == [
        f"{empty} has no scalars in {empty / 'tensorboard'} (no or unreadable event files): its curves and table "
        "row are empty but for a fresh evaluation"]
    assert (tmp_path / "figs" / "learning_curves_free.png").is_file()


def test_a_run_whose_env_config_does_not_build_keeps_its_own_evaluation(tmp_path, capsys, caplog):
    config = yaml.safe_dump({"seed": 0, "env": {"scenario": "free", "n_robots": "three"}, "algorithm": {"name": "maddpg"}})
    run = _run(tmp_path, "r", config=config)
    with caplog.at_level(logging.WARNING):
        main([str(run), "--out", str(tmp_path / "figs"), "--eval-episodes", "2"])
    assert _warnings(caplog) == [f"{run}: its env config does not build (env.n_robots must be an int >= 1, got "
                                 "'three'); using its last in-training evaluation"]
    assert _row(capsys.readouterr().out).startswith("| free | maddpg | 1 |")


@pytest.mark.parametrize("position", ["alone", "among others"])
def test_a_path_that_does_not_exist_is_one_line(tmp_path, capsys, position):
    typo = tmp_path / "swep"
    paths = [str(typo)] if position == "alone" else [str(_run(tmp_path, "r")), str(typo)]
    line = _one_line_error(capsys, [*paths, "--out", str(tmp_path / "figs"), *QUICK])
    assert line == f"error: {str(typo)!r} does not exist"
    assert not (tmp_path / "figs").exists()


def test_a_file_as_path_is_one_line(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("")
    line = _one_line_error(capsys, [str(tmp_path / "notes.txt"), "--out", str(tmp_path / "figs"), *QUICK])
    assert line == f"error: {str(tmp_path / 'notes.txt')!r} is not a directory"


def test_a_directory_without_runs_is_one_line(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    line = _one_line_error(capsys, [str(tmp_path / "empty"), "--out", str(tmp_path / "figs"), *QUICK])
    assert line == f"error: no runs (directories with .hydra/config.yaml and tensorboard/) under {str(tmp_path / 'empty')!r}"


# --------------------------------------------------------------------------- outputs
def test_out_on_a_file_is_one_line_and_keeps_the_file(tmp_path, capsys):
    target = tmp_path / "figures"
    target.write_text("not a directory")
    line = _one_line_error(capsys, [str(_run(tmp_path, "r")), "--out", str(target), *QUICK])
    assert line == f"error: --out {str(target)!r} is a file, not a directory"
    assert target.read_text() == "not a directory"


def test_out_below_a_file_is_one_line(tmp_path, capsys):
    (tmp_path / "a_file").write_text("")
    out = tmp_path / "a_file" / "figures"
    line = _one_line_error(capsys, [str(_run(tmp_path, "r")), "--out", str(out), *QUICK])
    assert line == f"error: --out {str(out)!r} is below {str(tmp_path / 'a_file')!r}, which is a file, not a directory"


def test_table_on_a_directory_or_below_a_file_is_one_line_before_any_figure(tmp_path, capsys):
    run = _run(tmp_path, "r")
    (tmp_path / "a_file").write_text("")
    line = _one_line_error(capsys, [str(run), "--out", str(tmp_path / "figs"), "--table", str(tmp_path), *QUICK])
    assert line == f"error: --table {str(tmp_path)!r} is a directory, not a file"
    table = tmp_path / "a_file" / "results.md"
    line = _one_line_error(capsys, [str(run), "--out", str(tmp_path / "figs"), "--table", str(table), *QUICK])
    assert line == f"error: --table {str(table)!r} is below {str(tmp_path / 'a_file')!r}, which is a file, not a directory"
    assert not (tmp_path / "figs").exists()


def _full_disk_for(monkeypatch, suffix: str) -> None:
    real = files._open_temporary
    monkeypatch.setattr(files, "_open_temporary",
                        lambda path: open("/dev/full", "wb") if str(path).endswith(suffix) else real(path))


def test_a_full_disk_for_a_figure_is_one_line_and_keeps_the_earlier_one(tmp_path, capsys, monkeypatch):
    run, figs = _run(tmp_path, "r"), tmp_path / "figs"
    main([str(run), "--out", str(figs), *QUICK])
    earlier = (figs / "learning_curves_free.png").read_bytes()
    capsys.readouterr()
    _full_disk_for(monkeypatch, ".png.tmp")
    line = _one_line_error(capsys, [str(run), "--out", str(figs), *QUICK, "--window", "3"])
    assert line.startswith(f"error: cannot write figure {str(figs / 'learning_curves_free.png')!r}: no space left on "
                           "the device (about ")
    assert (figs / "learning_curves_free.png").read_bytes() == earlier
    assert sorted(p.name for p in figs.iterdir()) == ["learning_curves_free.png", "learning_curves_free.svg"]


def test_a_full_disk_for_a_first_figure_leaves_no_empty_image(tmp_path, capsys, monkeypatch):
    _full_disk_for(monkeypatch, ".png.tmp")
    _one_line_error(capsys, [str(_run(tmp_path, "r")), "--out", str(tmp_path / "figs"), *QUICK])
    assert list((tmp_path / "figs").iterdir()) == []


def test_a_full_disk_for_the_table_is_one_line_and_keeps_the_earlier_one(tmp_path, capsys, monkeypatch):
    table = tmp_path / "results.md"
    table.write_text("| the table of last week |\n")
    _full_disk_for(monkeypatch, ".md.tmp")
    line = _one_line_error(capsys, [str(_run(tmp_path, "r")), "--out", str(tmp_path / "figs"), "--table", str(table),
                                    *QUICK])
    assert line.startswith(f"error: cannot write table {str(table)!r}: no space left on the device")
    assert table.read_text() == "| the table of last week |\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["figs", "r", "results.md"]


# --------------------------------------------------------------------------- the console script
@pytest.mark.integration
def test_the_command_shows_a_skipped_run_on_stderr(tmp_path):
    _run(tmp_path / "sweep", "good")
    bad = _run(tmp_path / "sweep", "bad", config="seed: [1\n")
    proc = run_cli("flock_torchrl.report", str(tmp_path / "sweep"), "--out", str(tmp_path / "figs"), *QUICK)
    assert f"warning: skipped the run {bad}: {bad / '.hydra' / 'config.yaml'}: it is not valid YAML" in proc.stderr
    assert "Traceback" not in proc.stderr and "| free | maddpg | 1 |" in proc.stdout

"""flock-export on bad inputs: one line on stderr and exit status 2, never a traceback, and nothing on disk written
over or half-written; a candidate it cannot use among several is skipped with a warning naming it."""
import logging
import shutil
from pathlib import Path

import pytest
import torch

import flock_torchrl.evaluation as evaluation
import flock_torchrl.files as files
from flock_torchrl.evaluation import resolve_checkpoint
from flock_torchrl.export import main
from flock_torchrl import checkpoint
from flock_torchrl.checkpoint import load_checkpoint, save_checkpoint
from tests.helpers import one_line_error, run_cli

SHIPPED = resolve_checkpoint("pretrained:free_maddpg")
OTHER = resolve_checkpoint("pretrained:free_per_maddpg")


def _training_run(root: Path, name: str = "run") -> Path:
    """A run directory as flock-train leaves it: .hydra/ and checkpoints/{best,last}.pt holding optimizer state."""
    run = root / name
    (run / ".hydra").mkdir(parents=True)
    (run / ".hydra" / "config.yaml").write_text("seed: 0\n")
    payload = load_checkpoint(SHIPPED)
    payload["optimizers"] = {"actor": {"step": torch.tensor(7)}}
    for stem in ("best", "last"):
        save_checkpoint(payload, run / "checkpoints" / f"{stem}.pt")
    return run


def _one_line_error(capsys, argv: list[str]) -> str:
    return one_line_error(capsys, main, argv)


def _argparse_error(capsys, argv: list[str]) -> str:
    with pytest.raises(SystemExit) as stop:
        main(argv)
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err.strip().splitlines()[-1]


@pytest.fixture
def fake_validation(monkeypatch):
    """Validation episodes replaced by a return per checkpoint file name (the files are still loaded, so that an
    unreadable one fails as it would); returns the list of paths evaluated."""
    evaluated = []

    def evaluate_checkpoint(path, episodes, seed, *args, **kwargs):
        load_checkpoint(path)
        evaluated.append(Path(path))
        return {"episode_return": -float(len(Path(path).name))}

    monkeypatch.setattr(evaluation, "evaluate_checkpoint", evaluate_checkpoint)
    return evaluated


# --------------------------------------------------------------------------- what the destination may be
def test_exporting_a_checkpoint_onto_itself_is_refused_and_keeps_the_resume(tmp_path, capsys):
    last = _training_run(tmp_path) / "checkpoints" / "last.pt"
    before = last.read_bytes()
    line = _one_line_error(capsys, [str(last), str(last)])
    assert line == f"error: destination {str(last)!r} is the source {str(last)!r}; export to another file"
    assert last.read_bytes() == before and load_checkpoint(last)["optimizers"] is not None


def test_a_file_in_a_runs_checkpoints_folder_is_refused(tmp_path, capsys):
    last = _training_run(tmp_path) / "checkpoints" / "last.pt"
    before = last.read_bytes()
    line = _one_line_error(capsys, [str(SHIPPED), str(last)])
    assert f"destination {str(last)!r} is in the checkpoints/ folder of a run" in line
    new_file = last.with_name("slim.pt")  # nor a new file there: the folder belongs to flock-train
    assert "checkpoints/ folder of a run" in _one_line_error(capsys, [str(SHIPPED), str(new_file)])
    assert last.read_bytes() == before and not new_file.exists()


def test_a_training_checkpoint_outside_a_run_is_refused(tmp_path, capsys):
    kept = tmp_path / "kept" / "resume_me.pt"
    kept.parent.mkdir()
    shutil.copy(_training_run(tmp_path) / "checkpoints" / "last.pt", kept)
    before = kept.read_bytes()
    line = _one_line_error(capsys, [str(SHIPPED), str(kept)])
    assert line.startswith(f"error: destination {str(kept)!r} is a training checkpoint")
    assert kept.read_bytes() == before


def test_an_earlier_exported_policy_is_replaced(tmp_path, capsys):
    """Re-shipping: a slim policy and its YAML are what a destination may be."""
    shipped = tmp_path / "ship" / "policy.pt"
    main([str(SHIPPED), str(shipped)])
    main([str(OTHER), str(shipped), "--command", "flock-train seed=9"])
    now, other = load_checkpoint(shipped)["loss"], load_checkpoint(OTHER)["loss"]
    assert now.keys() == other.keys() and all(torch.equal(now[key], other[key]) for key in now)
    assert "# command: flock-train seed=9" in shipped.with_suffix(".yaml").read_text()
    assert sorted(p.name for p in shipped.parent.iterdir()) == ["policy.pt", "policy.yaml"]


@pytest.mark.parametrize("content", [b"my notes, not a policy\n", b""])
def test_an_existing_file_that_is_not_a_policy_is_refused(tmp_path, capsys, content):
    other = tmp_path / "model.pt"
    other.write_bytes(content)
    line = _one_line_error(capsys, [str(SHIPPED), str(other)])
    assert line.startswith(f"error: destination {str(other)!r} exists and is not a readable flock_torchrl policy")
    assert other.read_bytes() == content


def test_a_foreign_yaml_next_to_the_destination_is_refused(tmp_path, capsys):
    config = tmp_path / "free.yaml"
    config.write_text("scenario: free\n")  # e.g. a Hydra config group file
    line = _one_line_error(capsys, [str(SHIPPED), str(tmp_path / "free.pt")])
    assert f"{str(config)!r} exists and is not the training config of an exported policy" in line
    assert config.read_text() == "scenario: free\n" and not (tmp_path / "free.pt").exists()


@pytest.mark.parametrize("name", ["policy.yaml", "policy", "policy.pth"])
def test_a_destination_not_ending_in_pt_is_refused(tmp_path, capsys, name):
    """policy.yaml would have been written twice over: the weights, then the YAML on top of them."""
    line = _one_line_error(capsys, [str(SHIPPED), str(tmp_path / name)])
    assert line == (f"error: destination {str(tmp_path / name)!r} must end in .pt (its training config is written "
                    "next to it as .yaml)")
    assert list(tmp_path.iterdir()) == []


def test_a_shipped_policy_name_as_destination_is_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    line = _one_line_error(capsys, [str(SHIPPED), "pretrained:free_maddpg.pt"])
    assert line == ("error: destination 'pretrained:free_maddpg.pt' is a shipped policy's name, not a file; give its "
                    "path, e.g. 'flock_torchrl/pretrained/free_maddpg.pt'")
    assert list(tmp_path.iterdir()) == []  # not a file named 'pretrained:free_maddpg.pt'


def test_a_directory_as_destination_is_one_line(tmp_path, capsys):
    """As when the destination was forgotten and the last run directory taken for it."""
    run = _training_run(tmp_path)
    line = _one_line_error(capsys, [str(SHIPPED), str(run)])
    assert line == (f"error: destination {str(run)!r} is a directory; give the file to write, e.g. "
                    f"{str(run / 'policy.pt')!r}")


def test_a_destination_below_a_file_is_one_line(tmp_path, capsys):
    (tmp_path / "a_file").write_text("")
    line = _one_line_error(capsys, [str(SHIPPED), str(tmp_path / "a_file" / "policy.pt")])
    assert line == (f"error: destination {str(tmp_path / 'a_file' / 'policy.pt')!r} is below "
                    f"{str(tmp_path / 'a_file')!r}, which is a file, not a directory")


# --------------------------------------------------------------------------- sources
def test_an_unreadable_candidate_is_skipped_with_a_warning_naming_it(tmp_path, capsys, caplog, fake_validation):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"garbage")
    with caplog.at_level(logging.WARNING):
        main([str(SHIPPED), str(bad), str(OTHER), str(tmp_path / "out.pt"), "--episodes", "2"])
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and warnings[0].startswith(f"skipped {bad}: checkpoint {str(bad)!r} is corrupt")
    assert fake_validation == [SHIPPED, OTHER]
    out = capsys.readouterr().out
    assert f"* {-len(SHIPPED.name):9.2f}  {SHIPPED}" in out and str(bad) not in out
    assert load_checkpoint(tmp_path / "out.pt")["counters"] == load_checkpoint(SHIPPED)["counters"]


def test_a_damaged_candidate_is_skipped_with_a_warning(tmp_path, caplog, fake_validation):
    damaged = tmp_path / "damaged.pt"
    payload = torch.load(SHIPPED, weights_only=True)
    next(iter(payload["loss"].values())).add_(1.0)  # its checksum no longer matches
    torch.save(payload, damaged)
    with caplog.at_level(logging.WARNING):
        main([str(damaged), str(SHIPPED), str(tmp_path / "out.pt"), "--episodes", "2"])
    assert any(f"checkpoint {str(damaged)!r} is damaged" in r.getMessage() for r in caplog.records)
    assert fake_validation == [SHIPPED]


def test_no_readable_candidate_is_one_line_naming_each(tmp_path, capsys, fake_validation):
    bad, empty = tmp_path / "bad.pt", tmp_path / "empty.pt"
    bad.write_bytes(b"garbage")
    empty.write_bytes(b"")
    line = _one_line_error(capsys, [str(bad), str(empty), str(tmp_path / "out.pt"), "--episodes", "2"])
    assert line.startswith("error: none of the 2 candidates could be evaluated: ")
    assert f"{bad}: checkpoint {str(bad)!r} is corrupt" in line and f"{empty}: checkpoint" in line
    assert not (tmp_path / "out.pt").exists()


def test_a_single_unreadable_source_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"garbage")
    line = _one_line_error(capsys, [str(bad), str(tmp_path / "out.pt")])
    assert line.startswith(f"error: checkpoint {str(bad)!r} is corrupt or not a torch file: ")
    assert not (tmp_path / "out.pt").exists()


def test_a_directory_that_is_not_a_run_alone_is_one_line(tmp_path, capsys):
    (tmp_path / "notes").mkdir()
    line = _one_line_error(capsys, [str(tmp_path / "notes"), str(tmp_path / "out.pt")])
    assert line == (f"error: {str(tmp_path / 'notes')!r} is not a run directory with checkpoints (no "
                    f"{str(tmp_path / 'notes' / 'checkpoints' / 'best.pt')!r} or last.pt)")


def test_a_directory_that_is_not_a_run_among_others_is_skipped(tmp_path, caplog, fake_validation):
    (tmp_path / "notes").mkdir()
    run = _training_run(tmp_path)
    with caplog.at_level(logging.WARNING):
        main([str(tmp_path / "notes"), str(run), str(SHIPPED), str(tmp_path / "out.pt"), "--episodes", "2"])
    assert [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING] == [
        f"skipped: {str(tmp_path / 'notes')!r} is not a run directory with checkpoints (no "
        f"{str(tmp_path / 'notes' / 'checkpoints' / 'best.pt')!r} or last.pt)"]
    assert fake_validation == [run / "checkpoints" / "best.pt", SHIPPED]


def test_an_empty_run_with_every_checkpoint_is_one_line(tmp_path, capsys):
    (tmp_path / "run" / "checkpoints").mkdir(parents=True)
    line = _one_line_error(capsys, [str(tmp_path / "run"), str(tmp_path / "out.pt"), "--every-checkpoint"])
    assert line == (f"error: {str(tmp_path / 'run')!r} is not a run directory with checkpoints (no "
                    f"{str(tmp_path / 'run' / 'checkpoints' / '*.pt')!r})")


@pytest.mark.parametrize("position", ["alone", "among others"])
def test_a_source_that_does_not_exist_is_one_line(tmp_path, capsys, fake_validation, position):
    missing = tmp_path / "typo.pt"
    sources = [str(missing)] if position == "alone" else [str(SHIPPED), str(missing), str(OTHER)]
    line = _one_line_error(capsys, [*sources, str(tmp_path / "out.pt")])
    assert line == f"error: source {str(missing)!r} does not exist"
    assert fake_validation == []  # told before any validation episode


def test_an_unknown_shipped_policy_is_one_line_naming_those_shipped(tmp_path, capsys):
    line = _one_line_error(capsys, ["pretrained:nope", str(tmp_path / "out.pt")])
    assert line.startswith("error: source 'pretrained:nope': no shipped policy 'nope'; available: [")
    assert "'free_maddpg'" in line


def test_a_shipped_policy_is_a_source(tmp_path):
    main(["pretrained:free_maddpg", str(tmp_path / "free.pt")])
    assert load_checkpoint(tmp_path / "free.pt")["counters"] == load_checkpoint(SHIPPED)["counters"]


def test_a_source_given_twice_is_one_candidate(tmp_path, capsys, fake_validation):
    main([str(SHIPPED), str(SHIPPED), str(tmp_path / "out.pt")])
    assert fake_validation == []  # nothing to choose between
    assert capsys.readouterr().out.startswith(f"wrote {tmp_path / 'out.pt'} from {SHIPPED}")


# --------------------------------------------------------------------------- options
@pytest.mark.parametrize("value", ["0", "-3", "two"])
def test_episodes_below_one_are_refused_naming_the_value(tmp_path, capsys, value):
    line = _argparse_error(capsys, [str(SHIPPED), str(OTHER), str(tmp_path / "out.pt"), f"--episodes={value}"])
    assert line == f"flock-export: error: argument --episodes: must be an integer >= 1, got {value!r}"


def test_a_negative_seed_is_refused_naming_the_value(tmp_path, capsys):
    line = _argparse_error(capsys, [str(SHIPPED), str(OTHER), str(tmp_path / "out.pt"), "--seed=-1"])
    assert line == "flock-export: error: argument --seed: must be an integer >= 0, got '-1'"


def test_an_empty_command_is_refused(tmp_path, capsys):
    line = _argparse_error(capsys, [str(SHIPPED), str(tmp_path / "out.pt"), "--command", " "])
    assert line.startswith("flock-export: error: argument --command: the command must not be empty")
    assert not (tmp_path / "out.pt").exists()


# --------------------------------------------------------------------------- a full disk
def _full_disk_for(monkeypatch, suffix: str) -> None:
    """Writes of temporary files ending in ``suffix`` go to /dev/full (a real ENOSPC when flushed)."""
    real = files._open_temporary
    monkeypatch.setattr(files, "_open_temporary",
                        lambda path: open("/dev/full", "wb") if str(path).endswith(suffix) else real(path))


@pytest.mark.parametrize("failing", [".pt.tmp", ".yaml.tmp"])
def test_a_full_disk_is_one_line_and_keeps_the_earlier_export(tmp_path, capsys, monkeypatch, failing):
    out = tmp_path / "ship" / "policy.pt"
    main([str(SHIPPED), str(out), "--command", "flock-train seed=1"])
    capsys.readouterr()
    weights, config = out.read_bytes(), out.with_suffix(".yaml").read_text()
    _full_disk_for(monkeypatch, failing)
    line = _one_line_error(capsys, [str(OTHER), str(out), "--command", "flock-train seed=2"])
    what = "checkpoint" if failing == ".pt.tmp" else "training config"
    written = out if failing == ".pt.tmp" else out.with_suffix(".yaml")
    assert line.startswith(f"error: cannot write {what} {str(written)!r}: no space left on the device (about ")
    assert "needed" in line and "free" in line
    assert out.read_bytes() == weights and out.with_suffix(".yaml").read_text() == config
    assert sorted(p.name for p in out.parent.iterdir()) == ["policy.pt", "policy.yaml"]


def test_a_full_disk_of_a_first_export_leaves_nothing(tmp_path, capsys, monkeypatch):
    _full_disk_for(monkeypatch, ".yaml.tmp")
    _one_line_error(capsys, [str(SHIPPED), str(tmp_path / "policy.pt")])
    assert list(tmp_path.iterdir()) == []  # no weights without their YAML


def test_torchs_zip_writer_failure_is_one_line(tmp_path, capsys, monkeypatch):
    def full_disk(obj, handle):
        handle.write(b"PK\x03\x04 half a policy")
        raise RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos 64 vs 0")

    monkeypatch.setattr(checkpoint.torch, "save", full_disk)
    line = _one_line_error(capsys, [str(SHIPPED), str(tmp_path / "policy.pt")])
    assert line.startswith(f"error: cannot write checkpoint {str(tmp_path / 'policy.pt')!r}: no space left")
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- the console script
@pytest.mark.integration
def test_the_command_shows_a_skipped_source_on_stderr(tmp_path):
    (tmp_path / "notes").mkdir()
    proc = run_cli("flock_torchrl.export", str(tmp_path / "notes"), "pretrained:free_maddpg", str(tmp_path / "o.pt"))
    assert f"warning: skipped: {str(tmp_path / 'notes')!r} is not a run directory" in proc.stderr
    assert "Traceback" not in proc.stderr and (tmp_path / "o.pt").is_file()

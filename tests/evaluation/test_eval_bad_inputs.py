"""flock-eval checks its output directory before evaluating, and refuses a missing checkpoint clearly."""
import pytest

import flock_torchrl.evaluate as evaluate_module

from tests.helpers import run_cli


def test_an_unwritable_output_dir_fails_before_evaluating(compose_config, tmp_path, monkeypatch):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    out_dir = blocker / "eval"  # below a regular file: cannot be created, whoever runs the test

    def must_not_run(*args, **kwargs):
        raise AssertionError("evaluated although the output directory is not writable")

    monkeypatch.setattr(evaluate_module, "load_checkpoint", must_not_run)
    monkeypatch.setattr(evaluate_module, "fly_checkpoint", must_not_run)
    task = ["checkpoint=pretrained:free_maddpg", f"eval.output_dir={out_dir}"]
    with pytest.raises(ValueError) as info:
        evaluate_module.run(compose_config(*task), overrides=task)
    assert str(info.value).startswith(f"config key eval.output_dir='{out_dir}' is not a writable directory")


@pytest.mark.integration
def test_flock_eval_with_an_unwritable_output_dir_exits_with_the_reason(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    proc = run_cli("flock_torchrl.evaluate", "checkpoint=pretrained:free_maddpg", f"eval.output_dir={blocker / 'x'}",
                   "eval.episodes=2", "eval.num_envs=2", f"hydra.run.dir={tmp_path / 'run'}", check=False)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert f"eval.output_dir='{blocker / 'x'}' is not a writable directory" in proc.stderr


def test_maddpg_without_a_checkpoint_is_refused(compose_config, tmp_path):
    task = [f"eval.output_dir={tmp_path}"]
    with pytest.raises(ValueError, match="policy=maddpg needs checkpoint=PATH"):
        evaluate_module.run(compose_config(*task), overrides=task)


@pytest.mark.parametrize("baseline", ["olfati_saber", "random"])
def test_a_baseline_with_a_checkpoint_is_refused_naming_both(compose_config, tmp_path, baseline):
    task = [f"policy={baseline}", "checkpoint=pretrained:static_per_maddpg", f"eval.output_dir={tmp_path}"]
    with pytest.raises(ValueError) as error:
        evaluate_module.run(compose_config(*task), overrides=task)
    message = str(error.value)
    assert message.startswith(f"policy={baseline} evaluates the {baseline} baseline and takes no checkpoint")
    assert "checkpoint=pretrained:static_per_maddpg" in message
    assert list(tmp_path.iterdir()) == []


def test_a_full_disk_leaves_no_empty_figure_or_metrics(compose_config, tmp_path, monkeypatch):
    from flock_torchrl import files
    from flock_torchrl.files import WriteFailedError

    monkeypatch.setattr(files, "_open_temporary", lambda tmp: open("/dev/full", "wb"))  # noqa: SIM115
    task = ["policy=olfati_saber", "env=free", "eval.episodes=2", "eval.num_envs=2", f"eval.output_dir={tmp_path}"]
    with pytest.raises(WriteFailedError, match=r"cannot write figure '.*trajectory.png': no space left on the device"):
        evaluate_module.run(compose_config(*task), overrides=task)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.integration
def test_a_hydra_run_dir_under_a_file_is_one_line(tmp_path):
    (tmp_path / "file").write_text("")
    run_dir = tmp_path / "file" / "run"
    proc = run_cli("flock_torchrl.evaluate", "policy=olfati_saber", "eval.episodes=2", f"hydra.run.dir={run_dir}",
                   check=False)
    assert proc.returncode == 2 and proc.stderr.strip().splitlines() == [
        f"error: cannot create run directory {str(run_dir)!r} (hydra.run.dir): Not a directory"]

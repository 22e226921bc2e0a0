"""flock-export writes the training config next to the weights, under a header that keeps the `# command:` line
of the source's YAML, or the one given with --command."""
import shutil

import pytest

from flock_torchrl.evaluation import resolve_checkpoint
from flock_torchrl.export import main

SOURCE = resolve_checkpoint("pretrained:free_per_maddpg")


def _header(path):
    return [line for line in path.with_suffix(".yaml").read_text().splitlines() if line.startswith("# ")]


def test_export_keeps_the_command_line_of_the_source_yaml(tmp_path):
    recorded = SOURCE.with_suffix(".yaml").read_text().splitlines()[1]
    assert recorded.startswith("# command: flock-train ")
    main([str(SOURCE), str(tmp_path / "copy.pt")])
    assert _header(tmp_path / "copy.pt") == ["# training config of copy.pt; trained for 18000 episodes", recorded]


def test_export_writes_the_command_it_is_given(tmp_path):
    main([str(SOURCE), str(tmp_path / "copy.pt"), "--command", "flock-train env=free seed=7"])
    assert _header(tmp_path / "copy.pt")[1] == "# command: flock-train env=free seed=7"


def test_export_of_a_checkpoint_without_a_yaml_writes_no_command_line(tmp_path):
    bare = tmp_path / "bare.pt"
    shutil.copy(SOURCE, bare)
    main([str(bare), str(tmp_path / "copy.pt")])
    assert [line.split(";")[0] for line in _header(tmp_path / "copy.pt")] == ["# training config of copy.pt"]


def test_a_command_of_several_lines_is_refused_naming_it(tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        main([str(SOURCE), str(tmp_path / "copy.pt"), "--command", "flock-train\nseed=1"])
    assert info.value.code == 2
    assert "the command must be one line, got 'flock-train\\nseed=1'" in capsys.readouterr().err
    assert not (tmp_path / "copy.pt").exists()

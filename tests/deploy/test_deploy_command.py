"""flock-export CHECKPOINT OUT.onnx / OUT.pt2: what it writes, and one line for each input it refuses."""
import onnx
import pytest
import torch

from flock_torchrl.export import main
from tests.helpers import one_line_error


def test_the_onnx_file_has_the_documented_interface(tmp_path, capsys):
    main(["pretrained:free_per_maddpg", str(tmp_path / "flock.onnx")])
    assert "wrote" in capsys.readouterr().out
    model = onnx.load(str(tmp_path / "flock.onnx"))
    (given,), (taken,) = model.graph.input, model.graph.output
    assert (given.name, taken.name) == ("observation", "action")
    dims = [d.dim_param or d.dim_value for d in given.type.tensor_type.shape.dim]
    assert isinstance(dims[0], str) and dims[1:] == [3, 6 + 4 * 2]  # a dynamic batch, 3 robots, free: no obstacles
    assert given.type.tensor_type.elem_type == onnx.TensorProto.FLOAT


def test_robot_i_alone_as_a_pt2_program(tmp_path):
    main(["pretrained:free_per_maddpg", str(tmp_path / "robot2.pt2"), "--robot", "2"])
    program = torch.export.load(str(tmp_path / "robot2.pt2")).module()
    assert tuple(program(torch.zeros(7, 14)).shape) == (7, 2)


@pytest.mark.parametrize("argv, named", [
    (["olfati_saber", "{d}/x.onnx"], "'olfati_saber' is a baseline controller"),
    (["pretrained:free_maddpg", "{d}/x.onnx", "--robot", "3"], "--robot 3 is not a robot of this 3-robot policy"),
    (["pretrained:free_maddpg", "{d}/x.onnx", "--opset", "99"], "--opset 99 is not one the installed exporter"),
    (["pretrained:free_maddpg", "{d}/x.bin"], "cannot tell the format"),
    (["pretrained:free_maddpg", "pretrained:free_per_maddpg", "{d}/x.onnx"], "takes one checkpoint, got 2"),
    (["pretrained:no_such_policy", "{d}/x.onnx"], "no_such_policy"),
])
def test_bad_input_is_one_line_naming_it(tmp_path, capsys, argv, named):
    argv = [a.format(d=tmp_path) for a in argv]
    if argv[-1].endswith(".bin"):
        argv.insert(1, "--robot=0")  # a deploy option: the destination is a deployment file of unknown format
    line = one_line_error(capsys, main, argv)
    assert named in line, line
    assert not list(tmp_path.iterdir())  # nothing written


def test_an_existing_file_is_kept_unless_forced(tmp_path, capsys):
    out = tmp_path / "flock.onnx"
    out.write_bytes(b"earlier")
    line = one_line_error(capsys, main, ["pretrained:free_maddpg", str(out)])
    assert "exists; pass --force" in line and out.read_bytes() == b"earlier"
    main(["pretrained:free_maddpg", str(out), "--force"])
    onnx.checker.check_model(str(out))

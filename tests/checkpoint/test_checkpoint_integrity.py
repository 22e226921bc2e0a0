"""Checkpoints carry a digest of their payload: a damaged copy is refused naming the file, never flown."""
import logging
import shutil
import zipfile

import pytest
import torch

from flock_torchrl import files
from flock_torchrl.evaluation import resolve_checkpoint
from flock_torchrl.checkpoint import CHECKSUM_KEY, CheckpointError, load_checkpoint, save_checkpoint
from tests.helpers import REPO, run_cli

SHIPPED = sorted(p.stem for p in (REPO / "flock_torchrl" / "pretrained").glob("*.pt"))


def rot_one_bit(path):
    """Flips one bit in the middle of the largest tensor record of a torch zip file (its bytes, not its index)."""
    with zipfile.ZipFile(path) as archive:
        tensors = [info for info in archive.infolist() if "/data/" in info.filename]
        record = max(tensors, key=lambda info: info.file_size)
    data = bytearray(path.read_bytes())
    name_length = int.from_bytes(data[record.header_offset + 26: record.header_offset + 28], "little")
    extra_length = int.from_bytes(data[record.header_offset + 28: record.header_offset + 30], "little")
    start = record.header_offset + 30 + name_length + extra_length
    data[start + record.file_size // 2] ^= 0x04
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_policy_carries_a_digest_that_matches(name, caplog):
    with caplog.at_level(logging.WARNING):
        payload = load_checkpoint(resolve_checkpoint(f"pretrained:{name}"))
    assert payload[CHECKSUM_KEY]["algorithm"] == "sha256" and len(payload[CHECKSUM_KEY]["digest"]) == 64
    assert "checksum" not in caplog.text


def test_a_bit_rotted_copy_of_a_shipped_policy_is_refused_naming_the_file(tmp_path):
    copy = tmp_path / "static_per_maddpg.pt"
    shutil.copy(resolve_checkpoint("pretrained:static_per_maddpg"), copy)
    rot_one_bit(copy)
    assert torch.load(copy, weights_only=True)["loss"]  # torch itself reads the damaged file without complaint
    with pytest.raises(CheckpointError, match=rf"checkpoint '{copy}' is damaged: its contents do not match"):
        load_checkpoint(copy)


def test_a_damaged_index_is_one_line_too(tmp_path):
    copy = tmp_path / "policy.pt"
    shutil.copy(resolve_checkpoint("pretrained:free_per_maddpg"), copy)
    data = bytearray(copy.read_bytes())
    with zipfile.ZipFile(copy) as archive:
        pickle_record = next(info for info in archive.infolist() if info.filename.endswith("data.pkl"))
    data[pickle_record.header_offset + 30 + len(pickle_record.filename) + pickle_record.file_size // 2] ^= 0xFF
    copy.write_bytes(bytes(data))
    with pytest.raises(CheckpointError) as error:
        load_checkpoint(copy)
    assert str(error.value).startswith(f"checkpoint {str(copy)!r} is ") and "\n" not in str(error.value)


def test_an_edited_payload_is_refused(tmp_path):
    path = save_checkpoint({"counters": {"episodes": 3}, "w": torch.ones(3)}, tmp_path / "a.pt")
    payload = torch.load(path, weights_only=True)
    payload["counters"]["episodes"] = 4
    torch.save(payload, path)
    with pytest.raises(CheckpointError, match="is damaged"):
        load_checkpoint(path)


def test_a_checkpoint_from_before_digests_loads_with_a_warning(tmp_path, caplog):
    path = tmp_path / "old.pt"
    torch.save({"format": "flock_torchrl.checkpoint", "version": 2, "counters": {"episodes": 1}}, path)
    with caplog.at_level(logging.WARNING):
        assert load_checkpoint(path)["counters"] == {"episodes": 1}
    assert "carries no checksum" in caplog.text


def test_a_full_disk_names_the_space_needed_and_keeps_the_last_good_checkpoint(tmp_path, monkeypatch):
    path = tmp_path / "checkpoints" / "last.pt"
    save_checkpoint({"counters": {"episodes": 40}, "weights": torch.zeros(10)}, path)
    monkeypatch.setattr(files, "_open_temporary", lambda tmp: open("/dev/full", "wb"))  # noqa: SIM115
    with pytest.raises(CheckpointError) as error:
        save_checkpoint({"counters": {"episodes": 80}, "buffer": torch.zeros(250_000)}, path)
    message = str(error.value)
    assert message.startswith(f"cannot write checkpoint {str(path)!r}: no space left on the device (about 1.0 MB "
                              "needed, ")
    assert "\n" not in message
    monkeypatch.undo()
    assert sorted(p.name for p in path.parent.iterdir()) == ["last.pt"]
    assert load_checkpoint(path)["counters"]["episodes"] == 40


@pytest.mark.integration
def test_flock_eval_of_a_damaged_copy_is_one_line(tmp_path):
    copy = tmp_path / "policy.pt"
    shutil.copy(resolve_checkpoint("pretrained:free_per_maddpg"), copy)
    rot_one_bit(copy)
    proc = run_cli("flock_torchrl.evaluate", f"checkpoint={copy}", "eval.episodes=2", "eval.num_envs=2",
                   f"hydra.run.dir={tmp_path / 'eval'}", check=False)
    lines = [line for line in proc.stderr.strip().splitlines() if "[torchrl]" not in line]
    assert proc.returncode == 2 and lines == [f"error: checkpoint {str(copy)!r} is damaged: its contents do not "
                                              "match the checksum it was written with (bit rot, a truncated copy or "
                                              "an edit); use another copy"], proc.stderr[-2000:]
    assert not (tmp_path / "eval" / "metrics.json").exists()

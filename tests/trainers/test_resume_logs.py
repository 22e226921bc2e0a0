"""A resumed run's logs: what the interrupted process logged after its checkpoint's step is not read twice."""
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from flock_torchrl.trainers.run_logger import RunLogger

CHECKPOINT_STEP = 40  # the checkpoint is written right after the scalars of this step


def _interrupted_then_resumed(backend, run_dir):
    first = RunLogger(backend, run_dir)
    for step in (20, 40, 60, 80):  # 60 and 80 were logged after the checkpoint, then the process died
        first.log_scalars({"train/x": float(step), "eval/y": -float(step)}, step=step)
    first.flush()
    resumed = RunLogger(backend, run_dir, resume_step=CHECKPOINT_STEP)
    for step in (60, 80, 100):
        resumed.log_scalars({"train/x": step + 0.5}, step=step)
    resumed.close()
    first.close()


def test_tensorboard_purges_the_steps_after_the_checkpoint_exactly(tmp_path):
    _interrupted_then_resumed("tensorboard", tmp_path)
    events = EventAccumulator(str(tmp_path / "tensorboard"), size_guidance={"scalars": 0})
    events.Reload()
    assert [(e.step, e.value) for e in events.Scalars("train/x")] == [
        (20, 20.0), (40, 40.0), (60, 60.5), (80, 80.5), (100, 100.5)]
    assert [(e.step, e.value) for e in events.Scalars("eval/y")] == [(20, -20.0), (40, -40.0)]


def test_csv_drops_the_rows_after_the_checkpoint_exactly(tmp_path):
    _interrupted_then_resumed("csv", tmp_path)
    scalars = tmp_path / "csv" / "scalars"
    assert (scalars / "train" / "x.csv").read_text() == "20,20.0\n40,40.0\n60,60.5\n80,80.5\n100,100.5\n"
    assert (scalars / "eval" / "y.csv").read_text() == "20,-20.0\n40,-40.0\n"


def test_switching_backend_on_resume_still_purges_the_old_one(tmp_path):
    first = RunLogger("tensorboard", tmp_path)
    for step in (20, 40, 60):
        first.log_scalars({"train/x": float(step)}, step=step)
    first.close()
    RunLogger("csv", tmp_path, resume_step=CHECKPOINT_STEP).close()
    events = EventAccumulator(str(tmp_path / "tensorboard"), size_guidance={"scalars": 0})
    events.Reload()
    assert [e.step for e in events.Scalars("train/x")] == [20, 40]

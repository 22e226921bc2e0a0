"""A process that has the package's heavy imports done and forks one child per command line (``tests.helpers.run_cli``).

A command forked from it behaves as ``python -m module args`` in a fresh interpreter (its own process, file
descriptors, exit status, signal dispositions) without the ~5 s of importing torch, TorchRL and Hydra again. The
test processes themselves cannot be the parent: once autograd has run in a process, torch refuses autograd in its
forked children. This one never runs autograd.

Protocol, one JSON object per line: the test process writes ``{"module", "args", "env", "out", "err"}``; this
process answers ``{"pid": ...}`` at once and ``{"status": ...}`` (the exit code, as ``subprocess`` reports it) when
the child ends.
"""
import importlib
import importlib.util
import json
import logging
import os
import runpy
import signal
import sys
import traceback

PRELOAD = ("torch", "tensordict", "torchrl", "hydra", "omegaconf", "matplotlib", "tensorboard",
           "flock_torchrl.train", "flock_torchrl.evaluate", "flock_torchrl.export", "flock_torchrl.report")


def _run(request: dict) -> int:
    """The child: ``python -m module args`` with stdout / stderr into the given files."""
    code = 1
    try:
        for fd, path, mode in ((0, os.devnull, os.O_RDONLY), (1, request["out"], os.O_WRONLY),
                               (2, request["err"], os.O_WRONLY)):
            os.dup2(os.open(path, mode), fd)
        sys.stdin, sys.stdout, sys.stderr = (open(0, closefd=False), open(1, "w", closefd=False),
                                             open(2, "w", closefd=False))
        os.environ.clear()
        os.environ.update(request["env"])
        signal.signal(signal.SIGINT, signal.default_int_handler)
        module = request["module"]
        # as in a fresh `python -m`, the module runs as __main__ and is not (yet) in sys.modules under its name
        sys.modules.pop(module, None)
        sys.argv = [importlib.util.find_spec(module).origin, *request["args"]]
        try:
            runpy.run_module(module, run_name="__main__", alter_sys=True)
            code = 0
        except SystemExit as stop:
            if stop.code is None or isinstance(stop.code, int):
                code = stop.code or 0
            else:
                print(stop.code, file=sys.stderr)
        except BaseException:
            traceback.print_exc()
    finally:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except Exception:
                pass
    return code


def main() -> None:
    for name in PRELOAD:
        importlib.import_module(name)
    logging.getLogger().handlers.clear()
    answers = sys.stdout
    for line in sys.stdin:  # EOF when the test process ends
        request = json.loads(line)
        pid = os.fork()
        if pid == 0:
            # the interpreter's own shutdown (atexit, finalizers: multiprocessing's semaphores), as after `python -m`
            raise SystemExit(_run(request))
        answers.write(json.dumps({"pid": pid}) + "\n")
        answers.flush()
        _, status = os.waitpid(pid, 0)
        answers.write(json.dumps({"status": os.waitstatus_to_exitcode(status)}) + "\n")
        answers.flush()


if __name__ == "__main__":
    main()

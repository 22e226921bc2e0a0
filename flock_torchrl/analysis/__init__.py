"""Evaluation diagnostics of trained policies, each a module with a command line.

Run one as ``python -m flock_torchrl.analysis.<name> --help``:

* :mod:`~flock_torchrl.analysis.bar_report`: the quality bar of the shipped (or given) policies on the test episodes.
* :mod:`~flock_torchrl.analysis.baseline_metrics`: the Olfati-Saber and random baselines' metrics and figures.
* :mod:`~flock_torchrl.analysis.checkpoint_curves`: quality-bar metrics of a run's kept checkpoints over training.
* :mod:`~flock_torchrl.analysis.violation_timeline`: when in an episode collisions, contacts and broken chains happen.
* :mod:`~flock_torchrl.analysis.obstacle_contacts`: where robot-obstacle contacts happen.

:mod:`~flock_torchrl.analysis.episodes` holds what they share: policies named ``LABEL=CHECKPOINT`` on the same
episodes as the controller. Results go to ``benchmarks/results/`` or ``docs/figures/`` below the working directory
(run them from the repository root), or where ``--out`` says.
"""

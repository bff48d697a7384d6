"""Run infrastructure shared by every task: the control loop (:mod:`.loop`), run directories (:mod:`.rundir`),
``timeseries.csv`` (:mod:`.timeseries`), the crash-safe demonstration file and its journal (:mod:`.demo_file`),
PNG plots (:mod:`.plots`) and offscreen pictures and videos of runs (:mod:`.video`).

It sits between the backends and controllers below and :mod:`itech_arm.tasks` above: it knows how to run a
controller on a :class:`~itech_arm.robot.Robot` and how to write what happened, not what a task is.
"""

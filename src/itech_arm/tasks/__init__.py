"""Tasks: each composes the layers below (model, kinematics, dynamics, control, a backend) into one job that a
command runs, and writes a run directory through :mod:`itech_arm.run`.

Teaching (:mod:`.two_stage`, :mod:`.one_stage_teaching`, :mod:`.live_teaching`), the application stage
(:mod:`.apply`), impedance control (:mod:`.impedance_circle`), tracking (:mod:`.track`), the whole paper
(:mod:`.demo`), studies (:mod:`.studies`, :mod:`.collide`), identification (:mod:`.identify`), design analyses
(:mod:`.analyze`) and queries on the arm (:mod:`.arm_queries`).
"""

"""Tasks: each composes the layers below (model, kinematics, dynamics, control, a backend) into one job that a
command runs, and writes a run directory through :mod:`itech_arm.run`. Each is a frozen setup dataclass, checked
when made (:mod:`.ranges` holds the ranges several tasks share), and one function shaped
build -> run -> measure -> write.

Teaching (:mod:`.two_stage`, :mod:`.one_stage_teaching`, :mod:`.live_teaching`, all on the one session builder
:mod:`.teaching_session`; the demonstrations and the virtual operator in :mod:`.demonstrations` and
:mod:`.virtual_operator`), the application stage (:mod:`.apply`), impedance control (:mod:`.impedance_circle`),
tracking (:mod:`.track`), the whole paper (:mod:`.demo`), studies (:mod:`.studies`), collision detection
(:mod:`.collide`: the runs; :mod:`.collision_sessions`: what they run; :mod:`.collision_replay`: other thresholds
offline; :mod:`.collision_report`: files and plots), identification (:mod:`.identify`), design analyses
(:mod:`.analyze`) and queries on the arm (:mod:`.arm_queries`).
"""

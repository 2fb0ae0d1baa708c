"""The demos behind ``cdsp demo ...`` and the scripts in ``demos/``.

Each module has ``add_arguments(parser)``, ``run(args) -> exit code`` and ``main(argv)``:
``draw`` (the main job: Baxter writes a LASA shape), ``pour``, ``pick_and_place`` and
``insert_wire`` (pose primitives learned from recorded gripper poses). Each runs on any arm
of :mod:`robots.arms` (``--robot baxter|panda|ur5``, ``--arm right|left`` for Baxter), its task
moved into that arm's workspace (:meth:`robots.arm.Arm.task_pose`).
"""

#: Demo names, as the command line spells them.
DEMOS = ("draw", "pour", "pick_and_place", "insert_wire")

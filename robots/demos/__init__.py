"""The demos behind ``cdsp demo ...`` and the scripts in ``demos/``.

Each module has ``add_arguments(parser)``, ``run(args) -> exit code`` and ``main(argv)``:
``draw`` (the main job: Baxter writes a LASA shape), ``pour``, ``pick_and_place`` and
``insert_wire`` (pose primitives learned from recorded gripper poses).
"""

#: Demo names, as the command line spells them.
DEMOS = ("draw", "pour", "pick_and_place", "insert_wire")

"""World backends that live in qpservo itself (the simulator's live in ``sim``).

Each is registered as a ``qpservo.worlds`` entry point and opened by name through
:func:`qpservo.run.runner.open_world`; ``ur_rtde`` drives a real UR3e with two cameras.
"""

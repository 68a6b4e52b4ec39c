"""A real UR3e over RTDE (the ``ur_rtde`` package) with two OpenCV cameras.

Entry point ``qpservo.worlds:ur_rtde`` -> :func:`open_world`. Nothing here imports
``rtde_control`` / ``rtde_receive`` / ``rtde_io`` or opens a camera until a world is opened
for a run (``pip install 'qpservo[ur]'``); ``open_world(..., dry_run=True)`` connects to
nothing and only describes what a run would command (:mod:`.plan`).

* :mod:`.robot` -- :class:`URRobot`: ``Robot`` + ``ForceSensing`` over
  ``RTDEControlInterface`` / ``RTDEReceiveInterface``;
* :mod:`.cameras` -- :class:`StereoVideo`: two ``cv2.VideoCapture``, grabbed together;
* :mod:`.clock` -- :class:`WallClock`: paces the loop at the control rate in wall time;
* :mod:`.rig` -- the rough first camera guess from the task file;
* :mod:`.world` -- :class:`URWorld` and :func:`open_world`.

See docs/hardware.md for what has and has not been run on a real arm (nothing has).
"""

from qpservo.worlds.ur_rtde.world import URWorld, open_world

__all__ = ["URWorld", "open_world"]

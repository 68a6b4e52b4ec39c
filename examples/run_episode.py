"""Shows one simulated peg-in-hole episode through the public API: selection, relations,
adaptive servoing, insertion, and the report (MuJoCo, rendered offscreen).

    .venv/bin/python examples/run_episode.py [--size 320x240] [--out runs/example]
"""

import argparse

from qpservo import EpisodeOptions, Task, run_episode

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--task", default="tasks/cylinder.yaml")
ap.add_argument("--size", default="640x480", help="image size WxH")
ap.add_argument("--out", default="runs/example")
args = ap.parse_args()
w, h = (int(x) for x in args.size.split("x"))

task = Task.from_yaml(args.task)
options = EpisodeOptions(seed=3, trial=1, image_size=(w, h), video=False, progress=False)
report = run_episode(task, out_dir=args.out, options=options)
print(
    f"{task.name}: success {report['success']}, stop reason {report['stop_reason']!r}, "
    f"alignment error at the rim {report['align_error_mm']:.2f} mm, "
    f"report in {args.out}/report.json"
)

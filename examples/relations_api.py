"""Shows the Python API for phase constraints: declare a task's phases, compile their
relations into image-space rows, and check a state against them (no simulator)."""

import relations
from qpservo import ObjectSpec, Phase, Task

task = Task(
    name="example",
    description="Insert the green cylinder peg into the red fixture.",
    peg=ObjectSpec.peg("cylinder", 0.040),
    hole=ObjectSpec.hole("cylinder", 0.045, depth_m=0.045),
    params={"delta": 100, "lateral": 50},
    phases=[
        Phase.literal("approach", "|u_peg - u_hole| < lateral and v_peg < v_hole - delta"),
        Phase.literal("alignment", "u_peg = u_hole and v_peg = v_hole - 30"),
        Phase.literal("insertion", "|u_peg - u_hole| < 3"),
        Phase.release(),
    ],
)
approach = task.compile_phase("approach")
print(approach)  # the rows A s <= b, one set per view
state = {"u_peg": 300, "v_peg": 150, "u_hole": 320, "v_hole": 300}
print("approach holds at", state, "->", approach.holds(state))
print("residuals [px]:", approach.residuals(state).ineq)

# untrusted text (an LLM's reply) is parsed, never executed; a bad relation says where
try:
    relations.compile("u_peg < v_hole or v_peg > 10")
except relations.RelationError as exc:
    print(exc)

"""Running episodes: the loop, the runner that wires a world to it, reports, plots, benches."""

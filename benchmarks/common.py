"""Shared output of the benchmark scripts: the figures as one JSON line (the last stdout line),
optionally also written to a file."""

import json


def emit(figures: dict, json_out: str | None = None) -> dict:
    """Print ``figures`` as one JSON line; write the same line to ``json_out`` if given."""
    line = json.dumps(figures)
    if json_out:
        with open(json_out, "w") as f:
            f.write(line + "\n")
    print(line)
    return figures


def print_machine(quick: bool) -> tuple:
    """Print the JAX version, backend, CPU count and load average (with a warning when the
    machine is busy); returns the load averages."""
    import os
    import platform

    import jax

    load = os.getloadavg()
    print(f"jax {jax.__version__}, backend {jax.default_backend()}, {os.cpu_count()} CPUs "
          f"({platform.machine()}); quick={quick}; load average {load[0]:.2f}")
    if load[0] > 0.5 * (os.cpu_count() or 1):
        print("note: the machine is busy with other work; timings are best-of-N but may be low")
    return load

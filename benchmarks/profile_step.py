"""Where one flow step's time goes: a ``jax.profiler`` trace of the composed flow step, its
compiled kernels (XLA fusions) summed by the operation they come from.

    python benchmarks/profile_step.py [--case drum|mixer] [--steps N] [--top K] [--json-out FILE]

It prints figures and asserts nothing about them. The case is ``benchmarks/padding.py``'s: the
2 mm drum (2D) or B4's high-shear mixer (3D), float32, ``("mechanics", "convection")``, compiled
once and run ``N`` steps (default 4) under the profiler after a warm-up call. Each kernel of
the trace is mapped to the ``op_name`` XLA keeps in the compiled module's metadata (the
``jax.named_call`` path, e.g. ``apply_contact/_normals/stack``: the operation the fusion is
rooted at), and its time summed per name and divided by ``N``: microseconds per step, with the
share of the step's summed kernel time. Both branches of the remap's sweep-order ``lax.cond``
appear, each with the steps of its parity. The last line printed is one JSON object.
"""

from __future__ import annotations

import argparse
import collections
import glob
import gzip
import json
import re
import tempfile

import jax
from common import emit, print_machine  # noqa: E402  (benchmarks/common.py)
from flow import precision  # noqa: E402  (switches on x64; float32 cases switch it off)
from padding import timer_of  # noqa: E402

CASES = {"drum": "drum 2 mm (2D)", "mixer": "B4 mixer 34x34x13 (3D)"}


def kernel_names(timer) -> dict:
    """Fusion name -> its op_name (the loop body's prefix dropped), from the compiled module."""
    out = {}
    for line in timer.compiled.as_text().splitlines():
        m = re.match(r"\s*%?([\w.\-]+) = .*? fusion\(.*op_name=\"([^\"]*)\"", line)
        if m:
            out[m.group(1)] = m.group(2).replace("jit(run)/while/body/", "")
    return out


def profile(case: str, steps: int) -> dict:
    """Microseconds per step summed per op_name over the trace of ``steps`` flow steps."""
    timer = timer_of(CASES[case], True, 0.01)
    names = kernel_names(timer)
    with precision("float32"):
        timer.steps = steps
        timer.sample()  # warm-up
        with tempfile.TemporaryDirectory() as folder:
            with jax.profiler.trace(folder, create_perfetto_trace=True):
                timer.sample()
            events = json.load(gzip.open(glob.glob(f"{folder}/**/*.trace.json.gz", recursive=True)[0]))
    per_name: dict[str, float] = collections.Counter()
    for e in events["traceEvents"]:
        if e.get("ph") == "X" and e.get("name") in names:
            per_name[names[e["name"]]] += e["dur"] / steps
    return {"case": CASES[case], "steps": steps, "kernels": len(names), "us_per_step": dict(per_name),
            "kernel_us_per_step": sum(per_name.values())}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--case", choices=sorted(CASES), default="drum")
    ap.add_argument("--steps", type=int, default=4)
    ap.add_argument("--top", type=int, default=15, help="rows printed")
    ap.add_argument("--json-out", help="also write the JSON figures to this file")
    args = ap.parse_args(argv)
    load = print_machine(False)
    r = profile(args.case, args.steps)
    total = r["kernel_us_per_step"]
    print(f"\n{r['case']}: {r['kernels']} kernels with an op_name, {total:.0f} us of kernel time per step "
          f"({args.steps} steps traced)")
    print(f"{'us/step':>9} {'share':>6}  op_name")
    for name, us in sorted(r["us_per_step"].items(), key=lambda kv: -kv[1])[:args.top]:
        print(f"{us:>9.1f} {us / total:>6.3f}  {name}")
    emit({"id": "profile_step", "load": load, **r}, args.json_out)
    return r


if __name__ == "__main__":
    main()

"""Kernel speed: ns per simulated sample of playmap's kernel and of the C reference, one JSON line.

Workload (engine issue): 400 cells, force 0.02-5 N log-spaced x beta 0.03-0.25 log-spaced
(20 x 20), cello D, hyperbolic friction, 44.1 kHz, 0.5 s each, step start at 0.1 m/s, full
duration (no early stop). Inputs are prepared beforehand (``physics.model.prepare``); only the
kernel call is timed, with fresh zeroed buffers each call. Variants of playmap's kernel: the
thermal law, thermal scaling of the hyperbolic law, torsion, torsion + thermal, all effects on;
and ``base_bridge_only``, the base model recording only the bridge force
(``simulate(record="bridge")``, what sweeps and ``diagnose`` run; ``base`` records every
output, as ``playmap simulate`` does).

The C reference (``benchmarks/reference_c/msw_ref.c``: the base model's loop in plain C, built
with ``gcc -O3 -march=native``) runs the base workload when a C compiler exists. Its inputs
are the very arrays the numba kernel gets, and the benchmark checks that the two agree
sample for sample before timing.

Timing is side by side: cell by cell, each variant's kernel and then the C loop run in turn,
so load from other processes hits all of them alike; the clock is the thread's CPU time
(``time.thread_time``), which does not count time the process waited for a core. Each figure
is the median over ``--repeats`` passes, and each ratio is the median of the per-pass ratios.

    python benchmarks/kernel.py [--cells 400] [--repeats 3] [--variants base,torsion,...]
    python benchmarks/kernel.py --candidate /tmp/msw.py    # also time a candidate kernel

``--candidate FILE`` times a modified copy of ``kernels/msw.py`` (a module defining
``run_msw`` with the same arguments) alongside, as ``candidate_<variant>_ns_per_sample`` and
``candidate_..._vs_c...`` keys, and reports its largest relative difference from the current
kernel's bridge force (``candidate_max_rel_diff``, per variant).

Output keys: ``<variant>_ns_per_sample``, ``c_base_ns_per_sample``, ``base_vs_c`` and
``<variant>_vs_c_base`` (playmap's kernel over the C base loop), ``c_matches_numba``,
``targets`` (the issue's limits on the ratios) and the workload description.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent / "reference_c"))

from msw_ref import FLAGS, RefKernel, build, compiler, kernel_arguments

from playmap.config import load_config
from playmap.physics.model import prepare
from playmap.simulate import with_record

VARIANTS = {
    "base": [],
    "base_bridge_only": [],
    "thermal_law": ['friction.law="thermal"'],
    "thermal": ["effects.thermal.enabled=true"],
    "torsion": ["effects.torsion.enabled=true"],
    "torsion_thermal": ["effects.torsion.enabled=true", "effects.thermal.enabled=true"],
    "all_effects": [
        "effects.torsion.enabled=true",
        "effects.thermal.enabled=true",
        "effects.contact_growth.enabled=true",
        "effects.bow_hair_compliance.enabled=true",
        "effects.bending_stiffness.enabled=true",
    ],
}
#: Variants run with another ``record`` mode of the kernel (``simulate(record="bridge")``: the
#: bridge force only, what sweeps and ``diagnose`` record).
RECORD = {"base_bridge_only": "bridge"}
#: The issue's limits: playmap's base kernel within 1.3x the C loop, torsion + thermal within
#: 2.5x the C base loop.
TARGETS = {"base_vs_c": 1.3, "torsion_thermal_vs_c_base": 2.5}


def workload(side: int, extra: list[str], record: str = "all") -> list[Any]:
    """Prepared inputs of the ``side`` x ``side`` force x beta workload with ``extra`` set,
    in the kernel's ``record`` mode."""
    forces = np.geomspace(0.02, 5.0, side)
    betas = np.geomspace(0.03, 0.25, side)
    base = [
        "simulation.sample_rate_hz=44100",
        "simulation.early_stop=false",
        "gesture.duration_s=0.5",
        "gesture.bow_speed_m_s=0.1",
        *extra,
    ]
    return [
        with_record(
            prepare(load_config(overrides=[*base, f"gesture.force_n={f}", f"gesture.beta={b}"])),
            record,
        )
        for f in forces
        for b in betas
    ]


def numba_call(inputs: Any, fn: Any = None) -> tuple[float, int, dict[str, np.ndarray]]:
    """Run playmap's kernel (or ``fn``) on ``inputs``: (CPU seconds of the call, status, out)."""
    if fn is None:
        from playmap.kernels.msw import run_msw as fn

    args, out = kernel_arguments(inputs)
    start = time.thread_time()
    status = fn(*args)
    return time.thread_time() - start, int(status), out


def load_candidate(path: str) -> Any:
    """``run_msw`` of the module file ``path`` (a modified copy of ``kernels/msw.py``)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("msw_candidate", path)
    if spec is None or spec.loader is None:
        raise SystemExit(f"cannot load {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # numba's cache re-imports the module by name
    spec.loader.exec_module(module)
    return module.run_msw


def max_rel_diff(fn: Any, cells: list[Any]) -> float:
    """Largest relative difference of the bridge force, ``fn`` against playmap's kernel."""
    worst = 0.0
    for item in cells:
        _, n_ref, ref = numba_call(item)
        _, n_fn, out = numba_call(item, fn)
        if n_ref != n_fn:
            return float("inf")
        scale = max(float(np.max(np.abs(ref["bridge"]))), 1e-300)
        worst = max(worst, float(np.max(np.abs(out["bridge"] - ref["bridge"]))) / scale)
    return worst


def c_call(kernel: RefKernel, inputs: Any) -> tuple[float, int, dict[str, np.ndarray]]:
    """Run the C loop on ``inputs``: (CPU seconds of the call, status, outputs)."""
    args, out = kernel_arguments(inputs)
    ptrs = kernel.pointers(args)
    fn = kernel._fn
    start = time.thread_time()
    status = fn(*ptrs)
    return time.thread_time() - start, int(status), out


def agreement(kernel: RefKernel, cells: list[Any]) -> float:
    """Largest relative difference of the bridge force, C loop against numba, over ``cells``."""
    worst = 0.0
    for item in cells:
        _, n_numba, ref = numba_call(item)
        _, n_c, out = c_call(kernel, item)
        if n_numba != n_c:
            return float("inf")
        scale = max(float(np.max(np.abs(ref["bridge"]))), 1e-300)
        worst = max(worst, float(np.max(np.abs(out["bridge"] - ref["bridge"]))) / scale)
    return worst


def measure(
    side: int,
    names: list[str],
    repeats: int,
    kernel: RefKernel | None,
    candidate: Any = None,
) -> tuple[dict[str, list[float]], dict[str, list[Any]]]:
    """ns/sample per pass: each variant's numba kernel (and ``candidate_<variant>``) and
    (``c_base``) the C base loop; also the prepared inputs by variant."""
    inputs = {name: workload(side, VARIANTS[name], RECORD.get(name, "all")) for name in names}
    base = inputs["base"] if "base" in inputs else workload(side, [])
    kernels: dict[str, tuple[str, Any]] = {name: (name, None) for name in names}
    if candidate is not None:
        kernels.update({f"candidate_{name}": (name, candidate) for name in names})
    for name, fn in kernels.values():
        numba_call(inputs[name][0], fn)  # compile or load from numba's cache
    samples = {
        key: sum(int(c.bow_speed_m_s.shape[0]) for c in inputs[name])
        for key, (name, _) in kernels.items()
    }
    samples["c_base"] = sum(int(c.bow_speed_m_s.shape[0]) for c in base)
    passes: dict[str, list[float]] = {key: [] for key in samples}
    for _ in range(repeats):
        spent = dict.fromkeys(samples, 0.0)
        for j in range(side * side):
            for key, (name, fn) in kernels.items():
                spent[key] += numba_call(inputs[name][j], fn)[0]
            if kernel is not None:
                spent["c_base"] += c_call(kernel, base[j])[0]
        for key in samples:
            if key != "c_base" or kernel is not None:
                passes[key].append(spent[key] / samples[key] * 1e9)
    return passes, inputs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cells", type=int, default=400, help="cells (a square number)")
    parser.add_argument("--repeats", type=int, default=3, help="timed passes (median reported)")
    parser.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated")
    parser.add_argument("--no-c", action="store_true", help="skip the C reference")
    parser.add_argument("--candidate", help="also time run_msw of this kernel module file")
    args = parser.parse_args()
    side = int(round(args.cells**0.5))
    names = [n for n in args.variants.split(",") if n]
    unknown = sorted(set(names) - set(VARIANTS))
    if unknown:
        parser.error(f"unknown variants {unknown}; known: {', '.join(VARIANTS)}")

    kernel = None
    cc = None if args.no_c else compiler()
    if cc is not None:
        library = build()
        kernel = RefKernel(library) if library is not None else None

    result: dict[str, Any] = {
        "workload_cells": side * side,
        "sample_rate_hz": 44100,
        "duration_s": 0.5,
        "machine": platform.processor() or platform.machine(),
        "timer": "thread_time",
        "repeats": args.repeats,
        "c_compiler": f"{Path(cc).name} {' '.join(FLAGS)}" if kernel is not None else None,
    }
    if kernel is not None:
        probe = workload(3, [])
        diff = agreement(kernel, probe)
        result["c_matches_numba"] = bool(diff <= 1e-9)
        result["c_max_rel_diff"] = diff

    candidate = load_candidate(args.candidate) if args.candidate else None
    passes, inputs = measure(side, names, args.repeats, kernel, candidate)
    keys = [key for key in passes if key != "c_base"]
    for key in keys:
        result[f"{key}_ns_per_sample"] = round(float(np.median(passes[key])), 2)
    if candidate is not None:
        result["candidate"] = args.candidate
        result["candidate_max_rel_diff"] = {
            name: max_rel_diff(candidate, inputs[name][:: max(1, len(inputs[name]) // 4)])
            for name in names
        }
    if kernel is not None:
        c = np.array(passes["c_base"])
        result["c_base_ns_per_sample"] = round(float(np.median(c)), 2)
        for key in keys:
            ratio = float(np.median(np.array(passes[key]) / c))
            result[f"{key}_vs_c" if key.endswith("base") else f"{key}_vs_c_base"] = round(ratio, 3)
        result["targets"] = TARGETS
        result["targets_met"] = {
            prefix + k: result[prefix + k] <= v
            for prefix in ("", "candidate_")
            for k, v in TARGETS.items()
            if prefix + k in result
        }
    print(json.dumps(result))


if __name__ == "__main__":
    main()

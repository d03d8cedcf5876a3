"""Close the loop: session -> diagnose -> report -> sweep of the improved model -> comparison.

1. ``playmap.diagnose.diagnose`` on a recorded-run session: the JSON report, its Markdown
   summary, the before/after figures and the improved model as a sweep config;
2. a sweep of that config (a Schelleng grid over the session's force and bow-position range:
   the improved model's predicted map), and a sweep of the session itself (the measured map:
   each run classified);
3. the two maps drawn on their own, and the comparison figure: the measured runs on the
   improved model's map, each ringed where the map's nearest cell gives another regime
   (``playmap plot improved.zarr --compare measured.zarr`` draws the same).

Usage::

    python pipelines/close_the_loop.py SESSION_DIR OUT_DIR [--prune N]

The test suite runs it on a small synthetic session with ``prune=2``.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def main(
    session_dir: str | Path, out_dir: str | Path, *, prune: int | None = None
) -> dict[str, Path]:
    """Run the whole loop; returns the paths written.

    Parameters
    ----------
    session_dir : recorded-run session folder.
    out_dir : output folder (created).
    prune : keep only this many values per grid axis of the improved-model sweep (smoke
        runs, 1 or more); None sweeps the full grid.
    """
    from playmap.diagnose import diagnose
    from playmap.plot import plot_path
    from playmap.plot.diagnosis import draw_diagnosis
    from playmap.sweep import sweep

    if prune is not None and prune < 1:
        raise ValueError(f"prune must be 1 or more, got {prune}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    report_path = out / "report.json"
    config_path = out / "improved.toml"
    report = diagnose(
        session_dir,
        report_path,
        out_config=config_path,
        workers=0,
        progress=True,
        budget=0.5 if prune else 1.0,
    )
    figures = draw_diagnosis(report)

    overrides: tuple[str, ...] = ()
    if prune is not None:
        overrides = (f"grid.force.num={prune}", f"grid.beta.num={prune}", "gesture.duration_s=0.15")
    improved_store = out / "improved.zarr"
    sweep(config_path, improved_store, overrides=overrides, workers=0, overwrite=True)
    measured_store = out / "measured.zarr"
    sweep(session_dir, measured_store, workers=0, overwrite=True)
    improved_map = plot_path(improved_store, out / "improved-map.png")
    measured_map = plot_path(measured_store, out / "measured-map.png")
    comparison = plot_path(improved_store, out / "comparison.png", compare=measured_store)
    return {
        "report": report_path,
        "config": config_path,
        "improved_store": improved_store,
        "measured_store": measured_store,
        "improved_map": Path(improved_map),
        "measured_map": Path(measured_map),
        "comparison": Path(comparison),
        **{k: Path(v) for k, v in figures.items()},
    }


if __name__ == "__main__":  # pragma: no cover - command-line use
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("session_dir", help="recorded-run session folder")
    parser.add_argument("out_dir", help="output folder (created)")
    parser.add_argument(
        "--prune", type=int, default=None, help="values per axis of the improved-model sweep"
    )
    args = parser.parse_args()
    if args.prune is not None and args.prune < 1:
        parser.error("--prune must be 1 or more")
    for name, path in main(args.session_dir, args.out_dir, prune=args.prune).items():
        print(f"{name}: {path}")

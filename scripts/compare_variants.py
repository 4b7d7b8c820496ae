#!/usr/bin/env python3
"""Measure the paper's comparisons on Cases I-III and write docs/results.md.

For each case: the improved controller (the scenario as shipped), plain MPC (no virtual
USV, fixed Q, no smoothing), the improved controller without trajectory smoothing, and
without the disturbance observer. Every run is a ``usv-formation sim`` with ``--set``
overrides; ``usv-formation compare`` writes the side-by-side tables and overlay figures
under OUT/<case>/compare/. The summary table in docs/results.md is regenerated.

    .venv/bin/python scripts/compare_variants.py [--out out/variants] [--doc docs/results.md]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CASES = ["case1_sinusoid", "case2_circle", "case3_line"]
VARIANTS = {
    "improved": [],
    "plain_mpc": ["controller.virtual_usv=false", "controller.adaptive_weights=false", "controller.smoothing=false"],
    "no_smoothing": ["controller.smoothing=false"],
    "no_observer": ["controller.observer=false"],
}


def cli(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "usv_formation_control.cli", *args], check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def fmt(x, digits=2):
    return "-" if x is None else f"{x:.{digits}f}"


def row(case: str, variant: str, m: dict) -> str:
    vessels = m["vessels"]
    conv = [v["convergence_time_s"] for v in vessels.values()]
    worst_conv = None if any(c is None for c in conv) else max(conv)
    rms = max(v["steady_position_error_rms_m"] for v in vessels.values())
    peak = max(v["peak_dtau"][0] for v in vessels.values()), max(v["peak_dtau"][1] for v in vessels.values())
    var = sum(v["control_variation"][0] for v in vessels.values()), sum(v["control_variation"][1] for v in vessels.values())
    return (f"| {case} | {variant} | {fmt(worst_conv, 1)} | {fmt(rms, 3)} | {var[0]:.0f} / {var[1]:.0f} | "
            f"{peak[0]:.1f} / {peak[1]:.1f} | {fmt(m['formation']['min_pairwise_distance_m'])} |")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "out" / "variants"))
    parser.add_argument("--doc", default=str(ROOT / "docs" / "results.md"))
    args = parser.parse_args()
    out = Path(args.out)
    lines = []
    for case in CASES:
        dirs = []
        for variant, overrides in VARIANTS.items():
            run_dir = out / case / variant
            sets = [a for o in overrides for a in ("--set", o)]
            cli("sim", str(ROOT / "scenarios" / f"{case}.yaml"), "--out", str(run_dir), *sets)
            dirs.append(str(run_dir))
            metrics = json.loads((run_dir / "metrics.json").read_text())
            lines.append(row(case, variant, metrics))
            print(lines[-1], flush=True)
        cli("compare", *dirs, "--out", str(out / case / "compare"))
    doc = Path(args.doc)
    text = doc.read_text() if doc.exists() else ""
    start, end = "<!-- variants:begin -->", "<!-- variants:end -->"
    table = "\n".join([
        start,
        "| case | variant | convergence s (slowest vessel) | steady RMS m (worst vessel) | "
        "control variation tau_u N / tau_r N m (sum of vessels) | peak dtau N / N m | min distance m |",
        "|---|---|---|---|---|---|---|",
        *lines,
        end])
    if start in text and end in text:
        text = text[: text.index(start)] + table + text[text.index(end) + len(end):]
    else:
        text = text + "\n" + table + "\n"
    doc.parent.mkdir(parents=True, exist_ok=True)
    doc.write_text(text)
    print(f"wrote {doc}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

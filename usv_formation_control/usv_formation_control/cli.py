"""``usv-formation``: the project's command line (interfaces.md).

Exit codes: 0 success; 2 bad input (scenario, arguments, unreadable input) with a
message naming what is wrong; 1 a run that failed, with the reason printed last.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from .config_loader import ConfigError

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


class Progress:
    """Progress on stderr: a redrawn line on a terminal, a line per 10 % otherwise."""

    def __init__(self, label: str, period: float, stream=sys.stderr) -> None:
        self.label, self.period, self.stream = label, period, stream
        self.tty = stream.isatty()
        self._last_decile = -1
        self._start = time.perf_counter()

    def __call__(self, done: int, total: int) -> None:
        frac = done / total if total else 1.0
        t, t_end = done * self.period, total * self.period
        if self.tty:
            bar = "#" * int(30 * frac)
            self.stream.write(f"\r{self.label}  t = {t:7.1f} / {t_end:.1f} s  [{bar:<30}]")
            if done == total:
                self.stream.write("\n")
            self.stream.flush()
        elif int(frac * 10) > self._last_decile:
            self._last_decile = int(frac * 10)
            wall = time.perf_counter() - self._start
            self.stream.write(f"{self.label}: t = {t:.1f} / {t_end:.1f} s ({100 * frac:.0f} %, {wall:.1f} s wall)\n")
            self.stream.flush()


def summary_table(metrics: dict) -> str:
    """A short per-vessel table of the headline metrics."""
    head = f"{'vessel':<8} {'role':<9} {'rms(t>=steady) m':>17} {'max m':>8} {'conv. s':>8} {'tau/dtau viol.':>15} {'solve ms':>9}"
    lines = [head, "-" * len(head)]
    for vid, m in sorted(metrics["vessels"].items()):
        conv = m.get("convergence_time_s")
        rms, mx = m.get("steady_position_error_rms_m"), m.get("steady_position_error_max_m")
        lines.append(
            f"{vid:<8} {m['role']:<9} {_f(rms, 17, 3)} {_f(mx, 8, 3)} {_f(conv, 8, 1)} "
            f"{str(m['tau_bound_violations']) + '/' + str(m['dtau_bound_violations']):>15} "
            f"{_f(m['solve_time_ms']['median'], 9, 3)}")
    f = metrics["formation"]
    lines.append(f"min pairwise distance {_f(f['min_pairwise_distance_m'], 0, 2).strip()} m, "
                 f"reference switch (eq. 34) at {_f(f['reference_switch_time_s'], 0, 1).strip()} s")
    return "\n".join(lines)


def _f(value, width: int, digits: int) -> str:
    return f"{'-':>{width}}" if value is None else f"{value:>{width}.{digits}f}"


def write_analysis(out: Path, table, scenario, scenario_text: str | None, extra: dict | None = None) -> dict:
    """metrics.json, timeseries.csv, figures/ and report.html of a run into ``out``."""
    from .figures import write_figures
    from .metrics import compute_metrics, write_metrics
    from .report import write_report
    from .simulator import metric_settings

    out.mkdir(parents=True, exist_ok=True)
    settings = metric_settings(scenario)
    metrics = compute_metrics(table, settings)
    if extra:
        metrics.update(extra)
    table.write(out / "timeseries.csv")
    write_metrics(metrics, out / "metrics.json")
    figures = write_figures(table, settings, out)
    write_report(out, metrics, figures, scenario_text)
    return metrics


def cmd_sim(args: argparse.Namespace) -> int:
    from .scenario import load_scenario
    from .simulator import FormationSimulation

    scenario = load_scenario(args.scenario, args.set)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    scenario_text = scenario.to_yaml()
    (out / "scenario.yaml").write_text(scenario_text)
    sim = FormationSimulation(scenario)
    start = time.perf_counter()
    table = sim.run(Progress(f"sim {scenario.name}", scenario.control_period_s))
    wall = time.perf_counter() - start
    metrics = write_analysis(out, table, scenario, scenario_text)
    print(summary_table(metrics))
    print(f"simulated {scenario.duration_s:.0f} s in {wall:.2f} s wall; wrote {out}/metrics.json, "
          f"timeseries.csv, figures/, report.html")
    return EXIT_OK


def cmd_compare(args: argparse.Namespace) -> int:
    from .compare import compare_runs

    path = compare_runs([Path(d) for d in args.dirs], Path(args.out))
    print(path.read_text())
    print(f"wrote {path}")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="usv-formation", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("sim", help="whole formation in one process, no ROS")
    p.add_argument("scenario", help="scenario YAML file")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario field by dotted path (repeatable)")
    p.set_defaults(func=cmd_sim)
    p = sub.add_parser("compare", help="side-by-side metrics and overlaid figures of several runs")
    p.add_argument("dirs", nargs="+", help="output directories of sim/run/replay")
    p.add_argument("--out", required=True, help="output directory")
    p.set_defaults(func=cmd_compare)
    # Commands that need ROS or bags live in their own modules (imported lazily there).
    from . import cli_replay, cli_run
    cli_run.register(sub)
    cli_replay.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse exits 2 on bad arguments, 0 on --help
        return int(exc.code or 0)
    try:
        return args.func(args)
    except ConfigError as err:
        print(f"usv-formation: error: scenario: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except ValueError as err:
        from .compare import CompareError
        if isinstance(err, CompareError):
            print(f"usv-formation: error: {err}", file=sys.stderr)
            return EXIT_BAD_INPUT
        raise
    except KeyboardInterrupt:
        print("usv-formation: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

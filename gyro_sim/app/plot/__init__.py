"""``gyro_plot``: the project's figures as PNG (matplotlib, Agg backend, no display).

Subcommands::

    gyro_plot fmu   [--scenario NAME | --params FILE] -o OUT.png   f(mu) with its cycles
    gyro_plot fig1  -o OUT.png                                      seed 000, Fig. 1 (polar base)
    gyro_plot fig2  -o OUT.png                                      seed 000, Fig. 2 (equatorial, 4 curves)
    gyro_plot bag   DIR -o OUT.png                                  rho(t) of a recording vs the theory
    gyro_plot phase [--scenario NAME | --params FILE] [--bag DIR] -o OUT.png
                                                                    gyrocompass phase portrait (seed 002)
    gyro_plot sweep DIR [-o OUT.png]                                maps of a gyro_sweep campaign
    gyro_plot docs  [-d DIR] [--bag DIR]                            the README's figures

The README's figures (``docs/figures/fig1.png``, ``fig2.png``,
``moscow_stable_rho.png``, ``gyrocompass_phase.png``) are regenerated from
the repository root by one command::

    gyro_plot docs          # = python -m gyro_sim.app.plot docs -d docs/figures --bag bags/moscow_stable

(``python -m gyro_sim.app.plot ...`` runs the checkout's code; the ``gyro_plot``
console script runs the installed package.)

What is drawn:

* f(mu) (seed 000, eq. 5.1 on a polar base or without body torques, 7.7 on
  an equatorial one, the numerical average of ``u . w`` on a custom base):
  first-order cycles, the zeros of f (6.1), filled if stable (``df/dmu < 0``,
  6.4), open if not; the full model's closed orbits (fixed points of the
  return map on sigma = 0, :mod:`gyro_sim.theory.exact`) as ticks at their
  section mu, filled/open the same way.
* A bag: the offline monitor (:func:`gyro_sim.app.monitor.analyse_bag`) over the
  recording.  Gyroscope: the instantaneous cone angle rho(t), the estimator's
  per-revolution means (cut at the section, not at fixed 2 pi windows), the
  first-order, exact and data-only predictions and the verdict.
  Gyrocompass: alpha(t), beta(t) and the distance to the attractor.
* The gyrocompass on (alpha, beta) (seed 002, Figs. 4, 5): trajectories of
  equations (3) integrated with the model, the equilibria of (4) by kind
  (linearisation (11)), the separatrices -- at the equator the great
  circles ``alpha = +-arccos(-k / Gamma w)`` with the south basin hatched,
  elsewhere the saddles' stable manifolds, integrated backwards in time.

Time on the x axes is in sidereal days (``2 pi / earth_rate``: one revolution
of the gyroscope's phase sigma), with hours on the top axis.

The plot functions return the :class:`matplotlib.figure.Figure`; each artist
that shows a number carries a ``gid`` (e.g. ``first_order_stable``) so that
tests and notebooks can read the drawn data back.
"""

from __future__ import annotations

import argparse
import sys
from importlib import import_module
from pathlib import Path
from typing import Any, List, Optional, Sequence

from gyro_sim.cli import ArgumentParser, add_scenario_args, run, scenario_values
from gyro_sim.errors import GyroSimError

from .bag import RunTrace, analyse_run, plot_bag, plot_run
from .common import (
    DOCS_BAG,
    DOCS_FIGURES,
    DOCS_PHASE_BAG,
    DOCS_PHASE_SCENARIO,
    DPI,
    PROG,
    SEED_FIGURES,
    SWEEP_FIGURE,
    _check_output,
    _PathLike,
)

#: the figures that bring the theory's solvers or a campaign's reader with them, by module:
#: imported when first asked for (module ``__getattr__``), so that a gyro_plot that refuses its
#: input, prints its help or draws something else loads none of them
_LAZY = {"plot_fmu": "fmu", "plot_seed_figure": "fmu", "plot_phase": "phase", "plot_sweep": "sweep",
         "grid_maps": "sweep", "boundary_m22": "sweep", "QUANTILES": "sweep", "quantile_interval": "sweep"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

__all__ = [
    "main",
    "plot_fmu",
    "plot_seed_figure",
    "plot_bag",
    "plot_run",
    "RunTrace",
    "analyse_run",
    "plot_phase",
    "plot_sweep",
    "grid_maps",
    "boundary_m22",
    "QUANTILES",
    "quantile_interval",
    "write_docs_figures",
    "SEED_FIGURES",
    "DOCS_FIGURES",
    "DPI",
]


# -- the README's figures ----------------------------------------------------------
def write_docs_figures(directory: _PathLike = Path("docs/figures"), bag_dir: _PathLike = DOCS_BAG) -> List[Path]:
    """Every figure of :data:`DOCS_FIGURES` into ``directory``; returns the paths written."""
    from gyro_sim.params import load_params_file
    from gyro_sim.resources import scenario_file

    from .fmu import plot_seed_figure
    from .phase import plot_phase

    directory = Path(directory)
    if not Path(bag_dir).exists():
        raise GyroSimError(f"{bag_dir}: no such bag; record it first (gyro_stack --scenario moscow_stable) "
                           "or name another with --bag")
    directory.mkdir(parents=True, exist_ok=True)
    out = [directory / name for name in DOCS_FIGURES]
    plot_seed_figure(1, out[0])
    plot_seed_figure(2, out[1])
    plot_bag(bag_dir, out[2])
    phase_bag = DOCS_PHASE_BAG if (DOCS_PHASE_BAG / "metadata.yaml").is_file() else None
    plot_phase(load_params_file(scenario_file(DOCS_PHASE_SCENARIO)), out[3], bag_dir=phase_bag)
    return out


# -- the command line --------------------------------------------------------------
def _parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(prog=PROG, description="Figures (PNG) of the gyroscopes' theory and of recorded runs.",
                            epilog="README figures: gyro_plot docs (from the repository root)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=ArgumentParser)

    def output(p: argparse.ArgumentParser) -> None:
        p.add_argument("-o", "--output", metavar="OUT.png", type=Path, required=True, help="the PNG to write")

    p = sub.add_parser("fmu", help="f(mu) of one configuration with its cycles (seed 000, eqs. 5.1/7.7)")
    add_scenario_args(p, default="moscow_stable")
    p.add_argument("--no-exact", action="store_true", help="skip the full model's cycles (the return-map search)")
    output(p)
    for n in SEED_FIGURES:
        p = sub.add_parser(f"fig{n}", help=f"{SEED_FIGURES[n][0]} (all curves)")
        output(p)
    p = sub.add_parser("bag", help="rho(t) of a recorded run against the theory (gyrocompass: alpha, beta)")
    p.add_argument("bag", metavar="DIR", type=Path, help="a bag directory")
    output(p)
    p = sub.add_parser("phase", help="gyrocompass phase portrait on (alpha, beta) (seed 002, Figs. 4, 5)")
    add_scenario_args(p, default=DOCS_PHASE_SCENARIO)
    p.add_argument("--bag", metavar="DIR", type=Path, default=None, help="overlay a recorded gyrocompass run")
    output(p)
    p = sub.add_parser("sweep", help="maps of a gyro_sweep campaign: cycles, rho*, gap over a 2-D grid "
                                      "with seed (6.3)'s boundary; Monte Carlo: the distribution of rho*")
    p.add_argument("directory", metavar="DIR", type=Path, help="a gyro_sweep results directory")
    p.add_argument("-o", "--output", metavar="OUT.png", type=Path, default=None,
                   help=f"the PNG to write (default: DIR/{SWEEP_FIGURE})")
    p = sub.add_parser("docs", help="the README's figures: " + ", ".join(DOCS_FIGURES))
    p.add_argument("-d", "--directory", metavar="DIR", type=Path, default=Path("docs/figures"),
                   help="where to write them (default: docs/figures)")
    p.add_argument("--bag", metavar="DIR", type=Path, default=DOCS_BAG,
                   help=f"the gyroscope bag to draw (default: {DOCS_BAG})")
    return parser


def main(argv: Optional[Sequence[str]] = None) -> None:
    args = _parser().parse_args(list(sys.argv[1:] if argv is None else argv))

    def body() -> None:
        if args.command == "sweep" and args.output is None:
            args.output = args.directory / SWEEP_FIGURE
        if args.command != "docs":
            _check_output(args.output)
        if args.command == "fmu":
            from .fmu import plot_fmu

            plot_fmu(scenario_values(args), args.output, with_exact=not args.no_exact)
        elif args.command.startswith("fig"):
            from .fmu import plot_seed_figure

            plot_seed_figure(int(args.command[3:]), args.output)
        elif args.command == "bag":
            plot_bag(args.bag, args.output)
        elif args.command == "sweep":
            from .sweep import plot_sweep

            plot_sweep(args.directory, args.output)
        elif args.command == "phase":
            from .phase import plot_phase

            plot_phase(scenario_values(args), args.output, bag_dir=args.bag)
        else:
            for path in write_docs_figures(args.directory, args.bag):
                print(path)
            return
        print(args.output)

    run(PROG, body)


if __name__ == "__main__":
    main()

"""Identify an axis's sway modes and damping from a record of trolley motion and sway.

``cfstream identify LOG.csv`` fits cfstream's own ``run --log`` CSV (``t``, ``position``,
``velocity``, ``deflection``; ``axis.``-prefixed columns with ``--axis``), or any CSV with
``--time-column``, ``--motion-column`` (trolley position, m) and ``--sway-column`` (m): a
grey-box modal fit of the sway to the known trolley motion (cfstream.sim.identify), printing
each mode in rad/s and Hz with its damping ratio and their uncertainties, and the fit's
quality. ``--excite --config FILE --axis NAME --travel M`` records one itself: a short
bang-coast-bang on the configured drive (streamer.loop.excite), then the free swing.
``--write-config FILE --axis NAME`` puts the measured modes and damping into a config, keeping
its comments (streamer.measured). Bad input (a column missing, a cell not a number, time not
increasing, no sway recorded, a mode not excited) exits 2 naming it, with nothing moved.
"""

from __future__ import annotations

import argparse
import json
import math
import threading
from datetime import UTC, datetime
from typing import TYPE_CHECKING

from cfstream.errors import ConfigError
from cfstream.outfile import check_writable
from cfstream.streamer.config import DEFAULT_CONFIG, load_config
from cfstream.streamer.records import Columns, Record, read_record

if TYPE_CHECKING:
    from cfstream.sim.identify import ModalFit

#: Seconds recorded by ``--excite`` unless ``--record`` says otherwise.
DEFAULT_RECORD = 60.0


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", nargs="?", metavar="LOG.csv",
                        help="a record: cfstream run --log's CSV, or any CSV (the columns "
                             "below)")
    parser.add_argument("--time-column", default="t", metavar="NAME",
                        help="time in s (default: t)")
    parser.add_argument("--motion-column", default="position", metavar="NAME",
                        help="trolley position in m (default: position)")
    parser.add_argument("--sway-column", default="deflection", metavar="NAME",
                        help="sway (hook offset from the trolley) in m (default: deflection)")
    parser.add_argument("--velocity-column", default="velocity", metavar="NAME",
                        help="trolley velocity in m/s, used where the CSV has it (default: "
                             "velocity; without it, the position's central difference)")
    parser.add_argument("--mode-count", type=int, metavar="N",
                        help="fit N modes (default: as many as the record shows, at most 3; "
                             "with --excite, the axis's configured count)")
    parser.add_argument("--axis", metavar="NAME",
                        help="the config's axis (--excite, --write-config), and its columns "
                             "in a several-axis log")
    parser.add_argument("--config", metavar="FILE",
                        help=f"configuration of --excite (default: ./{DEFAULT_CONFIG})")
    parser.add_argument("--excite", action="store_true",
                        help="record one: a bang-coast-bang test move on the configured "
                             "drive, then the free swing")
    parser.add_argument("--travel", type=float, metavar="M",
                        help="--excite: the test move's distance (required; either sign)")
    parser.add_argument("--record", type=float, metavar="S", default=DEFAULT_RECORD,
                        help=f"--excite: seconds recorded from the start of the move (default "
                             f"{DEFAULT_RECORD:g})")
    parser.add_argument("--speed", choices=("realtime", "fast"), default="realtime",
                        help="--excite: realtime (default), or fast on virtual time (a "
                             "simulated drive)")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    parser.add_argument("--plot", metavar="FILE.png",
                        help="draw the record, the fit, the residual and the spectrum")
    parser.add_argument("--write-config", metavar="FILE",
                        help="put the measured modes and damping into this config's --axis")


def execute(args: argparse.Namespace) -> int:
    from cfstream.sim.identify import identify_modes
    from cfstream.sim.plotting import check_plot_format, plot_identification

    _check_args(args)
    if args.plot is not None:
        check_writable(args.plot, "--plot")
        check_plot_format(args.plot, "--plot")
    if args.write_config is not None:  # before the fit, and before --excite moves anything
        check_writable(args.write_config, "--write-config")
    record, count = _record(args)
    fit = identify_modes(record.t, record.position, record.sway, count,
                         velocity=record.velocity)
    if args.plot is not None:
        plot_identification(args.plot, fit, f"identification of {record.source}")
    summary = fit.summary()
    written = None
    if args.write_config is not None:
        from cfstream.streamer.measured import write_measured

        note = (f"measured by cfstream identify {datetime.now(UTC):%Y-%m-%d}: "
                f"{fit.duration:.3g} s record, fit rms {fit.fit_rms * 1e3:.3g} mm")
        write_measured(args.write_config, args.axis, fit.modes, fit.damping_ratios, note)
        summary["written"] = {"config": args.write_config, "axis": args.axis}
        written = f"modes and damping of axis {args.axis} into {args.write_config}"
    print(json.dumps(summary, indent=2) if args.json else _table(fit, record, written))
    return 0


def _check_args(args: argparse.Namespace) -> None:
    """Refuse a combination that would do nothing, or something else than asked."""
    if args.excite:
        if args.log is not None:
            raise ConfigError("--excite", f"records its own: drop {args.log}")
        for flag, value in (("--axis", args.axis), ("--travel", args.travel)):
            if value is None:
                raise ConfigError(flag, "is required with --excite")
    elif args.log is None:
        raise ConfigError("LOG.csv", "give a record to fit, or --excite to record one")
    else:
        for flag, value in (("--travel", args.travel), ("--config", args.config)):
            if value is not None:
                raise ConfigError(flag, "is for --excite (a LOG.csv is fitted as recorded)")
    if args.write_config is not None and args.axis is None:
        raise ConfigError("--axis", "is required with --write-config (the axis to write)")
    if args.mode_count is not None and not 1 <= args.mode_count <= 6:
        raise ConfigError("--mode-count", f"must be 1 to 6, got {args.mode_count}")
    if args.write_config is not None:
        axes = load_config(args.write_config).axes  # a config it can write, before fitting
        if args.axis not in axes:
            raise ConfigError("--axis", f"no axis {args.axis!r} in {args.write_config} "
                                        f"(its axes: {', '.join(axes)})")


def _record(args: argparse.Namespace) -> tuple[Record, int | None]:
    """The record to fit and the mode count asked for (None: as found)."""
    if not args.excite:
        columns = Columns(args.time_column, args.motion_column, args.sway_column,
                          args.velocity_column)
        return read_record(args.log, columns, args.axis), args.mode_count
    from cfstream.streamer.loop.excite import excite

    config = load_config(args.config or DEFAULT_CONFIG)
    if args.axis not in config.axes:
        raise ConfigError("--axis", f"unknown axis {args.axis!r}; configured: "
                                    f"{', '.join(config.axes)}")
    count = args.mode_count or len(config.axes[args.axis].modes) or None
    record = excite(config, args.axis, args.travel, args.record, speed=args.speed,
                    cancel=threading.Event())
    return record, count


def _table(fit: ModalFit, record: Record, written: str | None) -> str:
    """The fit as ``cfstream identify`` prints it."""
    sigma = fit.uncertainty
    lines = [f"record     {record.source}: {fit.duration:.4g} s, {fit.samples} samples every "
             f"{record.period * 1e3:.4g} ms",
             "mode   w (rad/s)    ± (%)     f (Hz)   damping       ±"]
    for i, (w, z) in enumerate(zip(fit.modes, fit.damping_ratios, strict=True)):
        lines.append(f"{i + 1:4d}  {w:10.6g}  {100 * sigma['modes'][i] / w:7.3f}  "
                     f"{w / math.tau:9.6g}  {z:8.4f}  {sigma['damping_ratios'][i]:6.4f}")
    lines.append(f"fit        rms {fit.fit_rms * 1e3:.4g} mm ({fit.fit_percent:.2f} % of the "
                 "sway explained)")
    if fit.assumed:
        lines.append(f"assumed    {'; '.join(fit.assumed)}")
    lines += [f"note       {note}" for note in fit.notes]
    if written is not None:
        lines.append(f"written    {written}")
    return "\n".join(lines)

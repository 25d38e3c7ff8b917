"""matplotlib for the figures (the ``[plot]`` extra), loaded only when a figure is drawn, and
the one figure both ``simulate --plot`` and the report draw: a move's response; and the
figure of an identification (``identify --plot``)."""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any

import numpy as np

from cfstream.errors import InputError
from cfstream.outfile import open_output

if TYPE_CHECKING:
    from cfstream.sim.identify import ModalFit

INSTALL_HINT = "pip install 'cfstream[plot]'"


def pyplot() -> Any:
    """matplotlib.pyplot on the non-interactive Agg backend; InputError (exit 2) naming the
    install command when matplotlib is missing."""
    try:
        import matplotlib
    except ImportError:
        raise InputError("matplotlib", f"is not installed; install it with: {INSTALL_HINT}"
                         ) from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def check_plot_format(path: str, option: str) -> None:
    """Refuse (InputError naming ``option``, exit 2) before any work a figure path whose
    suffix matplotlib has no format for (a bare ``move`` it would write as ``move.png``, not
    where it was asked to); matplotlib missing is the install hint. Whether the file can be
    written is cfstream.outfile.check_writable's question."""
    pyplot()  # matplotlib is there (else the install hint, exit 2)
    from matplotlib.backend_bases import FigureCanvasBase

    formats = FigureCanvasBase.get_supported_filetypes()  # no figure needed to ask
    suffix = os.path.splitext(path)[1].lstrip(".").lower()
    if suffix not in formats:
        raise InputError(option, f"{path}: {'no' if not suffix else 'unknown'} figure format "
                                 f"{suffix!r}; use one of {', '.join(sorted(formats))}")


def save(fig: Any, path: str, dpi: int = 120) -> None:
    """Write ``fig`` to ``path`` in the format its suffix names, through
    :func:`cfstream.outfile.open_output`: a FIFO there cannot block the writer, and a kill
    midway leaves no half-written figure."""
    suffix = os.path.splitext(path)[1].lstrip(".").lower() or None
    with open_output(path, "figure") as stream:
        fig.savefig(stream, format=suffix, dpi=dpi)


def plot_response(path: str, t: np.ndarray, rows: dict[str, np.ndarray], title: str,
                  setpoints: tuple[np.ndarray, np.ndarray] | None = None) -> None:
    """Stacked panels sharing the time axis, one per entry of ``rows`` (label -> values);
    ``setpoints`` (t_k, v_k) are drawn as held steps on the panel whose label starts with
    'velocity'."""
    plt = pyplot()
    fig, axes = plt.subplots(len(rows), 1, sharex=True, figsize=(8, 2.0 * len(rows) + 0.6))
    for ax, (label, values) in zip(np.atleast_1d(axes), rows.items(), strict=True):
        ax.plot(t, values, lw=1.2)
        if setpoints is not None and label.startswith("velocity"):
            ax.step(*setpoints, where="post", lw=0.8, color="0.5", label="setpoints")
            ax.legend(loc="upper right", fontsize=8)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[-1].set_xlabel("t (s)")
    fig.suptitle(title)
    fig.tight_layout()
    save(fig, path)
    plt.close(fig)


def plot_lines(path: str, x: np.ndarray, series: dict[str, np.ndarray], xlabel: str,
               ylabel: str, title: str, *, hline: float | None = None,
               style: str = "-", ylim: tuple[float, float] | None = None,
               yscale: str = "linear") -> None:
    """One panel of labelled curves against ``x`` (NaN leaves a gap: an infeasible point);
    ``hline`` draws a dashed reference level, ``ylim`` fixes the vertical range, ``yscale``
    is matplotlib's (``log`` for curves spanning decades)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for label, y in series.items():
        ax.plot(x, y, style, lw=1.4, ms=4, label=label)
    if hline is not None:
        ax.axhline(hline, ls="--", color="0.4", lw=0.9)
    ax.set_yscale(yscale)
    if ylim is not None:
        ax.set_ylim(*ylim)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    save(fig, path)
    plt.close(fig)


def plot_identification(path: str, fit: ModalFit, title: str) -> None:
    """An identification's figure: the recorded sway with the fitted response, the residual,
    and the sway's spectrum with the fitted modes marked."""
    plt = pyplot()
    fig, (record, residual, spectrum) = plt.subplots(3, 1, figsize=(8, 8.2))
    record.plot(fit.t, fit.sway * 1e3, lw=0.8, color="0.55", label="recorded")
    record.plot(fit.t, fit.fitted * 1e3, lw=1.1, label="fitted")
    record.set_ylabel("sway (mm)")
    record.legend(loc="upper right", fontsize=8)
    residual.plot(fit.t, (fit.sway - fit.fitted) * 1e3, lw=0.7, color="C3")
    residual.set_ylabel(f"residual (mm)\nrms {fit.fit_rms * 1e3:.3g}")
    residual.set_xlabel("t (s)")
    w, amplitude = fit.spectrum
    top = 1.6 * max(fit.modes)
    shown = w <= top
    spectrum.semilogy(w[shown], amplitude[shown] * 1e3, lw=1.0)
    for mode, zeta in zip(fit.modes, fit.damping_ratios, strict=True):
        spectrum.axvline(mode, ls="--", color="C1", lw=0.9)
        spectrum.annotate(f"{mode:.4g} rad/s\nζ {zeta:.3g}", (mode, 1.0),
                          xycoords=("data", "axes fraction"), xytext=(4, -24),
                          textcoords="offset points", fontsize=8)
    spectrum.set_xlabel("ω (rad/s)")
    spectrum.set_ylabel("amplitude (mm)")
    for ax in (record, residual, spectrum):
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    save(fig, path)
    plt.close(fig)

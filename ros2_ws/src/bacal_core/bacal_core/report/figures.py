"""The report's figures: matplotlib on the Agg canvas (no pyplot, no display), as PNG data URIs.

Each figure is a self-contained ``data:image/png;base64,...`` string, so the HTML report is one
file that opens anywhere.
"""

import base64
import io
from typing import Sequence

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator
import numpy as np

from bacal_core.report.content import CHANNELS, CONTROL_LIMIT_UG, TRUTH_FLAG_SIGMA

FACE_COLOURS = {1: '#1f77b4', 2: '#d62728'}


def _png(fig: Figure) -> str:
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format='png', dpi=110, bbox_inches='tight')
    return 'data:image/png;base64,' + base64.b64encode(buf.getvalue()).decode('ascii')


def figure_residuals(residuals: Sequence[dict], limit_ug: float = CONTROL_LIMIT_UG) -> str:
    """Draw the residuals per dwell, channel and face against the table angle (thesis Fig. 3).

    Parameters
    ----------
    residuals : sequence of dict
        Per dwell: ``face``, ``phi_deg`` [deg], ``ug`` (3,) [μg].
    limit_ug : float
        The ±1″·g band drawn for reference [μg].

    Returns
    -------
    str
        PNG data URI.
    """
    fig = Figure(figsize=(9.0, 6.5))
    axes = fig.subplots(3, 2, sharey='row', sharex='col')
    for col, (lo, hi) in enumerate(((-60.0, 60.0), (120.0, 240.0))):
        for row, channel in enumerate(CHANNELS):
            ax = axes[row][col]
            for face in (1, 2):
                pts = [(r['phi_deg'], r['ug'][row]) for r in residuals
                       if r['face'] == face and lo <= _wrap(r['phi_deg'], lo) <= hi]
                if pts:
                    phi, val = zip(*pts)
                    ax.plot([_wrap(p, lo) for p in phi], val, 'o', ms=4,
                            color=FACE_COLOURS[face], label=f'face {face}')
            ax.axhline(0.0, color='0.6', lw=0.8)
            for sign in (-1, 1):
                ax.axhline(sign * limit_ug, color='0.3', lw=0.8, ls='--')
            ax.grid(alpha=0.3)
            if col == 0:
                ax.set_ylabel(f'{channel.upper()} residual, μg')
            if row == 2:
                ax.set_xlabel('table angle φ, deg')
    axes[0][0].set_title('range 0° ± 45°')
    axes[0][1].set_title('range 180° ± 45°')
    handles, labels = axes[0][0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc='upper right')
    fig.suptitle(f'Residuals per dwell (dashed: ±{limit_ug:.2f} μg = 1″·g)')
    return _png(fig)


def _wrap(phi_deg: float, lo: float) -> float:
    return (phi_deg - lo) % 360.0 + lo


def figure_convergence(iterations: Sequence[dict]) -> str:
    """Draw max |δp|/σ and χ² per iteration on log scales; returns a PNG data URI."""
    fig = Figure(figsize=(8.0, 3.2))
    ax1, ax2 = fig.subplots(1, 2)
    it = [d['iteration'] for d in iterations]
    ax1.semilogy(it, [max(d['max_step_over_sigma'], 1e-16) for d in iterations], 'o-')
    ax1.axhline(1e-3, color='0.3', ls='--', lw=0.8)
    ax1.set_xlabel('iteration')
    ax1.set_ylabel('max |δp| / σ')
    ax1.grid(alpha=0.3)
    ax2.plot(it, [d['chi2'] for d in iterations], 's-', color='C1')
    ax2.ticklabel_format(axis='y', style='plain', useOffset=False)
    ax2.set_xlabel('iteration')
    ax2.set_ylabel('χ²')
    ax2.grid(alpha=0.3)
    for ax in (ax1, ax2):
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    fig.suptitle('Convergence (dashed: stopping threshold 10⁻³)')
    return _png(fig)


def figure_truth(names: Sequence[str], z: Sequence[float]) -> str:
    """Draw (estimate − truth)/σ per parameter with the ±3σ band; returns a PNG data URI."""
    fig = Figure(figsize=(9.0, 3.4))
    ax = fig.subplots()
    pos = np.arange(len(names))
    colours = ['C3' if abs(v) > TRUTH_FLAG_SIGMA else 'C0' for v in z]
    ax.bar(pos, z, color=colours)
    for sign in (-1, 1):
        ax.axhline(sign * TRUTH_FLAG_SIGMA, color='0.3', ls='--', lw=0.8)
    ax.set_xticks(pos)
    ax.set_xticklabels(names, rotation=70, fontsize=8)
    ax.set_ylabel('(estimate − truth) / σ')
    ax.grid(alpha=0.3, axis='y')
    fig.suptitle('Estimate against the simulated truth')
    return _png(fig)


def figure_control(control: Sequence[dict], limit_ug: float = CONTROL_LIMIT_UG) -> str:
    """Draw the control-test residuals per tilt and channel; returns a PNG data URI."""
    fig = Figure(figsize=(8.0, 3.2))
    axes = fig.subplots(1, 3, sharey=True)
    for row, channel in enumerate(CHANNELS):
        ax = axes[row]
        for face in (1, 2):
            pts = [(r['phi_deg'], r['ug'][row]) for r in control if r['face'] == face]
            if pts:
                phi, val = zip(*pts)
                ax.plot(phi, val, 'o', color=FACE_COLOURS[face], label=f'face {face}')
        for sign in (-1, 1):
            ax.axhline(sign * limit_ug, color='0.3', ls='--', lw=0.8)
        ax.set_title(channel.upper())
        ax.set_xlabel('φ, deg')
        ax.grid(alpha=0.3)
    axes[0].set_ylabel('residual, μg')
    axes[0].legend(fontsize=8)
    fig.suptitle(f'Control test after calibration (dashed: ±{limit_ug:.2f} μg)', y=1.04)
    return _png(fig)

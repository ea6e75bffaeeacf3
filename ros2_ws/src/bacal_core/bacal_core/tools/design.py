"""Command-line design tool: predicted calibration accuracy of a plan (docs/method.md §6.3-§6.4).

``ros2 run bacal_estimator design --step-deg 15 --averaging-s 200`` (or ``./bacal design ...``)
prints the 1σ calibration-induced stand-frame specific-force error over the tilt caps, per axis,
for the noise alone and with each consider term, and the per-parameter 1σ against the
requirements of docs/method.md §5.4, so an engineer can choose the step and the averaging time.
"""

import argparse
import math
import sys
from typing import Sequence

from bacal_core.method.solver import EstimatorOptions
from bacal_core.model import Stand
from bacal_core.parameters import REPORT_UNITS, REQUIREMENTS
from bacal_core.run.plan import Plan, PLAN_NAMES, PlanError
from bacal_core.tools.cli import ArgumentParser, finite_float
from bacal_core.uncertainty.covariance import CONSIDER_UNITS, CovarianceError, NoiseModel, Priors
from bacal_core.uncertainty.design import PlanAccuracy, predict_plan_accuracy, Systematics, Timing
from bacal_core.uncertainty.envelope import DEFAULT_CAPS_DEG


def parser() -> argparse.ArgumentParser:
    """Return the argument parser of the design tool."""
    p = ArgumentParser(
        prog='design', description='Predict the calibration accuracy of a two-face plan '
        '(docs/method.md §6): max and RMS 1σ specific-force error over tilt caps, per axis.')
    p.add_argument('--step-deg', type=finite_float, default=15.0,
                   help='step between positions, deg')
    p.add_argument('--half-range-deg', type=finite_float, default=45.0,
                   help='half width of the ranges about 0° and 180°, deg (whole steps)')
    p.add_argument('--schedule', choices=PLAN_NAMES, default='thesis',
                   help='thesis: each angle once; time_symmetric: each angle twice')
    p.add_argument('--averaging-s', type=finite_float, default=200.0,
                   help='averaging time per position, s')
    p.add_argument('--noise-density', type=finite_float, default=NoiseModel.density_ug_rt_s,
                   help='white-noise density N of one output, ug*sqrt(s)')
    p.add_argument('--noise-floor', type=finite_float, default=NoiseModel.floor_ug,
                   help='flicker floor B, ug (sigma^2 = N^2/T + B^2)')
    p.add_argument('--sigma-a-ug', type=finite_float, default=None,
                   help='sigma of one averaged output, ug (overrides N and B; 1 in METHOD 6.4)')
    p.add_argument('--table-noise-arcsec', type=finite_float,
                   default=EstimatorOptions.sigma_phi_arcsec,
                   help='table-angle noise 1 sigma, arcsec')
    p.add_argument('--lambda-sigma-arcsec', type=finite_float, default=Priors.lambda_sigma_arcsec,
                   help='level readings lambda_1, lambda_2: 1 sigma each, arcsec')
    p.add_argument('--delta-sigma-arcsec', type=finite_float, default=Priors.delta_sigma_arcsec,
                   help='attested inter-face angle Delta: 1 sigma, arcsec')
    p.add_argument('--g-sigma-ppm', type=finite_float, default=Priors.g_sigma_ppm,
                   help='local gravity: 1 sigma, ppm')
    p.add_argument('--chi-fixed-sigma-arcsec', type=finite_float, default=None,
                   help='hold chi at its attested value with this 1 sigma instead of '
                   'estimating it')
    p.add_argument('--drift', action='store_true',
                   help='estimate a per-channel linear drift (use with --schedule time_symmetric)')
    p.add_argument('--settle-s', type=finite_float, default=Timing.settle_s,
                   help='still time before each average, s (places dwells in time for drift)')
    p.add_argument('--remount-s', type=finite_float, default=Timing.remount_s,
                   help='time between the faces, s (places dwells in time for drift)')
    p.add_argument('--unmodelled-drift', type=finite_float, default=0.0,
                   help='systematic: linear drift on every channel not modelled, ug/h')
    p.add_argument('--encoder-1phi-arcsec', type=finite_float, default=0.0,
                   help='systematic: table-encoder error at 1 phi, amplitude, arcsec')
    p.add_argument('--encoder-2phi-arcsec', type=finite_float, default=0.0,
                   help='systematic: table-encoder error at 2 phi, amplitude, arcsec')
    p.add_argument('--gamma-deg', type=finite_float, default=45.0,
                   help='angle between each face trace and the table axis, deg')
    p.add_argument('--caps-deg', type=finite_float, nargs='+', default=list(DEFAULT_CAPS_DEG),
                   help='tilt caps of the working envelope, deg')
    return p


def format_result(acc: PlanAccuracy) -> str:
    """Return the text the tool prints for ``acc``."""
    plan = acc.plan
    consider = ', '.join(f'{n} {s:g} {CONSIDER_UNITS[n]}' for n, s in
                         zip(acc.covariance.consider_names, acc.covariance.consider_sigma))
    lines = [f'plan {plan.name}: {acc.n_positions} positions '
             f'({plan.count(1)} on face 1, {plan.count(2)} on face 2), averaging '
             f'{acc.averaging_s:g} s, sigma_a = {acc.sigma_a_ug:.3f} ug, table noise '
             f'{acc.sigma_phi_arcsec:g} arcsec',
             f'consider (1 sigma): {consider}',
             '',
             '1-sigma stand-frame specific-force error (ug; 1 arcsec*g0 = 4.848 ug); '
             'systematic rows (drift, enc) are deterministic |error|, worst encoder phase:',
             acc.table(), '',
             f'{"parameter":<10} {"unit":<7} {"noise":>8} {"total":>8} {"required":>9}  ok']
    cov = acc.covariance
    for name, sn, st in zip(cov.names, cov.sigma_noise, cov.sigma):
        req = REQUIREMENTS.get(name)
        ok = '' if req is None else ('yes' if st <= req else 'NO')
        req_text = '' if req is None else f'{req:g}'
        lines.append(f'{name:<10} {REPORT_UNITS[name]:<7} {sn:8.3f} {st:8.3f} {req_text:>9}  '
                     f'{ok}')
    return '\n'.join(lines)


def run(argv: Sequence[str] | None = None) -> str:
    """Parse ``argv``, compute and return the text to print."""
    args = parser().parse_args(argv)
    plan = Plan.build(args.schedule, step_deg=args.step_deg, half_range_deg=args.half_range_deg)
    noise = NoiseModel(args.noise_density, args.noise_floor, args.sigma_a_ug)
    priors = Priors(args.lambda_sigma_arcsec, args.delta_sigma_arcsec, args.g_sigma_ppm,
                    args.chi_fixed_sigma_arcsec)
    acc = predict_plan_accuracy(plan, args.averaging_s, noise, args.table_noise_arcsec, priors,
                                Stand(gamma=math.radians(args.gamma_deg)),
                                caps_deg=args.caps_deg,
                                estimate_chi=args.chi_fixed_sigma_arcsec is None,
                                drift=args.drift, timing=Timing(args.settle_s, args.remount_s),
                                systematics=Systematics(args.unmodelled_drift,
                                                        (args.encoder_1phi_arcsec,
                                                         args.encoder_2phi_arcsec)))
    return format_result(acc)


def main(argv: Sequence[str] | None = None) -> int:
    """Print the predicted accuracy; one line on stderr and status 1 on bad input."""
    try:
        print(run(argv))
    except (CovarianceError, PlanError, ValueError) as exc:
        print(f'design: {exc}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())

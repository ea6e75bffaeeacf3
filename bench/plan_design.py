"""The design tool's predictions against Monte Carlo: step, averaging time, range (issue 13).

    ./bacal env -- python bench/plan_design.py [--runs 300] [--seed 0]

For each plan of the design scans of docs/method.md §6.4 (step 5°, 15°, 45°; averaging time
50, 200, 800 s with the N, B noise model; half range 30°, 45°, 60°) the design tool
(`uncertainty.design.predict_plan_accuracy`, the code behind `./bacal design`) predicts the
largest 1σ compensated stand-frame force error over the ±10° and ±45° tilt caps at the nominal
block, with λ, Δ at 0.5″ and G at 1 ppm. The Monte Carlo (`validation.montecarlo.run_trial`: the
§6.5 truths, the estimator told λ = 0 and Δ, G with their prior errors, table noise 0.2″, the
production estimator) estimates each run; the actual compensated error of each run
(`validation.baseline.compensated_error`) is taken at every attitude of the cap, its RMS over
the runs is the Monte Carlo 1σ per attitude and axis, and its largest value over the cap and
the axes is set against the prediction. The 95 % interval is a bootstrap over the runs.

The stand errors are four numbers per run (λ₁, λ₂, Δ, G told minus true), so over a few hundred
runs their mean squares differ from the priors by several per cent (relative standard error
√(2/runs) each), the same in every row because every plan uses the same seeds; at the ±45° cap
λ dominates the error. The design at the drawn stand errors is the design's covariance with its
prior term S P_c Sᵀ replaced by S M Sᵀ, M the second moments of the errors actually drawn: the
Monte Carlo checks the design's noise part and its sensitivities S against that.
"""

import argparse
import sys
import time
from typing import Any

import benchlib
import numpy as np

from bacal_core.model import block_output, Parameters
from bacal_core.run.plan import Plan
from bacal_core.uncertainty.covariance import NoiseModel
from bacal_core.uncertainty.design import PlanAccuracy, predict_plan_accuracy
from bacal_core.uncertainty.envelope import cap_directions, working_envelope_errors
from bacal_core.units import ARCSEC, PPM
from bacal_core.validation.baseline import compensated_error
from bacal_core.validation.montecarlo import draw_truth, MonteCarloSetup, run_trial

CAPS = (10.0, 45.0)
ONE_UG = NoiseModel(sigma_ug=1.0)
#: scan, setting, step deg, half range deg, averaging s, noise; docs/method.md §6.4 figures
#: (max ±10°, max ±45°, μg).
SCANS: tuple[tuple[str, str, float, float, float, NoiseModel, tuple[float, float]], ...] = (
    ('step', '5°', 5.0, 45.0, 200.0, ONE_UG, (1.77, 1.92)),
    ('step', '15° (thesis)', 15.0, 45.0, 200.0, ONE_UG, (1.85, 2.05)),
    ('step', '45°', 45.0, 45.0, 200.0, ONE_UG, (2.06, 2.19)),
    ('averaging time (N, B)', '50 s', 15.0, 45.0, 50.0, NoiseModel(), (1.94, 2.30)),
    ('averaging time (N, B)', '200 s', 15.0, 45.0, 200.0, NoiseModel(), (1.83, 2.00)),
    ('averaging time (N, B)', '800 s', 15.0, 45.0, 800.0, NoiseModel(), (1.80, 1.93)),
    ('range', '±30°', 15.0, 30.0, 200.0, ONE_UG, (1.89, 2.90)),
    ('range', '±45°', 15.0, 45.0, 200.0, ONE_UG, (1.85, 2.05)),
    ('range', '±60°', 15.0, 60.0, 200.0, ONE_UG, (1.82, 1.94)),
)
BOOTSTRAP = 200


def monte_carlo(plan: Plan, setup: MonteCarloSetup, runs: int,
                seed: int) -> dict[float, np.ndarray]:
    """Return cap -> (runs, M, 3) actual compensated errors of seeded runs, μg."""
    ups = {c: cap_directions(c)[0] for c in CAPS}
    out: dict[float, list[np.ndarray]] = {c: [] for c in CAPS}
    for i in range(runs):
        trial = run_trial(seed + i, plan, setup)
        p, est = trial.truth.params, trial.estimate

        def block(f_O: np.ndarray, p: Any = p) -> np.ndarray:
            return block_output(f_O, p)

        for c in CAPS:
            out[c].append(compensated_error(est.params, est.C_stand_block, block,
                                            p.C_stand_block, ups[c],
                                            trial.truth.stand.g_ratio))
    return {c: np.array(v) for c, v in out.items()}


def drawn_stand_errors(setup: MonteCarloSetup, runs: int, seed: int) -> np.ndarray:
    """Return the (4, 4) second moments of (λ₁, λ₂, Δ, G) told minus true over the runs.

    In arcsec and ppm, the order of `design.CONTRIBUTIONS` 'all'; the truths are drawn as
    `run_trial` draws them (its first draws from the run's seed).
    """
    rows = []
    for i in range(runs):
        truth = draw_truth(np.random.default_rng(seed + i), setup)
        lam = np.array(truth.stand.lambdas) / ARCSEC
        rows.append([-lam[0], -lam[1], (truth.told.delta - truth.stand.delta) / ARCSEC,
                     (truth.told.g_ratio / truth.stand.g_ratio - 1.0) / PPM])
    e = np.array(rows)
    return e.T @ e / runs


def design_at_drawn(acc: PlanAccuracy, moments: np.ndarray) -> dict[float, Any]:
    """Return cap -> the design's envelope with the stand-error term of the drawn moments."""
    cov = acc.covariance
    order = ['lambda_1', 'lambda_2', 'Delta', 'G']
    idx = [order.index(n) for n in cov.consider_names]
    total = cov.noise + cov.sensitivity @ moments[np.ix_(idx, idx)] @ cov.sensitivity.T
    return working_envelope_errors({'drawn': 0.5 * (total + total.T)}, Parameters.zeros(),
                                   cov.names, CAPS)['drawn']


def worst_sigma(err: np.ndarray) -> float:
    """Return the largest over attitudes and axes of the RMS over runs, μg."""
    return float(np.sqrt(np.mean(err ** 2, axis=0)).max())


def worst_cap_rms(err: np.ndarray, weight: np.ndarray) -> float:
    """Return the largest over axes of the solid-angle RMS of the RMS over runs, μg."""
    return float(np.sqrt(weight @ np.mean(err ** 2, axis=0)).max())


def main(argv: list[str] | None = None) -> int:
    """Run the scans and write bench/plan_design.md and .json."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--runs', type=int, default=300, help='Monte Carlo runs per plan')
    ap.add_argument('--seed', type=int, default=0, help='first seed')
    args = ap.parse_args(argv)
    if args.runs < 10:
        ap.error(f'--runs must be at least 10, got {args.runs}')
    t0 = time.monotonic()
    boot = np.random.default_rng(20261219)
    rows, rms_rows, figures = [], [], []
    moments = drawn_stand_errors(MonteCarloSetup(), args.runs, args.seed)
    drawn_rms = np.sqrt(np.diag(moments)) / MonteCarloSetup().priors.sigmas(
        ['lambda_1', 'lambda_2', 'Delta', 'G'])
    for scan, setting, step, half, T, noise, doc in SCANS:
        plan = Plan.build('thesis', step_deg=step, half_range_deg=half)
        acc = predict_plan_accuracy(plan, averaging_s=T, noise=noise)
        drawn = design_at_drawn(acc, moments)
        setup = MonteCarloSetup(noise=noise, averaging_s=T)
        errors = monte_carlo(plan, setup, args.runs, args.seed)
        entry: dict[str, Any] = {'scan': scan, 'setting': setting,
                                 'positions': len(plan.positions), 'averaging_s': T,
                                 'sigma_a_ug': round(noise.sigma(T), 4),
                                 'method_6_4_ug': list(doc)}
        cells, rms_cells = [], []
        for k, c in enumerate(CAPS):
            weight = cap_directions(c)[1]
            design_rms = float(acc.envelope['all'][c].rms_ug.max())
            drawn_rms_ug = float(drawn[c].rms_ug.max())
            mc_rms = worst_cap_rms(errors[c], weight)
            design = acc.envelope['all'][c].worst_ug
            mc = worst_sigma(errors[c])
            idx = boot.integers(0, args.runs, size=(BOOTSTRAP, args.runs))
            lo, hi = np.percentile([worst_sigma(errors[c][i]) for i in idx], [2.5, 97.5])
            entry[f'cap{int(c)}'] = {'design_ug': round(design, 3), 'mc_ug': round(mc, 3),
                                     'mc_95_ug': [round(float(lo), 3), round(float(hi), 3)],
                                     'mc_over_design': round(mc / design, 3),
                                     'design_rms_ug': round(design_rms, 3),
                                     'mc_rms_ug': round(mc_rms, 3),
                                     'mc_over_design_rms': round(mc_rms / design_rms, 3),
                                     'design_drawn_rms_ug': round(drawn_rms_ug, 3),
                                     'mc_over_design_drawn_rms': round(mc_rms / drawn_rms_ug, 3),
                                     'design_per_axis_ug':
                                         acc.envelope['all'][c].max_ug.round(3).tolist(),
                                     'mc_per_axis_ug': np.sqrt(np.mean(errors[c] ** 2, axis=0))
                                     .max(axis=0).round(3).tolist()}
            cells.append(f'{doc[k]:.2f} | {design:.2f} | {mc:.2f} [{lo:.2f}, {hi:.2f}] | '
                         f'{mc / design:.2f}')
            rms_cells.append(f'{design_rms:.2f} | {mc_rms:.2f} | {mc_rms / design_rms:.2f} | '
                             f'{drawn_rms_ug:.2f} | {mc_rms / drawn_rms_ug:.3f}')
        figures.append(entry)
        rows.append(f'| {scan} | {setting} | {len(plan.positions)} | {noise.sigma(T):.2f} | '
                    + ' | '.join(cells) + ' |')
        rms_rows.append(f'| {scan} | {setting} | ' + ' | '.join(rms_cells) + ' |')
        print(rows[-1], rms_rows[-1], flush=True)
    md = [__doc__.split('\n\n', 2)[2].strip(), '',
          f'{args.runs} runs per plan (seeds {args.seed}–{args.seed + args.runs - 1}, the same '
          'truths for every plan). Largest 1σ error over the three axes, μg: §6.4 is the '
          'figure printed in docs/method.md, design the tool now, MC the Monte Carlo with its '
          'bootstrap 95 % interval.', '',
          '| scan | setting | positions | σ_a μg | ±10°: §6.4 | design | MC [95 %] | MC / design '
          '| ±45°: §6.4 | design | MC [95 %] | MC / design |',
          '|---|---|---|---|---|---|---|---|---|---|---|---|', *rows]
    ratios = [e[f'cap{int(c)}']['mc_over_design'] for e in figures for c in CAPS]
    rms_ratios = [e[f'cap{int(c)}']['mc_over_design_rms'] for e in figures for c in CAPS]
    drawn_ratios = [e[f'cap{int(c)}']['mc_over_design_drawn_rms'] for e in figures
                    for c in CAPS]
    md += ['', f'MC / design over all rows and both caps: {min(ratios):.2f}–{max(ratios):.2f}. '
           'The largest value over the cap of a Monte Carlo σ is biased upwards by its own '
           "sampling error (each attitude's σ has a relative standard error of "
           f'1/√(2·{args.runs}) = {1 / np.sqrt(2 * args.runs):.3f}); the solid-angle RMS over the '
           'cap is not, and is compared below.', '',
           'Largest over the three axes of the solid-angle RMS over the cap of the 1σ error, μg:',
           '', '| scan | setting | ±10°: design | MC | MC / design | design (drawn) | '
           'MC / design (drawn) | ±45°: design | MC | MC / design | design (drawn) | '
           'MC / design (drawn) |', '|---|---|---|---|---|---|---|---|---|---|---|---|',
           *rms_rows, '',
           f'MC / design of the cap RMS: {min(rms_ratios):.2f}–{max(rms_ratios):.2f}; against '
           f'the design at the drawn stand errors: {min(drawn_ratios):.3f}–'
           f'{max(drawn_ratios):.3f}. The RMS over the runs of the drawn errors over their '
           'priors: λ₁ {:.3f}, λ₂ {:.3f}, Δ {:.3f}, G {:.3f}.'.format(*drawn_rms)]
    benchlib.write_results('plan_design', {'runs': args.runs, 'seed': args.seed,
                                           'drawn_rms_over_prior': drawn_rms.round(4).tolist(),
                                           'rows': figures,
                                           'wall_s': round(time.monotonic() - t0, 1)},
                           '\n'.join(md), title='Plan design: predictions against Monte Carlo')
    return 0


if __name__ == '__main__':
    sys.exit(main())

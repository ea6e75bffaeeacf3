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
"""

import argparse
import sys
import time
from typing import Any

import benchlib
import numpy as np

from bacal_core.model import block_output
from bacal_core.run.plan import Plan
from bacal_core.uncertainty.covariance import NoiseModel
from bacal_core.uncertainty.design import predict_plan_accuracy
from bacal_core.uncertainty.envelope import cap_directions
from bacal_core.validation.baseline import compensated_error
from bacal_core.validation.montecarlo import MonteCarloSetup, run_trial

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
    for scan, setting, step, half, T, noise, doc in SCANS:
        plan = Plan.build('thesis', step_deg=step, half_range_deg=half)
        acc = predict_plan_accuracy(plan, averaging_s=T, noise=noise)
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
                                     'design_per_axis_ug':
                                         acc.envelope['all'][c].max_ug.round(3).tolist(),
                                     'mc_per_axis_ug': np.sqrt(np.mean(errors[c] ** 2, axis=0))
                                     .max(axis=0).round(3).tolist()}
            cells.append(f'{doc[k]:.2f} | {design:.2f} | {mc:.2f} [{lo:.2f}, {hi:.2f}] | '
                         f'{mc / design:.2f}')
            rms_cells.append(f'{design_rms:.2f} | {mc_rms:.2f} | {mc_rms / design_rms:.2f}')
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
    md += ['', f'MC / design over all rows and both caps: {min(ratios):.2f}–{max(ratios):.2f}. '
           'The largest value over the cap of a Monte Carlo σ is biased upwards by its own '
           "sampling error (each attitude's σ has a relative standard error of "
           f'1/√(2·{args.runs}) = {1 / np.sqrt(2 * args.runs):.3f}); the solid-angle RMS over the '
           'cap is not, and is compared below.', '',
           'Largest over the three axes of the solid-angle RMS over the cap of the 1σ error, μg:',
           '', '| scan | setting | ±10°: design | MC | MC / design | ±45°: design | MC | '
           'MC / design |', '|---|---|---|---|---|---|---|---|', *rms_rows, '',
           f'MC / design of the cap RMS: {min(rms_ratios):.2f}–{max(rms_ratios):.2f}.']
    benchlib.write_results('plan_design', {'runs': args.runs, 'seed': args.seed,
                                           'rows': figures,
                                           'wall_s': round(time.monotonic() - t0, 1)},
                           '\n'.join(md), title='Plan design: predictions against Monte Carlo')
    return 0


if __name__ == '__main__':
    sys.exit(main())

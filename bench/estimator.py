"""Benchmark of one full estimate on this machine, and the Monte Carlo of docs/method.md §6.5.

Run inside the bacal environment (workspace sourced):

    ./bacal bench estimator [--repeat 20] [--monte-carlo 500]

Seeded synthetic runs of the thesis plan (28 averaged positions, the production dwell noise
σ_a = 0.87 μg, table 0.2″) are made directly from the model, estimated with the production
options `EstimatorOptions()` (polar initializer, information form) unless a row says
otherwise. Reported: wall time per call (median and max over the repeats) and iterations of each
stage of the pipeline. Writes bench/estimator.md and bench/estimator.json (``benchlib``).
"""

import argparse
from pathlib import Path
import statistics
import sys
import time

import numpy as np

from bacal_core.method.crosscheck import estimate_lm
from bacal_core.method.diagnostics import evaluate
from bacal_core.method.solver import estimate, EstimatorOptions
from bacal_core.pipeline import calibrate
from bacal_core.run.plan import Plan
from bacal_core.uncertainty.covariance import consider_covariance, Priors
from bacal_core.uncertainty.design import predict_plan_accuracy
from bacal_core.validation.montecarlo import (draw_truth, MonteCarloSetup, run_trial, summarize,
                                              synthesize_run)

sys.path.insert(0, str(Path(__file__).resolve().parent))
import benchlib  # noqa: E402, I100


def timed(fn, repeat):
    """Return (median s, max s, last result) of ``repeat`` calls of ``fn(i)``."""
    times, result = [], None
    for i in range(repeat):
        t0 = time.perf_counter()
        result = fn(i)
        times.append(time.perf_counter() - t0)
    return statistics.median(times), max(times), result


def runs(repeat, setup=MonteCarloSetup(), seed0=1000):
    out = []
    for i in range(repeat):
        rng = np.random.default_rng(seed0 + i)
        truth = draw_truth(rng, setup)
        out.append(synthesize_run(truth, Plan.build('thesis'), rng, setup))
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--repeat', type=int, default=20)
    p.add_argument('--monte-carlo', type=int, default=500)
    args = p.parse_args(argv)

    data = runs(args.repeat)
    far = runs(args.repeat, MonteCarloSetup(misalignment_max_deg=20.0), seed0=2000)
    wide = runs(args.repeat, MonteCarloSetup(misalignment_max_deg=60.0), seed0=3000)
    rows = []

    def row(label, fn, iterations=None):
        med, worst, result = timed(fn, args.repeat)
        its = ''
        if iterations is not None:
            counts = [iterations(r) for r in (result if isinstance(result, list) else [result])]
            its = f'{max(counts)}'
        rows.append((label, med * 1e3, worst * 1e3, its))
        print(f'{label:<60} {med * 1e3:8.1f} ms  (max {worst * 1e3:.1f})  {its}', flush=True)
        return result

    opts = EstimatorOptions()
    nominal = EstimatorOptions(initializer='nominal')
    row('estimate, two-step, production options (polar, information form, ≤5°)',
        lambda i: estimate(data[i], opts), lambda e: len(e.iterations))
    row('estimate, two-step, filterpy KF, from nominal (≤5°)',
        lambda i: estimate(data[i], EstimatorOptions(initializer='nominal', kalman='filterpy')),
        lambda e: len(e.iterations))
    row('estimate, two-step, from nominal, misalignment ≤20°',
        lambda i: estimate(far[i], nominal), lambda e: len(e.iterations))
    row('estimate, two-step, production options, misalignment ≤60°',
        lambda i: estimate(wide[i], opts), lambda e: len(e.iterations))
    row('estimate_lm (single-step LM cross-check)',
        lambda i: estimate_lm(data[i], opts), lambda e: sum(x['nfev'] for x in e.iterations))
    ests = [estimate(d, opts) for d in data]
    row('consider_covariance (λ, Δ, G)',
        lambda i: consider_covariance(data[i], ests[i], Priors()))
    row('diagnostics.evaluate (§4.8)', lambda i: evaluate(data[i], ests[i]))
    results = [None] * args.repeat

    def full(i):
        results[i] = calibrate(data[i], opts, Priors(), {'bench': i})
        return results[i]
    row('calibrate() facade (estimate + covariance + envelope + diagnostics)', full,
        lambda r: len(r.estimate.iterations))
    row('CalibrationResult.to_yaml()', lambda i: results[i].to_yaml())
    row('design: predict_plan_accuracy(thesis plan)',
        lambda i: predict_plan_accuracy(Plan.build('thesis')))

    t0 = time.perf_counter()
    trials = [run_trial(seed) for seed in range(args.monte_carlo)]
    mc_s = time.perf_counter() - t0
    s = summarize(trials)
    print(f'Monte Carlo {args.monte_carlo} runs in {mc_s:.1f} s; NEES {s.nees.mean():.2f}',
          flush=True)

    lines = ['Other jobs may have been running (shared 2-core machine), so times are upper '
             f'bounds; numpy {np.__version__}.', '',
             f'Thesis plan (28 averaged positions, 84 outputs), σ_a = '
             f'{MonteCarloSetup().sigma_a_ug:.2f} μg (production dwell noise), table 0.2″, '
             f'production options unless stated, {args.repeat} seeded runs per row. '
             'Iterations: max over the runs (LM: function evaluations over all passes).', '',
             '| stage | median ms | max ms | iterations |', '|---|---|---|---|']
    lines += [f'| {label} | {med:.1f} | {worst:.1f} | {its} |' for label, med, worst, its in rows]
    lines += ['', f'## Monte Carlo (docs/method.md §6.5), {args.monte_carlo} runs, '
              f'{mc_s:.1f} s', '',
              f'- NEES mean with the total (consider) covariance: {s.nees.mean():.2f} '
              '(METHOD: 24.17, band 23.0–25.0)',
              f'- NEES mean with the noise-only covariance: {s.nees_noise_only.mean():.1f} '
              '(METHOD: 167)',
              f'- iterations: max {s.iterations.max()}, all converged: {bool(s.converged.all())}',
              f'- max |mean| / σ: {np.max(np.abs(s.mean_over_sigma)):.3f}; MC std / predicted σ '
              f'in [{s.spread_ratio.min():.3f}, {s.spread_ratio.max():.3f}]', '',
              s.table(), '']
    figures = {'repeat': args.repeat, 'monte_carlo': args.monte_carlo, 'monte_carlo_s': mc_s,
               'stages': [{'stage': label, 'median_ms': med, 'max_ms': worst, 'iterations': its}
                          for label, med, worst, its in rows],
               'nees_mean': float(s.nees.mean()),
               'nees_noise_only_mean': float(s.nees_noise_only.mean()),
               'max_abs_mean_over_sigma': float(np.max(np.abs(s.mean_over_sigma))),
               'spread_ratio_range': [float(s.spread_ratio.min()), float(s.spread_ratio.max())]}
    benchlib.write_results('estimator', figures, '\n'.join(lines), title='Estimator benchmark')


if __name__ == '__main__':
    main()

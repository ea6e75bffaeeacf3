"""The classical baseline: a full-sphere tumble against bacal's two-face ±45° method (issue 13).

    ./bacal env -- python bench/full_sphere.py [--runs 100] [--seed 0]

Both methods calibrate the same 18-parameter model (docs/method.md §2.1) of the same block, on
the torsion-bending truths of docs/method.md §7 (`bacal_sim.physics.torsion_output`, eq. 7.1:
B₁ = 3 μg, B₂ = 10 μg, S₂ = 10 ppm, Ξ = 2″/g with random signs per channel; shapes quad,
quartic, threshold) and on the constant-coefficient truth (no torsion), with the same noise:

- restricted (bacal): the thesis plan (two faces, 0° ± 45° and 180° ± 45°, 15° steps,
  28 dwells), dwells from `validation.montecarlo.synthesize_run`, estimated by
  `method.solver.estimate` with the production options;
- tumble (IEEE Std 1293 style): 360° about a horizontal axis in 15° steps with x, y, z along the
  axis in turn (72 positions), error-free fixture, the 18 parameters plus C_k by ordinary least
  squares (`validation.baseline`).

Each averaged output has the production noise (σ_a = 0.87 μg at 200 s, table angle 0.2″);
truths are the Monte Carlo draws of docs/method.md §6.5. Two cases: the stand told exactly (noise
only), and told with the production errors (λ, Δ at 0.5″ and G at 1 ppm for the restricted
method, G at 1 ppm for the tumble). Judged by the compensated stand-frame force error
(`validation.baseline.cap_error`) over the ±10° and ±45° tilt caps. A noise-free single truth
reproduces the table of docs/method.md §7.4.
"""

import argparse
from dataclasses import replace
import sys
import time
from typing import Any

import benchlib
import numpy as np

from bacal_core.method.solver import estimate
from bacal_core.model import specific_force_block
from bacal_core.run.plan import Plan
from bacal_core.uncertainty.covariance import NoiseModel
from bacal_core.validation.baseline import cap_error, fit_tumble, synthesize_tumble
from bacal_core.validation.montecarlo import draw_truth, MonteCarloSetup, synthesize_run, Truth
from bacal_sim.physics import torsion_output
from bacal_sim.scenario import TorsionConfig

SHAPES = ('constant', 'quad', 'quartic', 'threshold')
CAPS = (10.0, 45.0)
#: docs/method.md §7.2 magnitudes: B₁ μg, B₂ μg, S₂ ppm, Ξ arcsec per g.
MAGNITUDES = (3.0, 10.0, 10.0, 2.0)
METHODS = ('restricted', 'tumble')
#: docs/method.md §7.4 (noise-free, one sample truth): RMS ±10° x / y / z, max ±10°,
#: RMS ±45° x / y / z, max ±45°, μg.
METHOD_7_4 = {
    ('threshold', 'restricted'): ((0.11, 0.10, 0.05), 0.33, (1.9, 1.8, 0.9), 5.0),
    ('threshold', 'tumble'): ((7.7, 7.9, 1.0), 8.0, (6.1, 6.2, 1.2), 8.0),
    ('quartic', 'restricted'): ((0.15, 0.15, 0.24), 0.43, (2.5, 2.4, 1.0), 7.8),
    ('quartic', 'tumble'): ((8.6, 8.9, 1.2), 9.0, (6.8, 7.0, 1.3), 9.0),
    ('quad', 'restricted'): ((0.26, 0.26, 0.87), 0.96, (3.8, 3.7, 1.3), 11.4),
    ('quad', 'tumble'): ((9.6, 9.8, 1.3), 10.1, (7.2, 7.4, 1.4), 10.1),
    ('constant', 'restricted'): ((0.0, 0.0, 0.0), 0.0, (0.0, 0.0, 0.0), 0.0),
    ('constant', 'tumble'): ((0.0, 0.0, 0.0), 0.0, (0.0, 0.0, 0.0), 0.0),
}


def torsion(shape: str, signs: np.ndarray) -> TorsionConfig:
    """Return the §7.2 torsion truth of ``shape`` with per-channel signs (4, 3)."""
    if shape == 'constant':
        return TorsionConfig(False, 'quad', (0.0,) * 3, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3)
    b1, b2, s2, xi = (tuple(float(v) for v in mag * sg) for mag, sg in zip(MAGNITUDES, signs))
    return TorsionConfig(True, shape, b1, b2, s2, xi)


def one_truth(truth: Truth, config: TorsionConfig, setup: MonteCarloSetup,
              rng: np.random.Generator) -> dict[str, dict[float, Any]]:
    """Calibrate ``truth`` with both methods; return method -> cap -> EnvelopeAccuracy."""
    p, stand = truth.params, truth.stand
    g, C_true = stand.g_ratio, p.C_stand_block

    def block(f_O: np.ndarray) -> np.ndarray:
        return torsion_output(f_O, p, config, g)

    def dwell_output(phi: np.ndarray, face: int) -> np.ndarray:
        return block(specific_force_block(phi, face, stand, p.R_n, p.e, p.beta, p.chi))

    run = synthesize_run(truth, Plan.build('thesis'), rng, setup, output=dwell_output)
    est = estimate(run, setup.options())
    up, y = synthesize_tumble(block, C_true, g, rng, setup.sigma_a_ug, setup.sigma_phi_arcsec)
    tumble, C_tumble = fit_tumble(up, y, truth.told.g_ratio)
    return {'restricted': {c: cap_error(est.params, est.C_stand_block, block, C_true, c, g)
                           for c in CAPS},
            'tumble': {c: cap_error(tumble, C_tumble, block, C_true, c, g) for c in CAPS}}


def monte_carlo(setup: MonteCarloSetup, runs: int, seed: int) -> dict[str, Any]:
    """Return shape -> method -> cap -> {rms (runs, 3), max (runs, 3)} over seeded truths."""
    out: dict[str, Any] = {s: {m: {c: {'rms': [], 'max': []} for c in CAPS} for m in METHODS}
                           for s in SHAPES}
    for i in range(runs):
        for shape in SHAPES:
            rng = np.random.default_rng(seed + i)  # the same truth and noise for every shape
            truth = draw_truth(rng, setup)
            signs = rng.choice([-1.0, 1.0], size=(4, 3))
            res = one_truth(truth, torsion(shape, signs), setup, rng)
            for m in METHODS:
                for c in CAPS:
                    out[shape][m][c]['rms'].append(res[m][c].rms_ug)
                    out[shape][m][c]['max'].append(res[m][c].max_ug)
    return out


def aggregate(cell: dict[str, list]) -> dict[str, Any]:
    """Return the RMS over runs of the cap RMS per axis, of the horizontal pair, the mean max."""
    rms = np.asarray(cell['rms'])
    mx = np.asarray(cell['max'])
    return {'rms_xyz_ug': np.sqrt(np.mean(rms ** 2, axis=0)).round(3).tolist(),
            'rms_horizontal_ug': round(float(np.sqrt(np.mean(rms[:, :2] ** 2))), 3),
            'mean_max_ug': round(float(np.mean(mx.max(axis=1))), 3),
            'p95_max_ug': round(float(np.percentile(mx.max(axis=1), 95)), 3)}


def xyz(v: Any) -> str:
    return ' / '.join(f'{x:.2f}' for x in v)


def mc_table(stats: dict[str, Any]) -> str:
    lines = ['| truth | method | RMS ±10° x / y / z | max ±10° | RMS ±45° x / y / z | max ±45° |'
             ' tumble / restricted, horizontal RMS ±10° | ±45° |',
             '|---|---|---|---|---|---|---|---|']
    for shape in SHAPES:
        for m in METHODS:
            a = stats[shape][m]
            ratio = ['', '']
            if m == 'tumble':
                ratio = [f"**{stats[shape]['ratio'][str(int(c))]:.2f}**" for c in CAPS]
            lines.append(f'| {shape if m == "restricted" else ""} | {m} | '
                         f'{xyz(a["10"]["rms_xyz_ug"])} | {a["10"]["mean_max_ug"]:.2f} | '
                         f'{xyz(a["45"]["rms_xyz_ug"])} | {a["45"]["mean_max_ug"]:.2f} | '
                         f'{ratio[0]} | {ratio[1]} |')
    return '\n'.join(lines)


def reproduce_7_4() -> tuple[dict[str, Any], str]:
    """Return the noise-free one-truth figures (the truth of tests/test_monte_carlo.py)."""
    setup = MonteCarloSetup(noise=NoiseModel(sigma_ug=1e-6), sigma_phi_arcsec=0.0,
                            lambda_sigma_arcsec=0.0, delta_told_sigma_arcsec=0.0, g_sigma_ppm=0.0,
                            misalignment_max_deg=1.0)
    signs = np.tile([1.0, -1.0, 1.0], (4, 1))
    figures: dict[str, Any] = {}
    lines = ['| truth | method | RMS ±10° x / y / z | max ±10° | RMS ±45° x / y / z | max ±45° |'
             ' method.md §7.4: RMS ±10° / max ±10° / RMS ±45° / max ±45° |',
             '|---|---|---|---|---|---|---|']
    for shape in SHAPES:
        rng = np.random.default_rng(12)
        truth = draw_truth(rng, setup)
        res = one_truth(truth, torsion(shape, signs), setup, rng)
        figures[shape] = {}
        for m in METHODS:
            r10, r45 = res[m][10.0], res[m][45.0]
            figures[shape][m] = {'rms10_ug': r10.rms_ug.round(3).tolist(),
                                 'max10_ug': round(float(r10.max_ug.max()), 3),
                                 'rms45_ug': r45.rms_ug.round(3).tolist(),
                                 'max45_ug': round(float(r45.max_ug.max()), 3)}
            d = METHOD_7_4[(shape, m)]
            lines.append(f'| {shape if m == "restricted" else ""} | {m} | {xyz(r10.rms_ug)} | '
                         f'{r10.max_ug.max():.2f} | {xyz(r45.rms_ug)} | {r45.max_ug.max():.2f} |'
                         f' {xyz(d[0])} / {d[1]:g} / {xyz(d[2])} / {d[3]:g} |')
    return figures, '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the comparison and write bench/full_sphere.md and .json."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--runs', type=int, default=100, help='seeded truths per case')
    ap.add_argument('--seed', type=int, default=0, help='first seed')
    args = ap.parse_args(argv)
    if args.runs < 2:
        ap.error(f'--runs must be at least 2, got {args.runs}')
    t0 = time.monotonic()
    production = MonteCarloSetup()
    exact = replace(production, lambda_sigma_arcsec=0.0, delta_told_sigma_arcsec=0.0,
                    g_sigma_ppm=0.0)
    cases = {'noise only (stand told exactly)': exact,
             'production (λ, Δ 0.5″, G 1 ppm told errors)': production}
    figures: dict[str, Any] = {'runs': args.runs, 'seed': args.seed,
                               'sigma_a_ug': round(production.sigma_a_ug, 4),
                               'sigma_phi_arcsec': production.sigma_phi_arcsec,
                               'torsion_magnitudes': dict(zip(('b1_ug', 'b2_ug', 's2_ppm',
                                                               'xi_arcsec'), MAGNITUDES)),
                               'cases': {}}
    md = [__doc__.split('\n\n', 2)[2].strip(), '']
    for label, setup in cases.items():
        raw = monte_carlo(setup, args.runs, args.seed)
        stats: dict[str, Any] = {}
        for shape in SHAPES:
            stats[shape] = {m: {str(int(c)): aggregate(raw[shape][m][c]) for c in CAPS}
                            for m in METHODS}
            stats[shape]['ratio'] = {
                str(int(c)): round(stats[shape]['tumble'][str(int(c))]['rms_horizontal_ug']
                                   / stats[shape]['restricted'][str(int(c))]
                                   ['rms_horizontal_ug'], 3) for c in CAPS}
        figures['cases'][label] = stats
        md += [f'## {label}: {args.runs} truths', '',
               'Compensated stand-frame force error, μg: RMS over the runs of the solid-angle '
               'RMS over the cap per axis; max = mean over the runs of the largest |error| over '
               'the cap and the three axes. The ratio is tumble over restricted of the '
               'horizontal (x, y) RMS.', '', mc_table(stats), '']
    seven, seven_md = reproduce_7_4()
    figures['noise_free_one_truth'] = seven
    md += ['## Noise-free, one truth (docs/method.md §7.4)', '',
           'The truth of `tests/test_monte_carlo.py` (seed 12, misalignment ≤ 1°, signs '
           '+ − + on x, y, z), no noise, stand told exactly; the last column is the table of '
           'docs/method.md §7.4, whose sample truth is not recorded.', '', seven_md, '']
    figures['wall_s'] = round(time.monotonic() - t0, 1)
    benchlib.write_results('full_sphere', figures, '\n'.join(md),
                           title='Full-sphere tumble against the two-face ±45° method')
    return 0


if __name__ == '__main__':
    sys.exit(main())

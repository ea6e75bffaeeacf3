"""Efficiency and honesty of the calibration through the full replay path (issue 13, item 2).

Per data set, ``--runs`` recordings with random truths (docs/method.md §6.5 draws, the stand
told exactly: zero priors) are simulated sample by sample, written as real recordings
(`BagWriter`, the contract topics at the rates the graph records them: 1 s accelerometer windows
with their batch-means covariance, table readings at 20 Hz, the face) and re-estimated with the
replay tool's own steps (`bacal_core.tools.replay.replay`, what ``./bacal replay BAG`` runs).

The simulator is the virtual stand's noise physics (`bacal_sim.physics.BlockNoise`: white
density N plus a flicker floor B made of Gauss-Markov components) on the exact model output at
the true table angle, which differs from the reading by a per-position error (0.2″, the stand's
``sigma_phi_arcsec``). Data sets:

- ``white``: N = 10 μg·√s, no flicker, no drift; thesis plan, no drift model;
- ``flicker``: N = 10 μg·√s, B uniform in 0.5-1 μg (band 1-100 s, the default scenario's), a
  linear drift N(0, 1 μg/h) per channel; time-symmetric plan with the drift model.

For each recording the Cramér-Rao bound of the 24 quantities is the inverse Fisher information at
the truth (`covariance.covariance_at`, zero priors, drift columns when drift is estimated) for
the true per-dwell noise: N²/T + the exact variance of the flicker components averaged over the
dwell's span + the table term σ_φ² ∂y/∂φ ∂y/∂φᵀ. The reference is the same estimator on the same
dwells told that true per-dwell noise. Reported per quantity and overall: RMS of
(estimate − truth)/σ_CRLB with its 95 % interval, the mean NEES (24 expected) and the mean
reported σ / σ_CRLB. The flicker components also correlate neighbouring dwells; the last table
gives the bound with that full covariance and the reference's actual (sandwich) error, to show
what the independent-dwell model of §6.1 leaves on the table.

    ./bacal env -- nice -n 10 python bench/efficiency.py            # 100 + 100 recordings
    ./bacal env -- python bench/efficiency.py --quick               # 12 + 12, development
"""

import argparse
from dataclasses import replace
import math
from pathlib import Path
import sys
import tempfile
import time
from typing import Any, Callable

import benchlib
import numpy as np
from rclpy.serialization import serialize_message
from scipy.stats import chi2
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import UInt8

from bacal_accel.averaging import window_mean
from bacal_core.method.solver import estimate, rebase
from bacal_core.model import predict
from bacal_core.parameters import PARAMETER_NAMES
from bacal_core.recording.writer import BagWriter
from bacal_core.run import topics
from bacal_core.run.config import format_parameter_file
from bacal_core.run.dwell import Dwell, RunData
from bacal_core.run.plan import Plan
from bacal_core.tools import replay as replay_tool
from bacal_core.uncertainty.covariance import (covariance_at, observation_jacobian,
                                               output_slope, Priors)
from bacal_core.units import ARCSEC, G0, HOUR, UG
from bacal_core.validation.montecarlo import draw_truth, estimation_error, MonteCarloSetup
from bacal_sim.physics import BlockNoise
from bacal_sim.scenario import NoiseConfig

RATE_HZ = 10.0
WINDOW_SAMPLES = 10
N_BATCHES = 10
ANGLE_HZ = 2.0
SETTLE_S = 5.0
DWELL_S = 200.0
TURN_DEG_S = 10.0
SIGMA_PHI_ARCSEC = 0.2
READING_NOISE_ARCSEC = 0.05
WHITE_UG_RT_S = 10.0
FLICKER_BAND_S = (1.0, 100.0)
NS = 1_000_000_000
#: Truth draws of §6.5 with the stand told exactly.
SETUP = MonteCarloSetup(lambda_sigma_arcsec=0.0, delta_told_sigma_arcsec=0.0, g_sigma_ppm=0.0)
DATA_SETS: dict[str, dict[str, Any]] = {
    'white': {'plan': 'thesis', 'drift': False, 'flicker': (0.0, 0.0), 'drift_ug_h': 0.0},
    'flicker': {'plan': 'time_symmetric', 'drift': True, 'flicker': (0.5, 1.0),
                'drift_ug_h': 1.0},
}


def timeline(plan: Plan) -> list[tuple[float, float, float, float, int]]:
    """Return segments (t0, t1, φ0, φ1, face) [s, rad]: turns at 10°/s and holds."""
    segs = []
    t, phi = 0.0, 0.0
    segs.append((t, 2.0, phi, phi, 0))
    t = 2.0
    for face in (1, 2):
        segs.append((t, t + 1.0, phi, phi, face))
        t += 1.0
        for pos in plan.positions:
            if pos.face != face:
                continue
            turn = max(1.0, abs(math.degrees(pos.phi - phi)) / TURN_DEG_S)
            segs.append((t, t + turn, phi, pos.phi, face))
            t += turn
            phi = pos.phi
            hold = SETTLE_S + DWELL_S + 2.0
            segs.append((t, t + hold, phi, phi, face))
            t += hold
        segs.append((t, t + 5.0, phi, phi, 0))
        t += 5.0
    return segs


def _angle_at(segs: list, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Return reading-free table angle, velocity, face and segment index at times ``t``."""
    starts = np.array([s[0] for s in segs])
    idx = np.clip(np.searchsorted(starts, t, side='right') - 1, 0, len(segs) - 1)
    t0 = starts[idx]
    t1 = np.array([s[1] for s in segs])[idx]
    p0 = np.array([s[2] for s in segs])[idx]
    p1 = np.array([s[3] for s in segs])[idx]
    frac = np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
    phi = p0 + frac * (p1 - p0)
    vel = np.where(p1 != p0, (p1 - p0) / (t1 - t0), 0.0)
    face = np.array([s[4] for s in segs])[idx]
    return phi, vel, face, idx


def true_covariances(dwells: list[Dwell], taus: np.ndarray, comp_var: np.ndarray, white: float,
                     full: bool = False) -> np.ndarray:
    """Return the true covariance of the dwell means without the table term [μg²].

    ``full`` False: (n, 3, 3) per dwell; True: (3n, 3n) with the flicker correlation of every
    pair of dwells (dwell-major rows, channels independent).
    """
    t0 = np.array([d.t_start for d in dwells])
    t1 = np.array([d.t_end for d in dwells])
    T = t1 - t0
    x = T[:, None] / taus[None, :]
    f = 2.0 / x * (1.0 - (1.0 - np.exp(-x)) / x)
    var = white ** 2 / T[:, None] + f @ comp_var  # (n, 3): comp_var (n_tau, 3)
    if not full:
        return np.einsum('kc,cd->kcd', var, np.eye(3))
    n = len(dwells)
    out = np.zeros((3 * n, 3 * n))
    g = (1.0 - np.exp(-x)) * taus[None, :] / T[:, None]  # (n, n_tau)
    for k in range(n):
        for m in range(n):
            if k == m:
                block = var[k]
            else:
                gap = max(t0[m] - t1[k], t0[k] - t1[m])
                block = (g[k] * g[m] * np.exp(-gap / taus)) @ comp_var
            out[3 * k:3 * k + 3, 3 * m:3 * m + 3] = np.diag(block)
    return out


def windows(y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the window means (K, 3) and batch-means covariances (K, 3, 3) of samples ``y``.

    The accelerometer driver's windows (`bacal_accel.averaging.window_mean`, 10 batches),
    vectorised over the windows; the first is checked against the driver's function.
    """
    w = y.reshape(-1, WINDOW_SAMPLES, 3)
    batches = w.reshape(w.shape[0], N_BATCHES, -1, 3).mean(axis=2)
    d = batches - batches.mean(axis=1, keepdims=True)
    covs = np.einsum('kbi,kbj->kij', d, d) / (N_BATCHES - 1) / N_BATCHES
    means = w.mean(axis=1)
    ref = window_mean(w[0], 'batch_means', N_BATCHES)
    if not (np.allclose(ref.mean, means[0], rtol=1e-12, atol=0.0)
            and np.allclose(ref.cov, covs[0], rtol=1e-9, atol=0.0)):
        raise AssertionError('vectorised windows differ from bacal_accel.averaging.window_mean')
    return means, covs


def stamp(msg: Any, t_ns: int) -> None:
    """Set ``msg.header.stamp`` to ``t_ns``."""
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, NS)


def simulate(path: Path, seed: int, kind: str) -> dict[str, Any]:
    """Simulate and write one recording; return its truth and noise for the bound."""
    spec = DATA_SETS[kind]
    rng = np.random.default_rng(seed)
    truth = draw_truth(rng, SETUP)
    plan = Plan.build(spec['plan'])
    flick = float(rng.uniform(*spec['flicker'])) if spec['flicker'][1] > 0 else 0.0
    drift = rng.standard_normal(3) * spec['drift_ug_h']
    noise = BlockNoise(NoiseConfig(white_ug_rtsec=(WHITE_UG_RT_S,) * 3, flicker_ug=(flick,) * 3,
                                   flicker_band_s=FLICKER_BAND_S,
                                   drift_ug_per_h=tuple(drift), turn_on_ug=(0.0,) * 3),
                       RATE_HZ, rng)
    segs = timeline(plan)
    end = segs[-1][1]
    n_samples = int(end * RATE_HZ) // WINDOW_SAMPLES * WINDOW_SAMPLES
    ts = np.arange(n_samples) / RATE_HZ
    phi, _, face, idx = _angle_at(segs, ts)
    pos_err = SIGMA_PHI_ARCSEC * ARCSEC * rng.standard_normal(len(segs))
    still = np.array([s[2] == s[3] for s in segs])
    phi_true = phi + np.where(still[idx], pos_err[idx], 0.0)
    y = np.zeros((n_samples, 3))
    for j in (1, 2):
        sel = face == j
        y[sel] = predict(phi_true[sel], j, truth.params, truth.stand)
    sel = face == 0
    y[sel] = predict(phi_true[sel], 1, truth.params, truth.stand)
    y += ts[:, None] * drift[None, :] * UG / HOUR + noise.sample(n_samples)
    y *= G0
    means, covs = windows(y)
    items: list[tuple[int, str, bytes]] = []
    msg = Imu()
    msg.header.frame_id = 'accel_block'
    msg.orientation_covariance[0] = -1.0
    msg.angular_velocity_covariance[0] = -1.0
    for k, (mean, cov) in enumerate(zip(means, covs)):
        t_ns = round((k + 1) * WINDOW_SAMPLES / RATE_HZ * NS)
        stamp(msg, t_ns)
        a = msg.linear_acceleration
        a.x, a.y, a.z = (float(v) for v in mean)
        msg.linear_acceleration_covariance = [float(v) for v in cov.ravel()]
        items.append((t_ns + 2_000_000, topics.SPECIFIC_FORCE, serialize_message(msg)))
    ta = np.arange(int(end * ANGLE_HZ)) / ANGLE_HZ
    aphi, avel, _, _ = _angle_at(segs, ta)
    reading = aphi + READING_NOISE_ARCSEC * ARCSEC * rng.standard_normal(ta.size)
    msg = JointState(name=['turntable'], position=[0.0], velocity=[0.0], effort=[math.nan])
    for t, p, v in zip(ta, reading, avel):
        t_ns = round(t * NS)
        stamp(msg, t_ns)
        msg.position[0], msg.velocity[0] = float(p), float(v)
        items.append((t_ns + 1_000_000, topics.ANGLE, serialize_message(msg)))
    prev = None
    for s in segs:
        if s[4] != prev:
            items.append((round(s[0] * NS), topics.FACE, serialize_message(UInt8(data=s[4]))))
            prev = s[4]
    stand = truth.told
    values = {'delta_arcsec': stand.delta / ARCSEC,
              'g_local_mps2': stand.g_ratio * G0,
              'level_arcsec': [lam / ARCSEC for lam in stand.lambdas],
              'settle_s': SETTLE_S, 'dwell_s': DWELL_S, 'plan': spec['plan'],
              'drift': spec['drift'], 'sigma_phi_arcsec': SIGMA_PHI_ARCSEC,
              'lambda_sigma_arcsec': 0.0, 'delta_sigma_arcsec': 0.0, 'g_sigma_ppm': 0.0}
    writer = BagWriter(path, custom_data={'stand_parameters': format_parameter_file(values)})
    writer.add_topic(topics.ANGLE, 'sensor_msgs/msg/JointState')
    writer.add_topic(topics.SPECIFIC_FORCE, 'sensor_msgs/msg/Imu')
    writer.add_topic(topics.FACE, 'std_msgs/msg/UInt8')
    items.sort(key=lambda e: e[0])
    for t_ns, topic, data in items:
        writer.write(topic, t_ns, data)
    writer.close()
    return {'truth': truth, 'flicker_ug': flick, 'drift': drift, 'taus': noise.taus,
            'comp_var': np.tile(noise.component_var / UG ** 2, (len(noise.taus), 1)),
            'drift_model': spec['drift']}


def bound(run: RunData, sim: dict[str, Any], full: bool = False) -> tuple[np.ndarray, Any]:
    """Return the 24 × 24 CRLB (per-dwell noise, or ``full`` covariance) and the true R_k."""
    truth = sim['truth']
    params = rebase(truth.params)
    dwells = run.dwells
    phi = np.array([d.phi for d in dwells])
    face = np.array([d.face for d in dwells])
    R = true_covariances(dwells, sim['taus'], sim['comp_var'], WHITE_UG_RT_S)
    slope = output_slope(phi, face, params, truth.stand)
    table = (SIGMA_PHI_ARCSEC * ARCSEC) ** 2 * np.einsum('ki,kj->kij', slope, slope)
    R = R + table
    extra = None
    if sim['drift_model']:
        t = np.array([d.t_mid for d in dwells])
        extra = {}
        for c, name in enumerate(('d_x', 'd_y', 'd_z')):
            col = np.zeros((len(dwells), 3))
            col[:, c] = (t - t.mean()) / HOUR
            extra[name] = col.ravel()
    cov = covariance_at(phi, face, R, params, truth.stand, Priors(0.0, 0.0, 0.0),
                        extra=extra)
    if not full:
        return cov.noise[:24, :24], R
    Sigma = true_covariances(dwells, sim['taus'], sim['comp_var'], WHITE_UG_RT_S, full=True)
    for k in range(len(dwells)):
        Sigma[3 * k:3 * k + 3, 3 * k:3 * k + 3] += table[k]
    H = observation_jacobian(phi, face, params, truth.stand)
    if extra:
        H = np.concatenate([H, np.stack(list(extra.values()), axis=1)], axis=1)
    Si = np.linalg.inv(Sigma)
    crlb_full = np.linalg.inv(H.T @ Si @ H)[:24, :24]
    W = np.zeros_like(Sigma)
    for k in range(len(dwells)):
        W[3 * k:3 * k + 3, 3 * k:3 * k + 3] = np.linalg.inv(R[k])
    A = np.linalg.inv(H.T @ W @ H)
    sandwich = (A @ H.T @ W @ Sigma @ W @ H @ A)[:24, :24]
    return crlb_full, sandwich


def at_reference_time(err: np.ndarray, sim: dict[str, Any], t_ref: float) -> np.ndarray:
    """Return ``err`` with the biases compared at the drift's reference time ``t_ref`` [s]."""
    out = err.copy()
    if sim['drift_model']:
        out[[PARAMETER_NAMES.index(n) for n in ('b_x', 'b_y', 'b_z')]] -= \
            sim['drift'] * t_ref / HOUR
    return out


def one(kind: str, seed: int, work: Path, full: bool) -> dict[str, Any]:
    """Simulate, replay and score one recording."""
    bag = work / f'{kind}_{seed}'
    t0 = time.perf_counter()
    sim = simulate(bag, seed, kind)
    t1 = time.perf_counter()
    calibrated, _ = replay_tool.replay(replay_tool.parse_args([str(bag)]))
    t2 = time.perf_counter()
    res = calibrated.result
    truth = sim['truth']
    crlb, _ = bound(res.run, sim)
    est = res.estimate
    err = at_reference_time(estimation_error(est, truth), sim, est.t_ref)
    idx = [res.names.index(n) for n in PARAMETER_NAMES]
    P = res.total_covariance[np.ix_(idx, idx)]
    # The estimator adds the table term itself: tell it the block's true noise only.
    block = true_covariances(res.run.dwells, sim['taus'], sim['comp_var'], WHITE_UG_RT_S)
    dwells = [replace(d, cov=block[k] * (G0 * UG) ** 2) for k, d in enumerate(res.run.dwells)]
    ref_run = RunData(dwells, res.run.stand, {})
    ref = estimate(ref_run, res.options)
    ref_err = at_reference_time(estimation_error(ref, truth), sim, ref.t_ref)
    ref_P = ref.covariance[np.ix_(idx, idx)]
    out = {'kind': kind, 'seed': seed, 'err': err, 'P': P, 'crlb': crlb, 'ref_err': ref_err,
           'ref_P': ref_P, 'flicker_ug': sim['flicker_ug'], 'n_dwells': len(res.run.dwells),
           'accepted': calibrated.accepted, 'sim_s': t1 - t0, 'replay_s': t2 - t1,
           'provenance': {k: res.provenance.get(k) for k in res.provenance
                          if k.startswith(('noise', 'white', 'dwell_correlation'))}}
    if full:
        out['crlb_full'], out['sandwich'] = bound(res.run, sim, full=True)
    for p in bag.iterdir():
        p.unlink()
    bag.rmdir()
    return out


def rms_interval(z: np.ndarray) -> tuple[float, float, float]:
    """Return the RMS of ``z`` and its 95 % interval (χ² with len(z) degrees of freedom)."""
    n = z.size
    r = float(np.sqrt(np.mean(z ** 2)))
    return r, r * math.sqrt(n / chi2.ppf(0.975, n)), r * math.sqrt(n / chi2.ppf(0.025, n))


def bootstrap(values: np.ndarray, stat: Callable[[np.ndarray], float],
              rng: np.random.Generator, n: int = 2000) -> tuple[float, float]:
    """Return the 2.5 % and 97.5 % points of ``stat`` over recordings resampled."""
    idx = rng.integers(0, len(values), size=(n, len(values)))
    s = np.array([stat(values[i]) for i in idx])
    return float(np.percentile(s, 2.5)), float(np.percentile(s, 97.5))


def summarize(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Per quantity and overall statistics of one data set."""
    crlb_sig = np.array([np.sqrt(np.diag(r['crlb'])) for r in results])
    out: dict[str, Any] = {'runs': len(results), 'per_quantity': {}}
    rng = np.random.default_rng(7)
    for label, ekey, pkey in (('bacal', 'err', 'P'), ('reference', 'ref_err', 'ref_P')):
        z = np.array([r[ekey] for r in results]) / crlb_sig
        sig = np.array([np.sqrt(np.diag(r[pkey])) for r in results]) / crlb_sig
        nees = np.array([r[ekey] @ np.linalg.solve(r[pkey], r[ekey]) for r in results])
        overall = float(np.sqrt(np.mean(z ** 2)))
        lo, hi = bootstrap(z, lambda a: np.sqrt(np.mean(a ** 2)), rng)
        out[label] = {'rms_over_crlb': overall, 'rms_95': [lo, hi],
                      'nees_mean': float(nees.mean()),
                      'nees_95': list(bootstrap(nees, np.mean, rng)),
                      'sigma_over_crlb': float(sig.mean()),
                      'sigma_over_crlb_range': [float(sig.mean(axis=1).min()),
                                                float(sig.mean(axis=1).max())]}
        for i, name in enumerate(PARAMETER_NAMES):
            r, a, b = rms_interval(z[:, i])
            out['per_quantity'].setdefault(name, {})[label] = {
                'rms_over_crlb': r, 'rms_95': [a, b], 'sigma_over_crlb': float(sig[:, i].mean())}
    zb = np.array([r['err'] for r in results]) / crlb_sig
    zr = np.array([r['ref_err'] for r in results]) / crlb_sig
    both = np.stack([zb, zr], axis=1)
    out['ratio'] = out['bacal']['rms_over_crlb'] / out['reference']['rms_over_crlb']

    def ratio(a: np.ndarray) -> float:
        return float(np.sqrt(np.mean(a[:, 0] ** 2)) / np.sqrt(np.mean(a[:, 1] ** 2)))
    out['ratio_95'] = list(bootstrap(both, ratio, rng))
    out['accepted'] = int(sum(r['accepted'] for r in results))
    out['flicker_ug_range'] = [float(min(r['flicker_ug'] for r in results)),
                               float(max(r['flicker_ug'] for r in results))]
    out['replay_s_mean'] = float(np.mean([r['replay_s'] for r in results]))
    out['sim_s_mean'] = float(np.mean([r['sim_s'] for r in results]))
    have = [i for i, r in enumerate(results) if 'crlb_full' in r]
    if have:
        full = np.array([np.sqrt(np.diag(results[i]['crlb_full'])) for i in have]) \
            / crlb_sig[have]
        sand = np.array([np.sqrt(np.diag(results[i]['sandwich'])) for i in have]) \
            / crlb_sig[have]
        out['full_covariance_crlb_over_crlb'] = float(full.mean())
        out['reference_actual_over_crlb'] = float(sand.mean())
    floors = [r['provenance'].get('noise_floor_ug') for r in results]
    if all(isinstance(f, (int, float)) for f in floors):
        out['noise_floor_ug_mean'] = float(np.mean(floors))
    out['correlation_applied'] = int(sum(
        bool((r['provenance'].get('dwell_correlation') or {}).get('applied')) for r in results))
    return out


def markdown(summary: dict[str, dict[str, Any]]) -> str:
    """Return the Markdown tables."""
    lines = ['Overall, all 24 quantities (95 % intervals by resampling the recordings):', '',
             '| data set | runs | method | RMS err/σ_CRLB | NEES (24) | reported σ/σ_CRLB |',
             '|---|---|---|---|---|---|']
    for kind, s in summary.items():
        for label in ('bacal', 'reference'):
            m = s[label]
            lines.append(f'| {kind} | {s["runs"]} | {label} | {m["rms_over_crlb"]:.3f} '
                         f'[{m["rms_95"][0]:.3f}, {m["rms_95"][1]:.3f}] | '
                         f'{m["nees_mean"]:.1f} [{m["nees_95"][0]:.1f}, {m["nees_95"][1]:.1f}] | '
                         f'{m["sigma_over_crlb"]:.3f} |')
    lines += ['', '| data set | bacal RMS / reference RMS | accepted | mean estimated B, μg | '
              'simulated B, μg | dwell correlation found |', '|---|---|---|---|---|---|']
    for kind, s in summary.items():
        floor = s.get('noise_floor_ug_mean')
        lines.append(f'| {kind} | {s["ratio"]:.4f} [{s["ratio_95"][0]:.4f}, '
                     f'{s["ratio_95"][1]:.4f}] | {s["accepted"]}/{s["runs"]} | '
                     f'{"-" if floor is None else f"{floor:.3f}"} | '
                     f'{s["flicker_ug_range"][0]:.2f}-{s["flicker_ug_range"][1]:.2f} | '
                     f'{s.get("correlation_applied", 0)}/{s["runs"]} |')
    lines += ['', 'Per quantity: RMS of (estimate − truth)/σ_CRLB [95 % interval] and mean '
              'reported σ/σ_CRLB, bacal (replay) and reference (told the true noise).', '']
    kinds = list(summary)
    head = '| quantity | ' + ' | '.join(f'{k} bacal RMS | {k} ref RMS | {k} bacal σ'
                                        for k in kinds)
    lines += [head + ' |', '|---' * (1 + 3 * len(kinds)) + '|']
    for name in PARAMETER_NAMES:
        cells = [name]
        for k in kinds:
            q = summary[k]['per_quantity'][name]
            b, r = q['bacal'], q['reference']
            cells += [f'{b["rms_over_crlb"]:.3f} [{b["rms_95"][0]:.2f}, {b["rms_95"][1]:.2f}]',
                      f'{r["rms_over_crlb"]:.3f}', f'{b["sigma_over_crlb"]:.3f}']
        lines.append('| ' + ' | '.join(cells) + ' |')
    extra = [(k, s) for k, s in summary.items() if 'full_covariance_crlb_over_crlb' in s]
    if extra:
        lines += ['', 'Correlation of dwells by the flicker (mean over quantities of σ / '
                  'σ_CRLB per dwell):', '',
                  '| data set | bound with the full covariance | reference, actual (sandwich) |',
                  '|---|---|---|']
        for k, s in extra:
            lines.append(f'| {k} | {s["full_covariance_crlb_over_crlb"]:.3f} | '
                         f'{s["reference_actual_over_crlb"]:.3f} |')
    lines += ['', 'σ_CRLB: the Cramér–Rao bound of each recording for its true per-dwell noise '
              '(white N²/T, the variance of the flicker components averaged over the dwell, the '
              'table term), dwells independent. Reference: the same estimator on the same dwells '
              'told that noise. bacal: `replay` as shipped (white noise pooled over the dwells, '
              'flicker floor estimated from the dwell-to-dwell scatter, the residuals tested for '
              'dependence between neighbouring dwells and, where it is found, σ from the '
              'covariance that includes it: `method.noise`). The flicker of the simulator '
              '(Gauss-Markov components up to 300 s) correlates neighbouring dwells, which no '
              'independent-dwell weighting represents: the last table shows the bound with the '
              'full covariance and what the reference (dwells independent) actually achieves; '
              "its NEES above 24 is that correlation, and bacal's σ above 1 on the flicker set "
              'is the part of it the residuals reveal.']
    lines += ['', 'Mean time per recording: ' + ', '.join(
        f'{k} simulate+write {s["sim_s_mean"]:.1f} s, replay {s["replay_s_mean"]:.1f} s'
        for k, s in summary.items()) + '.']
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; write bench/efficiency.md and .json."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--runs', type=int, default=100, help='recordings per data set')
    p.add_argument('--quick', action='store_true', help='12 recordings per data set')
    p.add_argument('--seed', type=int, default=13000)
    p.add_argument('--sets', nargs='+', default=list(DATA_SETS), choices=list(DATA_SETS))
    p.add_argument('--no-write', action='store_true', help='print, do not write the results')
    args = p.parse_args(argv)
    n = 12 if args.quick else args.runs
    summary: dict[str, dict[str, Any]] = {}
    with tempfile.TemporaryDirectory(prefix='bacal-efficiency-') as tmp:
        for kind in args.sets:
            results = []
            for i in range(n):
                results.append(one(kind, args.seed + i, Path(tmp), full=i < 10))
                r = results[-1]
                print(f'{kind} {i + 1}/{n}: sim {r["sim_s"]:.1f} s, replay {r["replay_s"]:.1f} s,'
                      f' {r["n_dwells"]} dwells, B {r["provenance"]}', file=sys.stderr)
            summary[kind] = summarize(results)
    md = markdown(summary)
    print(md)
    if not args.no_write:
        benchlib.write_results('efficiency', summary, md,
                               title='Efficiency and honest σ through replay')
    return 0


if __name__ == '__main__':
    sys.exit(main())

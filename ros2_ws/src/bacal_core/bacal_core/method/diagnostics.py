"""Diagnostics and acceptance tests of an estimate (docs/method.md §4.8).

- residuals per dwell and channel (the thesis's Fig. 3 "невязки") and their RMS per face;
- χ² against its degrees of freedom, with the p-value and the 99 % limit;
- redundant-pair consistency: m_z, b_z, k_z, k_xz, k_yz and b_x + g c χ estimated separately on
  each face must agree (z-scores from the per-face coefficient covariances);
- the X/Z bias-jump test of bias continuity between the two set-ups (§3.2);
- 3φ/4φ harmonics of the residuals (unmodelled K₃, orientation-dependent effects, encoder);
- the control test: residuals at given tilts with the final parameters against 1″·g.

The per-face coefficients of the residuals are fitted with ``kalman`` (information form), the
same step (a) the estimator uses; the bias jumps and the harmonics are fitted jointly with all
the estimated parameters (`extended_fit`), so the parameters cannot absorb part of them.
The tests share that joint fit and the residual bookkeeping, which is why they stay in one
module of slightly over 500 lines.
"""

from dataclasses import dataclass, field
import math
from typing import Any, Sequence

import numpy as np
import numpy.typing as npt
from scipy import stats

from bacal_core.method import kalman
from bacal_core.method.solver import Estimate
from bacal_core.model import Stand
from bacal_core.parameters import DRIFT_NAMES, jump_names
from bacal_core.run.dwell import Dwell, RunData
from bacal_core.units import ARCSEC, G0, UG

Array = npt.NDArray[np.float64]

CHANNELS = ('x', 'y', 'z')
#: χ² acceptance level of docs/method.md §4.8 item 1.
CHI2_LEVEL = 0.99
#: |z| above which a redundant pair or a bias jump is flagged (docs/method.md §4.8 item 3: 3σ).
Z_LIMIT = 3.0
#: p-value below which a residual harmonic is significant.
HARMONIC_ALPHA = 0.01
#: Control-test tilts of docs/method.md §4.8 item 5, deg (each face).
CONTROL_ANGLES_DEG: tuple[float, ...] = (-15.0, -10.0, -5.0, 0.0, 5.0, 10.0, 15.0,
                                         165.0, 170.0, 175.0, 180.0, 185.0, 190.0, 195.0)
#: Control-test limit in arcsec of tilt times g (docs/method.md §4.8 item 5).
CONTROL_LIMIT_ARCSEC = 1.0
_NB = 5  # columns of the degree-2 basis per channel: 1, sin, cos, sin 2, cos 2


class DiagnosticsError(ValueError):
    """Diagnostics cannot be formed (inconsistent run and estimate, too few dwells)."""


@dataclass
class PairTest:
    """One redundant pair: the same quantity estimated on face 1 and on face 2.

    Attributes
    ----------
    name, unit : str
    difference : float
        Face 2 minus face 1 of the residual combination, ``unit``.
    sigma : float
        1σ of the difference, ``unit``.
    z : float
        difference / sigma.
    """

    name: str
    unit: str
    difference: float
    sigma: float

    @property
    def z(self) -> float:
        """Return the z-score of the difference."""
        return self.difference / self.sigma

    @property
    def ok(self) -> bool:
        """Return whether |z| ≤ `Z_LIMIT`."""
        return abs(self.z) <= Z_LIMIT

    def as_dict(self) -> dict[str, Any]:
        """Return plain numbers for the calibration file."""
        return {'difference': self.difference, 'sigma': self.sigma, 'z': self.z,
                'unit': self.unit, 'ok': self.ok}


@dataclass
class HarmonicTest:
    """Amplitude of one residual harmonic n φ on one face and channel.

    Attributes
    ----------
    face, order : int
    channel : str
    sin_ug, cos_ug : float
        Fitted coefficients, μg.
    amplitude_ug : float
        hypot(sin, cos), μg.
    statistic : float
        xᵀ P⁻¹ x of the (sin, cos) pair, χ²(2) under no harmonic.
    p_value : float
    """

    face: int
    order: int
    channel: str
    sin_ug: float
    cos_ug: float
    statistic: float

    @property
    def amplitude_ug(self) -> float:
        """Return the amplitude, μg."""
        return math.hypot(self.sin_ug, self.cos_ug)

    @property
    def p_value(self) -> float:
        """Return the p-value of the amplitude under 'no harmonic'."""
        return float(stats.chi2.sf(self.statistic, 2))

    @property
    def significant(self) -> bool:
        """Return whether p < `HARMONIC_ALPHA`."""
        return self.p_value < HARMONIC_ALPHA

    def as_dict(self) -> dict[str, Any]:
        """Return plain numbers for the calibration file."""
        return {'amplitude_ug': self.amplitude_ug, 'sin_ug': self.sin_ug, 'cos_ug': self.cos_ug,
                'p_value': self.p_value, 'significant': self.significant}


@dataclass
class ControlTest:
    """Residuals at the control tilts with the final parameters (docs/method.md §4.8 item 5).

    Attributes
    ----------
    face : (M,) ndarray of int
    phi : (M,) ndarray
        Table readings, rad.
    residuals_ug : (M, 3) ndarray
        y − ŷ, μg.
    limit_ug : float
        1″ × g_loc in μg.
    source : str
        Where the dwells come from ('control dwells' or 'calibration dwells (in-sample)').
    """

    face: Array
    phi: Array
    residuals_ug: Array
    limit_ug: float
    source: str

    @property
    def max_abs_ug(self) -> Array:
        """Return max |residual| per channel x, y, z, μg."""
        return np.max(np.abs(self.residuals_ug), axis=0)

    @property
    def passed(self) -> bool:
        """Return whether both horizontal channels stay within the limit."""
        return bool(np.all(self.max_abs_ug[:2] <= self.limit_ug))

    def as_list(self) -> list[dict[str, Any]]:
        """Return per dwell {face, phi_deg, ug} for the calibration file."""
        return [{'face': int(f), 'phi_deg': math.degrees(float(p)),
                 'ug': [float(v) for v in r]}
                for f, p, r in zip(self.face, self.phi, self.residuals_ug)]

    def summary(self) -> dict[str, Any]:
        """Return the limit, max |residual| and the verdict."""
        return {'limit_ug': self.limit_ug, 'max_abs_ug': [float(v) for v in self.max_abs_ug],
                'passed': self.passed, 'source': self.source, 'n_dwells': int(self.face.size)}


@dataclass
class Diagnostics:
    """All acceptance tests of one estimate.

    Attributes
    ----------
    face, phi : (N,) ndarrays
        Per dwell, run order.
    residuals_ug : (N, 3) ndarray
        y − h, μg.
    normalized : (N, 3) ndarray
        Residual over √diag R_k.
    chi2 : float
    dof : int
    redundant_pairs : dict name -> PairTest
    bias_jump : dict channel -> dict
        value_ug, sigma_ug, z, flagged and the source (see `bias_jump_test`).
    harmonics : list of HarmonicTest
    control : ControlTest or None
    notes : list of str
        What could not be tested and why.
    """

    face: Array
    phi: Array
    residuals_ug: Array
    normalized: Array
    chi2: float
    dof: int
    redundant_pairs: dict[str, PairTest]
    bias_jump: dict[str, dict[str, Any]]
    harmonics: list[HarmonicTest]
    control: ControlTest | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def p_value(self) -> float:
        """Return P(χ²(dof) ≥ chi2)."""
        return float(stats.chi2.sf(self.chi2, self.dof))

    @property
    def chi2_limit(self) -> float:
        """Return the `CHI2_LEVEL` quantile of χ²(dof)."""
        return float(stats.chi2.ppf(CHI2_LEVEL, self.dof))

    @property
    def chi2_ok(self) -> bool:
        """Return whether χ² is below its 99 % limit."""
        return self.chi2 <= self.chi2_limit

    def residual_rms_ug(self, face: int) -> Array:
        """Return the residual RMS per channel on ``face``, (3,), μg."""
        sel = self.face == face
        return np.sqrt(np.mean(self.residuals_ug[sel] ** 2, axis=0))

    def consistency(self) -> dict[str, float]:
        """Return name -> z-score of every pair and bias-jump test (flat, for reports)."""
        out = {name: pair.z for name, pair in self.redundant_pairs.items()}
        for ch, jump in self.bias_jump.items():
            out[f'jump_b_{ch}'] = jump['z']
        return out

    def as_dict(self) -> dict[str, Any]:
        """Return the ``diagnostics`` section content (without iterations)."""
        faces = sorted({int(f) for f in self.face})
        out: dict[str, Any] = {
            'chi2': self.chi2, 'dof': self.dof, 'p_value': self.p_value,
            'chi2_limit_99': self.chi2_limit, 'chi2_ok': self.chi2_ok,
            'residual_rms_ug': {f'face{j}': [float(v) for v in self.residual_rms_ug(j)]
                                for j in faces},
            'consistency': self.consistency(),
            'redundant_pairs': {n: p.as_dict() for n, p in self.redundant_pairs.items()},
            'bias_jump': self.bias_jump,
            'harmonics': {f'face{h.face}_{h.channel}_{h.order}phi': h.as_dict()
                          for h in self.harmonics},
            'notes': list(self.notes),
        }
        if self.control is not None:
            out['control_test'] = self.control.summary()
        return out


def _noise(estimate: Estimate, n: int) -> Array:
    W = np.asarray(estimate.noise_weights, dtype=float)
    if W.shape != (n, 3, 3):
        raise DiagnosticsError(f'estimate.noise_weights has shape {W.shape}, the run has {n} '
                               'dwells')
    return np.linalg.inv(W)


def _face_fit(phi: Array, r: Array, R: Array, degree: int) -> kalman.CoefficientFit:
    return kalman.information_fit(kalman.face_design(phi, degree=degree), r, R)


def _pair_weights(g: float, s: float, c: float) -> dict[str, tuple[str, dict[int, Array]]]:
    """Return name -> (unit, per-face weights on the 15 coefficients), docs/method.md §4.5 (b1)."""
    def w(entries: dict[int, float]) -> Array:
        v = np.zeros(3 * _NB)
        for i, x in entries.items():
            v[i] = x
        return v
    X, Y, Z = 0, _NB, 2 * _NB
    return {
        'm_z': ('ppm', {1: w({Z + 2: 1 / g}), 2: w({Z + 2: 1 / g})}),
        'k_z': ('ug/g2', {1: w({Z + 4: 2 / g ** 2}), 2: w({Z + 4: 2 / g ** 2})}),
        'b_z': ('ug', {1: w({Z: 1.0}), 2: w({Z: 1.0})}),
        'k_xz': ('ug/g2', {1: w({X + 3: 2 / (g * g * s)}), 2: w({X + 3: -2 / (g * g * s)})}),
        'k_yz': ('ug/g2', {1: w({Y + 3: 2 / (g * g * c)}), 2: w({Y + 3: 2 / (g * g * c)})}),
        'b_x_plus_gc_chi': ('ug', {1: w({X: 1.0, X + 4: 1.0}), 2: w({X: 1.0, X + 4: 1.0})}),
    }


def evaluate(run: RunData, estimate: Estimate, control: Sequence[Dwell] | None = None,
             control_source: str = 'control dwells') -> Diagnostics:
    """Run every diagnostic of docs/method.md §4.8 on an estimate of ``run``.

    Parameters
    ----------
    run : RunData
        The run the estimate was made from.
    estimate : solver.Estimate
        Uses ``residuals_ug``, ``noise_weights``, ``chi2``, ``dof``, ``names``, ``value``,
        ``sigma`` and (for the control test) ``predict_ug``.
    control : sequence of Dwell, optional
        Control-test dwells. When None the calibration dwells within ±15° of 0° and 180° are
        used, marked as in-sample.
    control_source : str
        Label of ``control`` in the result.

    Returns
    -------
    Diagnostics
    """
    n = len(run.dwells)
    r = np.asarray(estimate.residuals_ug, dtype=float)
    if r.shape != (n, 3):
        raise DiagnosticsError(f'estimate.residuals_ug has shape {r.shape}, the run has {n} '
                               'dwells')
    R = _noise(estimate, n)
    face = np.array([d.face for d in run.dwells])
    phi = np.array([d.phi for d in run.dwells])
    notes: list[str] = []
    pairs = redundant_pair_tests(run, estimate, R, notes)
    jumps = bias_jump_test(run, estimate, R)
    harmonics = harmonic_tests(run, estimate, R, notes)
    if control is None:
        control_result = _in_sample_control(run, estimate)
    else:
        control_result = control_test(control, estimate, run.stand, control_source)
    normalized = r / np.sqrt(np.einsum('kii->ki', R))
    return Diagnostics(face, phi, r, normalized, float(estimate.chi2), int(estimate.dof), pairs,
                       jumps, harmonics, control_result, notes)


def redundant_pair_tests(run: RunData, estimate: Estimate, R: Array,
                         notes: list[str]) -> dict[str, PairTest]:
    """Return the redundant pairs of the residual coefficients (docs/method.md §4.8 item 3).

    Pairs that an estimated extension absorbs are skipped, and ``notes`` says so.
    """
    face = np.array([d.face for d in run.dwells])
    phi = np.array([d.phi for d in run.dwells])
    r = np.asarray(estimate.residuals_ug, dtype=float)
    stand = run.stand
    fits = {j: _face_fit(phi[face == j], r[face == j], R[face == j], 2) for j in stand.faces}
    weights = _pair_weights(stand.g_ratio, math.sin(stand.gamma), math.cos(stand.gamma))
    absorbed = set()
    if jump_names(2)[0] in estimate.names:
        absorbed |= {'b_z', 'b_x_plus_gc_chi'}
        notes.append('face-2 bias jumps are estimated: the b_x + g c chi and b_z pairs are '
                     'not redundant and are not tested')
    if DRIFT_NAMES[0] in estimate.names:
        absorbed |= {'b_z', 'b_x_plus_gc_chi'}
        notes.append('drift is estimated: the b_x + g c chi and b_z pairs are partly absorbed '
                     'by it and are not tested')
    pairs = {}
    for name, (unit, w) in weights.items():
        if name in absorbed:
            continue
        d = float(w[2] @ fits[2].x - w[1] @ fits[1].x)
        var = float(w[1] @ fits[1].P @ w[1] + w[2] @ fits[2].P @ w[2])
        pairs[name] = PairTest(name, unit, d, math.sqrt(var))
    return pairs


def harmonic_tests(run: RunData, estimate: Estimate, R: Array,
                   notes: list[str]) -> list[HarmonicTest]:
    """Return the 3φ and 4φ residual harmonics per face and channel (`extended_fit`).

    A harmonic that the angles cannot separate from the parameters is skipped with a note.
    """
    n = len(run.dwells)
    face = np.array([d.face for d in run.dwells])
    phi = np.array([d.phi for d in run.dwells])
    harmonics = []
    for j in run.stand.faces:
        sel = face == j
        for order in (3, 4):
            cols = np.zeros((n, 3, 6))
            for k in range(3):
                cols[sel, k, 2 * k] = np.sin(order * phi[sel])
                cols[sel, k, 2 * k + 1] = np.cos(order * phi[sel])
            try:
                x, P = extended_fit(run, estimate, cols, R)
            except DiagnosticsError:
                notes.append(f'face {j}: the {order}phi harmonic is not separable on these '
                             'angles')
                continue
            for k, channel in enumerate(CHANNELS):
                idx = [2 * k, 2 * k + 1]
                xc = x[idx]
                stat = float(xc @ np.linalg.solve(P[np.ix_(idx, idx)], xc))
                harmonics.append(HarmonicTest(j, order, channel, float(xc[0]), float(xc[1]),
                                              stat))
    return harmonics


def _in_sample_control(run: RunData, estimate: Estimate) -> ControlTest | None:
    """Return the control test on the calibration dwells within ±15° of 0° and 180°."""
    near = [d for d in run.dwells
            if min(abs(_wrap_deg(math.degrees(d.phi) - c)) for c in (0.0, 180.0)) <= 15.0 + 1e-6]
    if not near:
        return None
    return control_test(near, estimate, run.stand, 'calibration dwells (in-sample)')


def extended_fit(run: RunData, estimate: Estimate, extra: Array,
                 R: Array | None = None) -> tuple[Array, Array]:
    """Fit extra columns jointly with the estimate's unknowns, from the solution.

    The weighted least-squares problem of the estimate (its Jacobian at the solution, with any
    extensions) is extended by ``extra`` and solved once from the residuals: the gradient in
    the original unknowns vanishes there, so the step in the extra columns is their estimate
    given everything else is re-fitted.

    Parameters
    ----------
    run : RunData
    estimate : solver.Estimate
    extra : (N, 3, m) ndarray
        ∂y/∂(extra unknowns) per dwell and channel, μg per unit.
    R : (N, 3, 3) ndarray, optional
        Noise covariance, μg²; default the inverse of ``estimate.noise_weights``.

    Returns
    -------
    x : (m,) ndarray
        Estimates of the extra unknowns.
    P : (m, m) ndarray
        Their covariance.
    """
    n = len(run.dwells)
    R = _noise(estimate, n) if R is None else R
    W = np.linalg.inv(R)
    free = np.asarray(estimate.free, dtype=bool)
    H = np.asarray(estimate.jacobian, dtype=float)[:, free].reshape(n, 3, -1)
    Hx = np.concatenate([H, extra], axis=2)
    info = np.einsum('kai,kab,kbj->ij', Hx, W, Hx)
    grad = np.einsum('kai,kab,kb->i', Hx, W, np.asarray(estimate.residuals_ug, dtype=float))
    w, V = np.linalg.eigh(0.5 * (info + info.T))
    if w[0] <= w[-1] * 1e-13:
        raise DiagnosticsError('the extra columns are not separable from the estimated '
                               'parameters on these dwells (singular extended design)')
    P = (V / w) @ V.T
    m = extra.shape[2]
    return (P @ grad)[-m:], P[-m:, -m:]


def bias_jump_test(run: RunData, estimate: Estimate,
                   R: Array | None = None) -> dict[str, dict[str, Any]]:
    """Return the X/Z face-2 bias-jump estimates and their z-scores (docs/method.md §3.1, §3.2).

    The estimate's problem is extended by a bias jump on X and Z for the face-2 dwells
    (`extended_fit`). When the estimate already has face-2 bias jumps (χ fixed), those are
    reported but never flagged: they are parameters of the model then, and a jump (a
    power-cycled block) is what that model expects, not a continuity failure.

    Returns
    -------
    dict channel ('x', 'z') -> {value_ug, sigma_ug, z, flagged, source}
    """
    out: dict[str, dict[str, Any]] = {}
    names = list(estimate.names)
    if all(f'jump2_b_{ch}' in names for ch in ('x', 'z')):
        for ch in ('x', 'z'):
            i = names.index(f'jump2_b_{ch}')
            value, sigma = float(estimate.value[i]), float(estimate.sigma[i])
            out[ch] = {'value_ug': value, 'sigma_ug': sigma, 'z': value / sigma,
                       'flagged': False, 'source': f'estimated jump2_b_{ch}'}
        return out
    n = len(run.dwells)
    face2 = np.array([d.face == 2 for d in run.dwells])
    Hj = np.zeros((n, 3, 2))
    Hj[face2, 0, 0] = 1.0
    Hj[face2, 2, 1] = 1.0
    x, P = extended_fit(run, estimate, Hj, R)
    for k, ch in enumerate(('x', 'z')):
        value, sigma = float(x[k]), float(math.sqrt(P[k, k]))
        out[ch] = {'value_ug': value, 'sigma_ug': sigma, 'z': value / sigma,
                   'flagged': bool(abs(value / sigma) > Z_LIMIT),
                   'source': 'face-2 X/Z bias jumps added to the weighted least squares'}
    return out


def _wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


def control_test(dwells: Sequence[Dwell], estimate: Estimate, stand: Stand,
                 source: str = 'control dwells') -> ControlTest:
    """Return the residuals of ``dwells`` with the final parameters (docs/method.md §4.8 item 5).

    Parameters
    ----------
    dwells : sequence of Dwell
        Averaged control tilts (e.g. `CONTROL_ANGLES_DEG` on each face).
    estimate : solver.Estimate
        Its ``predict_ug`` gives ŷ including any estimated drift or bias jumps.
    stand : model.Stand
    source : str

    Raises
    ------
    DiagnosticsError
        No dwells.
    """
    if not dwells:
        raise DiagnosticsError('control test: no dwells given')
    sub = RunData(list(dwells), stand)
    y = np.array([d.y for d in dwells]) / (UG * G0)
    r = y - estimate.predict_ug(sub)
    limit = CONTROL_LIMIT_ARCSEC * ARCSEC * stand.g_ratio / UG
    return ControlTest(np.array([d.face for d in dwells]), np.array([d.phi for d in dwells]), r,
                       limit, source)

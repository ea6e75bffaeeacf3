"""Writer and strict reader of the calibration file ``bacal-calibration/1``.

The file is YAML (docs/interface.md §3). Required top-level keys, in this order:

``format``
    the literal ``bacal-calibration/1``.
``parameters``
    flat map ``name: {value, sigma, unit}`` in reporting units (docs/method.md §1.1); ``sigma`` is
    the total 1σ including the consider terms of docs/method.md §6.2.
``alignment``
    ``{C_stand_block: 3x3}``: C_{O<-O_k}, v_stand = C v_block.
``checksum``
    the last line, ``checksum: sha256:<hex>``: SHA-256 of the UTF-8 bytes of everything before
    that line. Any edit of the file above it invalidates the file.

Optional sections (docs/method.md §8.3), in this order when present: ``acceptance`` (``status``
``accepted`` or ``not_accepted`` and the ``reasons``, one line per failed check; a file without
it is not accepted, reason ``no acceptance status``), ``model`` (A, A⁻¹, C_k A⁻¹),
``stand``, ``run``, ``estimator``, ``covariance``, ``accuracy`` (requirements and the one
verdict of the calibration: ``checks`` label -> bool, ``failed`` labels, ``passed``),
``alternative`` (only when a face-2 bias jump was flagged with χ estimated: the χ-fixed
estimate of the same run, ``reason``, ``options`` {chi_mode: fixed, chi_arcsec,
chi_sigma_arcsec}, ``parameters`` as above with ``jump2_b_*``, ``chi2``, ``dof`` and its
``verdict`` {status, reasons}; the file's own parameters stay the χ-estimated ones),
``envelope`` (``cap_10deg``/``cap_45deg``: max_ug, rms_ug per axis), ``diagnostics``,
``residuals`` (per dwell: face, phi_deg, ug), ``control_test`` (same shape), ``provenance``.

Only an accepted calibration gives a `Compensator` unless the caller takes a non-accepted one
explicitly (``accept_unaccepted=True``).
"""

from dataclasses import dataclass, field
import hashlib
import math
from pathlib import Path
import re
from typing import Any, Mapping

import numpy as np
import yaml

from bacal_core.compensation import Compensator, DEFAULT_PASSES
from bacal_core.files.yamlio import brief, parse_yaml, read_source, YamlSourceError
from bacal_core.geometry import check_rotation
from bacal_core.model import Parameters
from bacal_core.parameters import FAMILY, PARAMETER_NAMES, REPORT_UNITS

FORMAT = 'bacal-calibration/1'
OPTIONAL_SECTIONS = ('acceptance', 'model', 'stand', 'run', 'estimator', 'covariance', 'accuracy',
                     'alternative', 'envelope', 'diagnostics', 'residuals', 'control_test',
                     'provenance')
#: Largest accepted max |C Cᵀ − I| of ``C_stand_block`` (1e-8 rad ≈ 0.002″).
ORTHONORMAL_TOL = 1e-8
ACCEPTED, NOT_ACCEPTED = 'accepted', 'not_accepted'
#: The reason given for a file written before the ``acceptance`` section existed.
NO_STATUS = 'no acceptance status'
#: The keys of the ``alternative`` section and the face-2 bias jumps its parameters must hold.
ALTERNATIVE_KEYS = {'reason', 'options', 'parameters', 'chi2', 'dof', 'verdict'}
JUMP_NAMES = ('jump2_b_x', 'jump2_b_y', 'jump2_b_z')

_CHECKSUM_LINE = re.compile(r'^checksum: *(\S*) *$')


class CalibrationFileError(ValueError):
    """The calibration file is malformed; the message names the key and the offending value."""


class NotAcceptedError(ValueError):
    """A compensation was asked of a calibration that was not accepted; the message says why."""


@dataclass
class Calibration:
    """A calibration file read back: parameters in reporting units and the alignment.

    Attributes
    ----------
    values, sigmas : dict[str, float]
        Parameter values and total 1σ in reporting units, by name.
    units : dict[str, str]
        Reporting unit of each parameter.
    C_stand_block : numpy.ndarray, shape (3, 3)
        C_{O<-O_k}, orthonormal.
    sections : dict
        The optional sections as parsed YAML.
    checksum : str
        ``sha256:<hex>`` as found in (and verified against) the file.
    """

    values: dict[str, float]
    sigmas: dict[str, float]
    units: dict[str, str]
    C_stand_block: np.ndarray
    sections: dict[str, Any] = field(default_factory=dict)
    checksum: str = ''

    @property
    def names(self) -> list[str]:
        """Return the parameter names in file order."""
        return list(self.values)

    @property
    def status(self) -> str:
        """Return `ACCEPTED` or `NOT_ACCEPTED` (also for a file without ``acceptance``)."""
        section = self.sections.get('acceptance')
        return NOT_ACCEPTED if section is None else str(section['status'])

    @property
    def accepted(self) -> bool:
        """Return whether the calibration was accepted."""
        return self.status == ACCEPTED

    @property
    def reasons(self) -> list[str]:
        """Return why it was not accepted (`NO_STATUS` for an old file), empty when accepted."""
        section = self.sections.get('acceptance')
        return [NO_STATUS] if section is None else list(section['reasons'])

    def to_parameters(self) -> Parameters:
        """Return model parameters equivalent to the file for ``model.predict``.

        The mounting rotation is carried entirely by ``R_n = C_stand_block`` and ``e`` is zero,
        which gives the same ``C_{F1<-O} = R_n Exp(e)`` as the estimator's pair.
        """
        report = {name: self.values[name] for name in PARAMETER_NAMES}
        for name in FAMILY['e'].names:
            report[name] = 0.0
        return Parameters.from_report(report, R_n=self.C_stand_block.copy())

    def compensator(self, C_G_O: np.ndarray | None = None, passes: int = DEFAULT_PASSES,
                    accept_unaccepted: bool = False) -> Compensator:
        """Return the INS-side compensation of this calibration (`compensation.Compensator`).

        Parameters
        ----------
        C_G_O : (3, 3) ndarray, optional
            C_{G<-O}, the factory stand-to-gyro-unit alignment; identity if not given.
        passes : int
            Fixed-point passes for the nonlinearity.
        accept_unaccepted : bool
            Also compensate with a calibration that was not accepted (analysis, never flight).

        Raises
        ------
        NotAcceptedError
            The calibration was not accepted and ``accept_unaccepted`` is False.
        """
        if not (self.accepted or accept_unaccepted):
            raise NotAcceptedError('calibration not accepted (' + '; '.join(self.reasons)
                                   + '); recalibrate, or pass accept_unaccepted=True to use '
                                   'it anyway')
        return Compensator(self.to_parameters(), self.C_stand_block, C_G_O, passes)


def _plain(value: Any, where: str) -> Any:
    """Convert numpy scalars and arrays (also nested) into plain Python for YAML.

    Raises CalibrationFileError naming ``where`` for a value YAML cannot carry plainly.
    """
    if isinstance(value, np.ndarray):
        return _plain(value.tolist(), where)
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Mapping):
        return {str(k): _plain(v, f'{where}.{k}') for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v, f'{where}[{i}]') for i, v in enumerate(value)]
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise CalibrationFileError(f'{where}: cannot write a value of type {type(value).__name__} '
                               f'({value!r}); give plain numbers, strings, lists or mappings')


def _check_finite_tree(value: Any, where: str) -> None:
    if isinstance(value, float) and not math.isfinite(value):
        raise CalibrationFileError(f'{where}: non-finite value {value!r} cannot be written')
    if isinstance(value, Mapping):
        for k, v in value.items():
            _check_finite_tree(v, f'{where}.{k}')
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _check_finite_tree(v, f'{where}[{i}]')


def checksum_of(body: str) -> str:
    """Return ``sha256:<hex>`` of the UTF-8 bytes of ``body`` (the file above the checksum)."""
    return 'sha256:' + hashlib.sha256(body.encode('utf-8')).hexdigest()


def format_calibration(parameters: Mapping[str, tuple[float, float]],
                       C_stand_block: np.ndarray,
                       sections: Mapping[str, Any] | None = None) -> str:
    """Return the text of a ``bacal-calibration/1`` file.

    Parameters
    ----------
    parameters : mapping name -> (value, sigma)
        Reporting units; the 24 names of ``PARAMETER_NAMES`` first, then extensions.
    C_stand_block : array_like, shape (3, 3)
        C_{O<-O_k}.
    sections : mapping, optional
        Optional sections by name (see ``OPTIONAL_SECTIONS``); numpy values are converted.

    Raises
    ------
    CalibrationFileError
        A value is non-finite, a name has no reporting unit, or a section is unknown.
    """
    params: dict[str, dict[str, Any]] = {}
    for name, (value, sigma) in parameters.items():
        if name not in REPORT_UNITS:
            raise CalibrationFileError(f'parameters.{name}: no reporting unit known for it')
        params[name] = {'value': float(value), 'sigma': float(sigma),
                        'unit': REPORT_UNITS[name]}
    C = np.asarray(C_stand_block, dtype=float)
    if C.shape != (3, 3):
        raise CalibrationFileError(f'alignment.C_stand_block: shape {C.shape}, expected (3, 3)')
    doc: dict[str, Any] = {'format': FORMAT, 'parameters': params,
                           'alignment': {'C_stand_block': C.tolist()}}
    for name, content in (sections or {}).items():
        if name not in OPTIONAL_SECTIONS:
            raise CalibrationFileError(f'{name}: unknown section (known: {OPTIONAL_SECTIONS})')
        doc[name] = _plain(content, name)
    _check_finite_tree(doc, 'calibration')
    body = ('# bacal calibration file; format and units: docs/interface.md §3, docs/method.md '
            '§1-§2, §8.\n')
    body += yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, allow_unicode=True,
                           width=99)
    return body + f'checksum: {checksum_of(body)}\n'


def _name(key: Any) -> str:
    """Return a mapping key as a message names it: a short string as it is, else bounded."""
    return key if isinstance(key, str) and len(key) <= 80 else brief(key)


def _fail(key: str, problem: str) -> CalibrationFileError:
    return CalibrationFileError(f'{key}: {problem}')


def _finite_number(value: Any, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _fail(key, f'expected a number, got {brief(value)}')
    try:
        number = float(value)
    except OverflowError:
        raise _fail(key, f'{brief(value)} is too large for a float') from None
    if not math.isfinite(number):
        raise _fail(key, f'non-finite value {value!r}')
    return number


def _split_checksum(text: str) -> tuple[str, str]:
    lines = text.splitlines(keepends=True)
    while lines and not lines[-1].strip():
        lines.pop()
    if not lines:
        raise _fail('checksum', 'empty file')
    match = _CHECKSUM_LINE.match(lines[-1].rstrip('\r\n'))
    if match is None:
        raise _fail('checksum', 'missing: the last line must be "checksum: sha256:<hex>"')
    return ''.join(lines[:-1]), match.group(1)


def read_calibration(source: str | Path) -> Calibration:
    """Read and validate a calibration file strictly.

    Parameters
    ----------
    source : str or pathlib.Path
        The file text, or a path (a ``Path``, or a string without a newline naming a file).

    Returns
    -------
    Calibration

    Raises
    ------
    CalibrationFileError
        Wrong or missing format, unknown section, missing or unknown parameter, wrong unit,
        non-finite value, negative sigma, malformed or non-orthonormal ``C_stand_block``, a
        malformed ``acceptance`` or ``alternative`` section, missing checksum or checksum
        mismatch. The message names the key.
    """
    try:
        text, name = read_source(source, 'calibration')
        body, found = _split_checksum(text)
        doc = parse_yaml(body, name)
    except YamlSourceError as exc:
        raise CalibrationFileError(str(exc)) from None
    return calibration_from_document(doc, body, found)


def calibration_from_document(doc: Any, body: str, found: str) -> Calibration:
    """Check a parsed calibration file (`read_calibration` after the YAML parse).

    Parameters
    ----------
    doc : Any
        The parsed YAML above the checksum line.
    body : str
        The text above the checksum line, which ``found`` must be the checksum of.
    found : str
        The checksum the file gives.

    Raises
    ------
    CalibrationFileError
        As `read_calibration`.
    """
    if not isinstance(doc, dict):
        raise _fail('format', f'the file is not a YAML mapping but {type(doc).__name__}')
    if 'format' not in doc:
        raise _fail('format', f'missing (expected {FORMAT!r})')
    if doc['format'] != FORMAT:
        raise _fail('format', f'{brief(doc["format"])} is not {FORMAT!r}')
    expected = checksum_of(body)
    if found != expected:
        raise _fail('checksum', f'mismatch: file says {found!r}, content hashes to {expected!r}')
    for key in doc:
        if key not in ('format', 'parameters', 'alignment', *OPTIONAL_SECTIONS):
            raise _fail(_name(key), 'unknown section')
    values, sigmas, units = _read_parameters(doc.get('parameters'))
    C = _read_alignment(doc.get('alignment'))
    sections = {k: doc[k] for k in OPTIONAL_SECTIONS if k in doc}
    if 'acceptance' in sections:
        _check_acceptance(sections['acceptance'])
    if 'alternative' in sections:
        _check_alternative(sections['alternative'])
    return Calibration(values=values, sigmas=sigmas, units=units, C_stand_block=C,
                       sections=sections, checksum=found)


def _check_acceptance(section: Any, where: str = 'acceptance') -> None:
    if not isinstance(section, dict) or set(section) != {'status', 'reasons'}:
        raise _fail(where, f'expected {{status, reasons}}, got {brief(section)}')
    status, reasons = section['status'], section['reasons']
    if status not in (ACCEPTED, NOT_ACCEPTED):
        raise _fail(f'{where}.status', f'{brief(status)} is neither {ACCEPTED!r} nor '
                    f'{NOT_ACCEPTED!r}')
    if not isinstance(reasons, list) or not all(isinstance(r, str) and r for r in reasons):
        raise _fail(f'{where}.reasons', f'expected a list of non-empty strings, got '
                    f'{brief(reasons)}')
    if (status == ACCEPTED) == bool(reasons):
        raise _fail(f'{where}.reasons', f'{len(reasons)} reason(s) with status {status!r}: '
                    'an accepted calibration has none, a not accepted one at least one')


def _check_alternative(section: Any) -> None:
    if not isinstance(section, dict) or set(section) != ALTERNATIVE_KEYS:
        raise _fail('alternative', f'expected {{{", ".join(sorted(ALTERNATIVE_KEYS))}}}, got '
                    f'{brief(section)}')
    if not isinstance(section['reason'], str) or not section['reason']:
        raise _fail('alternative.reason', f'expected a non-empty string, got '
                    f'{brief(section["reason"])}')
    options = section['options']
    if (not isinstance(options, dict)
            or set(options) != {'chi_mode', 'chi_arcsec', 'chi_sigma_arcsec'}
            or options['chi_mode'] != 'fixed'):
        raise _fail('alternative.options', 'expected {chi_mode: fixed, chi_arcsec, '
                    f'chi_sigma_arcsec}}, got {brief(options)}')
    _finite_number(options['chi_arcsec'], 'alternative.options.chi_arcsec')
    if _finite_number(options['chi_sigma_arcsec'], 'alternative.options.chi_sigma_arcsec') < 0:
        raise _fail('alternative.options.chi_sigma_arcsec',
                    f'negative sigma {options["chi_sigma_arcsec"]!r}')
    values, _, _ = _read_parameters(section['parameters'], 'alternative.parameters')
    missing = [name for name in JUMP_NAMES if name not in values]
    if missing:
        raise _fail('alternative.parameters', f'a χ-fixed estimate without {", ".join(missing)}')
    for key in ('chi2', 'dof'):
        if _finite_number(section[key], f'alternative.{key}') < 0:
            raise _fail(f'alternative.{key}', f'negative {brief(section[key])}')
    _check_acceptance(section['verdict'], 'alternative.verdict')


def _read_parameters(params: Any, where: str = 'parameters'
                     ) -> tuple[dict[str, float], dict[str, float], dict[str, str]]:
    if not isinstance(params, dict):
        raise _fail(where, f'missing or not a mapping: {brief(params)}')
    missing = [name for name in PARAMETER_NAMES if name not in params]
    if missing:
        raise _fail(where, f'missing parameter(s) {", ".join(missing)}')
    values: dict[str, float] = {}
    sigmas: dict[str, float] = {}
    units: dict[str, str] = {}
    for name, entry in params.items():
        key = f'{where}.{_name(name)}'
        if name not in REPORT_UNITS:
            raise _fail(key, 'unknown parameter')
        if not isinstance(entry, dict) or set(entry) != {'value', 'sigma', 'unit'}:
            raise _fail(key, f'expected {{value, sigma, unit}}, got {brief(entry)}')
        if entry['unit'] != REPORT_UNITS[name]:
            raise _fail(f'{key}.unit', f'wrong unit {brief(entry["unit"])}, expected '
                        f'{REPORT_UNITS[name]!r}')
        values[name] = _finite_number(entry['value'], f'{key}.value')
        sigma = _finite_number(entry['sigma'], f'{key}.sigma')
        if sigma < 0:
            raise _fail(f'{key}.sigma', f'negative sigma {sigma!r}')
        sigmas[name] = sigma
        units[name] = entry['unit']
    return values, sigmas, units


def _read_alignment(alignment: Any) -> np.ndarray:
    key = 'alignment.C_stand_block'
    if not isinstance(alignment, dict) or 'C_stand_block' not in alignment:
        raise _fail(key, f'missing (alignment is {brief(alignment)})')
    if set(alignment) != {'C_stand_block'}:
        extra = sorted(brief(k) for k in set(alignment) - {'C_stand_block'})
        raise _fail('alignment', f'unknown key(s) {", ".join(extra)}')
    rows = alignment['C_stand_block']
    if (not isinstance(rows, list) or len(rows) != 3
            or not all(isinstance(r, list) and len(r) == 3 for r in rows)):
        raise _fail(key, f'expected a 3x3 list of lists, got {brief(rows)}')
    C = np.array([[_finite_number(v, f'{key}[{i}][{j}]') for j, v in enumerate(r)]
                  for i, r in enumerate(rows)])
    if np.max(np.abs(C)) > 1.0 + ORTHONORMAL_TOL:
        raise _fail(key, f'an element of magnitude {np.max(np.abs(C)):g} > 1: not a rotation '
                    'matrix')
    try:
        return check_rotation(key, C, ORTHONORMAL_TOL)
    except ValueError as exc:
        raise CalibrationFileError(str(exc)) from None

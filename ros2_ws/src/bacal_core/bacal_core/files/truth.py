"""The virtual stand's truth file (``truth.yaml``, ``bacal-truth/1``): written and read here.

The simulator writes what it simulated (`Truth.to_yaml`); the report compares a calibration with
it (`read_truth`). Sections:

- ``parameters``: name → {value, unit} in the calibration file's names and reporting units (the
  24, then any drift rates d_* and turn-on bias jumps jump2_b_*); e_* are relative to
  ``alignment.R_n``;
- ``alignment``: ``C_stand_block`` = R_n Exp(e) (the frame-independent truth), ``R_n`` (the
  nominal mounting), ``mounting_nominal_deg`` and ``rotvec_arcsec`` = Log(C_stand_block);
- ``stand``: the true stand (``gamma_deg``, ``delta_arcsec``, ``level_arcsec``,
  ``g_local_mps2``, ``chi_arcsec``); ``known``: the stand as the estimator is told it
  (docs/interface.md §2 names);
- anything else (scenario, seed, injected errors, faults, devices, plan) is carried as given.

A reader needs only ``parameters`` (or numbers at the top level) for the estimate-against-truth
table; the noise-free control test also needs ``alignment.R_n`` and ``stand``.
"""

from dataclasses import dataclass, field
import math
from typing import Any, Mapping

import numpy as np
import numpy.typing as npt
import yaml

from bacal_core.files.yamlio import load_mapping, plain, Source, YamlSourceError
from bacal_core.geometry import check_rotation, log_so3
from bacal_core.model import Parameters, Stand
from bacal_core.parameters import PARAMETER_NAMES, REPORT_UNITS
from bacal_core.units import ARCSEC

Array = npt.NDArray[np.float64]

FORMAT = 'bacal-truth/1'
#: Largest max |CᵀC − I| of a truth alignment matrix.
ROTATION_TOL = 1e-8


class TruthError(ValueError):
    """A truth document that cannot be used; the message names the key."""


@dataclass(frozen=True)
class Truth:
    """
    What the virtual stand simulated.

    Attributes
    ----------
    parameters : dict of str to float
        Name → true value, reporting units.
    C_stand_block, R_n : numpy.ndarray or None
        (3, 3) true C_{O←O_k} and the nominal mounting the e_* refer to.
    mounting_nominal_deg : tuple of float or None
        The nominal mounting angles R_n was built from [deg].
    stand, known : dict or None
        The true stand and the stand as the estimator is told it (module text).
    sections : dict
        Every other section, as given.
    """

    parameters: dict[str, float]
    C_stand_block: Array | None = None
    R_n: Array | None = None
    mounting_nominal_deg: tuple[float, ...] | None = None
    stand: dict[str, Any] | None = None
    known: dict[str, Any] | None = None
    sections: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """Return the truth document as plain YAML types."""
        alignment: dict[str, Any] = {}
        if self.C_stand_block is not None:
            alignment['C_stand_block'] = self.C_stand_block
        if self.R_n is not None:
            alignment['R_n'] = self.R_n
        if self.mounting_nominal_deg is not None:
            alignment['mounting_nominal_deg'] = list(self.mounting_nominal_deg)
        if self.C_stand_block is not None:
            alignment['rotvec_arcsec'] = log_so3(self.C_stand_block) / ARCSEC
        doc: dict[str, Any] = {'format': FORMAT, **self.sections}
        doc['parameters'] = {n: {'value': float(v), 'unit': REPORT_UNITS[n]}
                             if n in REPORT_UNITS else {'value': float(v)}
                             for n, v in self.parameters.items()}
        doc['alignment'] = alignment
        for key in ('stand', 'known'):
            if getattr(self, key) is not None:
                doc[key] = getattr(self, key)
        return plain(doc)

    def to_yaml(self) -> str:
        """Return the ``truth.yaml`` text."""
        return yaml.safe_dump(self.to_dict(), sort_keys=False)

    def true_parameters(self) -> Parameters:
        """Return the true block (the 24 and R_n); `TruthError` naming what is missing."""
        missing = [n for n in PARAMETER_NAMES if n not in self.parameters]
        if missing:
            raise TruthError(f'truth.parameters: missing {", ".join(missing)}')
        if self.R_n is None:
            raise TruthError('truth.alignment.R_n: missing (the nominal mounting of the truth)')
        return Parameters.from_report({n: self.parameters[n] for n in PARAMETER_NAMES},
                                      R_n=self.R_n)

    def true_stand(self) -> Stand:
        """Return the true stand (with χ unknown to the model); `TruthError` naming the key."""
        section = self.stand
        if section is None:
            raise TruthError('truth.stand: missing (the true stand quantities)')
        try:
            return Stand.from_report(gamma_deg=section['gamma_deg'],
                                     delta_arcsec=section['delta_arcsec'],
                                     level_arcsec=tuple(section['level_arcsec']),
                                     g_local_mps2=section['g_local_mps2'])
        except KeyError as exc:
            raise TruthError(f'truth.stand: missing {exc.args[0]}') from None
        except (TypeError, ValueError) as exc:
            raise TruthError(f'truth.stand: {exc}') from None


def _number(value: Any, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or \
            not math.isfinite(float(value)):
        raise TruthError(f'{key}: expected a finite number, got {value!r}')
    return float(value)


def _matrix(raw: Any, key: str) -> Array:
    if not isinstance(raw, list) or len(raw) != 3 or \
            any(not isinstance(r, list) or len(r) != 3 for r in raw):
        raise TruthError(f'{key}: expected 3 rows of 3 numbers, got {raw!r}')
    m = np.array([[_number(v, f'{key}[{i}][{j}]') for j, v in enumerate(r)]
                  for i, r in enumerate(raw)])
    try:
        return check_rotation(key, m, ROTATION_TOL)
    except ValueError as exc:
        raise TruthError(str(exc)) from None


def parse_truth(doc: Mapping[str, Any]) -> Truth:
    """
    Read a truth document.

    Parameters
    ----------
    doc : mapping
        ``parameters`` (or, without it, the top level): name → value or {value, ...}; entries
        that are not numbers are skipped. Optional ``alignment``, ``stand``, ``known``.

    Raises
    ------
    TruthError
        No numeric parameter, or a malformed alignment matrix or section (named).
    """
    source = doc.get('parameters', doc)
    if not isinstance(source, dict):
        raise TruthError(f'truth parameters: expected a mapping, got {source!r}')
    values = {}
    for name, entry in source.items():
        if isinstance(entry, dict):
            entry = entry.get('value')
        if isinstance(entry, bool) or not isinstance(entry, (int, float)):
            continue
        values[str(name)] = _number(entry, f'truth.{name}')
    if not values:
        raise TruthError('truth: no numeric parameter values found')
    alignment = doc.get('alignment') or {}
    if not isinstance(alignment, dict):
        raise TruthError(f'truth.alignment: expected a mapping, got {alignment!r}')
    matrices = {k: _matrix(alignment[k], f'truth.alignment.{k}')
                for k in ('C_stand_block', 'R_n') if k in alignment}
    nominal = alignment.get('mounting_nominal_deg')
    for key in ('stand', 'known'):
        if key in doc and not isinstance(doc[key], dict):
            raise TruthError(f'truth.{key}: expected a mapping, got {doc[key]!r}')
    return Truth(parameters=values, C_stand_block=matrices.get('C_stand_block'),
                 R_n=matrices.get('R_n'),
                 mounting_nominal_deg=None if nominal is None else tuple(nominal),
                 stand=doc.get('stand'), known=doc.get('known'),
                 sections={k: v for k, v in doc.items()
                           if k not in ('format', 'parameters', 'alignment', 'stand', 'known')})


def read_truth(source: Source) -> Truth:
    """Read a truth file (path or text, `bacal_core.files.yamlio.read_source`)."""
    try:
        doc, _ = load_mapping(source, 'truth')
    except YamlSourceError as exc:
        raise TruthError(str(exc)) from None
    return parse_truth(doc)

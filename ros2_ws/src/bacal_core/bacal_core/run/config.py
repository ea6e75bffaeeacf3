"""Stand parameters of the estimator: one table of names, types, ranges and meanings.

The estimator node declares its ROS 2 parameters from :data:`PARAMETERS` (descriptors with
description, unit, range, read-only flag) and the replay tool parses the same ROS 2 parameter
file (shape of ``bacal_bringup/config/virtual_stand.yaml``) with :func:`load_parameter_file`,
so both read the same names with the same checks; :func:`format_parameter_file` writes that file
(the virtual stand's for its scenario too). Each parameter's ``group`` (`GROUPS`) says what it
configures, and :class:`StandConfig` turns the values into the method's inputs: the `Stand`, the
run settings and plan (the ``run`` group, which replay compares with the live run's), the
estimator options and the consider priors.

Pure module: no rclpy. Types follow ROS 2 parameter typing: a ``double`` must be written as a
float (``45.0``, not ``45``), as rclpy would refuse the integer.
"""

from dataclasses import dataclass, fields
from typing import Any, Mapping

import yaml

from bacal_core.files.yamlio import brief, load_yaml, plain, Source, YamlSourceError
from bacal_core.method.solver import EstimatorOptions
from bacal_core.model import Stand
from bacal_core.run.plan import Plan, PLAN_NAMES, PlanError
from bacal_core.run.settings import RunSettings
from bacal_core.spec import ParameterError, ParameterSpec
from bacal_core.uncertainty.covariance import Priors

NODE_NAME = 'bacal_estimator'


class StandConfigError(ParameterError):
    """A stand parameter file or value that cannot be used; the message names the parameter."""


def _spec(name: str, type_: str, default: Any, description: str, **kw: Any) -> ParameterSpec:
    return ParameterSpec(name, type_, default, description, **kw)


PARAMETERS: tuple[ParameterSpec, ...] = (
    # stand (docs/interface.md §2)
    _spec('gamma_deg', 'double', 45.0, 'nominal angle gamma between each face trace and the '
          'table axis, deg', unit='deg', low=1.0, high=89.0, group='stand'),
    _spec('delta_arcsec', 'double', None, 'attested Delta: horizontal angle between the faces '
          'minus 2 gamma, arcsec', unit='arcsec', low=-3600.0, high=3600.0, group='stand'),
    _spec('g_local_mps2', 'double', None, 'local gravity from the gravimetric survey, m/s^2',
          unit='m/s^2', low=9.7, high=9.9, group='stand'),
    _spec('level_arcsec', 'double_array', None, '[lambda_1, lambda_2]: level readings of face 3 '
          'about the axis per face set-up, arcsec; may be set during the run (the value at '
          'estimate time is used and recorded)', unit='arcsec', low=-3600.0, high=3600.0,
          length=2, read_only=False, group='stand'),
    _spec('chi_mode', 'string', 'estimate', "axis elevation chi: 'estimate' (biases continuous "
          "across the set-ups) or 'fixed' at chi_arcsec with per-face biases",
          choices=('estimate', 'fixed'), group='options'),
    _spec('chi_arcsec', 'double', None, ('attested axis elevation chi, arcsec; required when '
                                         "chi_mode is 'fixed'; with 'estimate' the chi of the "
                                         'chi-fixed alternative made when a face-2 bias jump '
                                         'is flagged'),
          unit='arcsec', low=-3600.0, high=3600.0, required=False, group='stand'),
    # dwell detection (run logic)
    _spec('settle_s', 'double', 60.0, 'time the table must be still before averaging starts, s',
          unit='s', low=0.0, high=3600.0, group='run'),
    _spec('dwell_s', 'double', 200.0, 'averaging interval per position, s', unit='s', low=1.0,
          high=36000.0, group='run'),
    _spec('still_tolerance_arcsec', 'double', 5.0, 'half width of the band the table reading '
          'must stay in to count as still, arcsec', unit='arcsec', low=0.01, high=3600.0,
          group='run'),
    _spec('still_velocity_arcsec_s', 'double', 10.0, 'largest |table velocity| counted as '
          'still, arcsec/s', unit='arcsec/s', low=0.01, high=36000.0, group='run'),
    _spec('max_angle_gap_s', 'double', 5.0, 'largest gap between table readings inside an '
          'averaging interval, s; (1 - min_coverage) * dwell_s when that is longer',
          unit='s', low=0.001, high=600.0, group='run'),
    _spec('min_windows', 'integer', 10, 'fewest accelerometer windows a dwell may average',
          low=2, high=1000000, group='run'),
    _spec('min_coverage', 'double', 0.9, 'smallest fraction of dwell_s the averaged windows '
          'must span', low=0.01, high=1.0, group='run'),
    _spec('variance_alpha', 'double', 1e-4, 'two-sided false-rejection probability of the '
          'window-variance test per channel', low=1e-12, high=0.5, group='run'),
    _spec('noise_floor_ug', 'double', None, 'flicker floor B of the Allan deviation of the '
          'block (METHOD 6.1: sigma^2(T) = N^2/T + B^2), added as B^2 to each channel variance '
          'of a dwell mean, ug; unset: estimated from the dwell-to-dwell scatter of the run',
          unit='ug', low=0.0, high=1000.0, required=False, group='run'),
    _spec('frame_id', 'string', 'accel_block', 'block frame id: the header.frame_id every '
          "accelerometer window must carry (the accelerometer driver's frame_id, given to both "
          "in the stand file's '/**' section); a window in another frame is rejected",
          group='run'),
    _spec('reorder_horizon_s', 'double', 1.0, 'how far both data streams must be past a '
          'message before it is processed, s', unit='s', low=0.0, high=60.0, group='run'),
    _spec('second_reading_tolerance_arcsec', 'double', 0.0, 'table read by the operator '
          '(turntable protocol bacal-display/1): each dwell waits for the reading typed when '
          'its averaging ends and is rejected when it differs from the first by more than this, '
          'arcsec; 0: the table has a data link (no second reading)', unit='arcsec', low=0.0,
          high=3600.0, group='run'),
    # plan
    _spec('plan', 'string', 'thesis', "run plan: 'thesis' (each angle once) or "
          "'time_symmetric' (forward and back, every angle twice)", choices=PLAN_NAMES,
          group='run'),
    _spec('plan_step_deg', 'double', 15.0, 'step between planned positions, deg', unit='deg',
          low=0.1, high=90.0, group='run'),
    _spec('plan_half_range_deg', 'double', 45.0, 'half width of each range around 0 and 180 '
          'deg, deg', unit='deg', low=0.1, high=90.0, group='run'),
    _spec('plan_tolerance_deg', 'double', 1.0, 'largest distance of a dwell from a planned '
          'angle to count for it, deg', unit='deg', low=0.001, high=7.0, group='run'),
    # model options (solver)
    _spec('initializer', 'string', 'polar', "starting point: 'polar' (robust, METHOD 4.3 "
          "option 1) or 'nominal' (zero parameters)", choices=('polar', 'nominal'),
          group='options'),
    _spec('max_iterations', 'integer', 10, 'iteration cap of the two-step estimator', low=1,
          high=100, group='options'),
    _spec('sigma_phi_arcsec', 'double', 0.2, 'table angle noise 1 sigma, arcsec',
          unit='arcsec', low=0.0, high=100.0, group='options'),
    _spec('drift', 'bool', False, 'estimate a per-channel linear drift (3 more parameters, '
          'use with the time_symmetric plan)', group='options'),
    _spec('kalman', 'string', 'information', "step (a) form: 'information' or 'filterpy' "
          '(sequential Joseph-form KF)', choices=('information', 'filterpy'), group='options'),
    # consider priors (covariance)
    _spec('lambda_sigma_arcsec', 'double', 0.5, '1 sigma of each level reading, arcsec',
          unit='arcsec', low=0.0, high=3600.0, group='priors'),
    _spec('delta_sigma_arcsec', 'double', 0.5, '1 sigma of the attested Delta, arcsec',
          unit='arcsec', low=0.0, high=3600.0, group='priors'),
    _spec('g_sigma_ppm', 'double', 1.0, '1 sigma of the local gravity, ppm', unit='ppm',
          low=0.0, high=1e4, group='priors'),
    _spec('chi_sigma_arcsec', 'double', 0.5, '1 sigma of the attested chi (chi_arcsec), arcsec',
          unit='arcsec', low=0.0, high=3600.0, group='priors'),
    # node
    _spec('output_dir', 'string', '', "run output folder (calibration.yaml is written there); '' "
          'writes no file (the result topic only)', read_only=False, group='node'),
    _spec('drive_table', 'bool', False, 'publish /bacal/turntable/target with the next planned '
          'angle (motorised table)', read_only=False, group='node'),
    _spec('estimate_on_complete', 'bool', True, 'estimate as soon as both faces are complete',
          read_only=False, group='node'),
    _spec('status_period_s', 'double', 1.0, 'period of the status and diagnostics messages, s '
          '(node clock)', unit='s', low=0.01, high=60.0, group='node'),
    _spec('clock_stall_s', 'double', 3.0, 'on sim time (use_sim_time): wall seconds without an '
          'advance of /clock after which it is reported as stalled (log, /diagnostics, run '
          'status), s', unit='s', low=0.1, high=3600.0, read_only=False, group='node'),
)

SPECS: dict[str, ParameterSpec] = {p.name: p for p in PARAMETERS}

#: Estimator parameters another node of the graph must have the same value of: a stand file gives
#: them in its ``/**`` section (`format_parameter_file` writes them there), which every node
#: reads — ``frame_id`` is also the accelerometer driver's.
SHARED = ('frame_id',)

#: What each group configures: the `Stand`, the run logic and plan, `EstimatorOptions`, `Priors`
#: and the node itself.
GROUPS = ('stand', 'run', 'options', 'priors', 'node')


def group_names(group: str) -> tuple[str, ...]:
    """Return the names of the parameters of ``group`` (one of `GROUPS`) in table order."""
    if group not in GROUPS:
        raise ValueError(f'parameter group {group!r} is not one of {", ".join(GROUPS)}')
    return tuple(p.name for p in PARAMETERS if p.group == group)


# ROS parameters every node has; accepted in a node section and ignored here.
ROS_BUILTIN = ('use_sim_time', 'qos_overrides', 'start_type_description_service')


def parameter_sections(data: Any, source: str,
                       node_name: str = NODE_NAME) -> tuple[dict[str, Any], dict[str, Any]]:
    """
    Return the ``/**`` and node-name ``ros__parameters`` of a parsed ROS 2 parameter file.

    Parameters
    ----------
    data : Any
        The parsed YAML.
    source : str
        Name of the file, for messages.
    node_name : str
        Node section to read (also as ``/node_name``).

    Returns
    -------
    wildcard, node : dict
        Parameters of the ``/**`` section and of the node's own section ({} when absent).
    """
    if not isinstance(data, dict):
        raise StandConfigError(f'{source}: a ROS 2 parameter file is a mapping of node names to '
                               f'{{ros__parameters: ...}}, got {type(data).__name__}')
    sections: list[dict[str, Any]] = []
    for key in ('/**', node_name, '/' + node_name):
        if key not in data:
            sections.append({})
            continue
        body = data[key]
        if not isinstance(body, dict) or not isinstance(body.get('ros__parameters'), dict):
            raise StandConfigError(f'{source}: section {key!r} must hold a ros__parameters '
                                   'mapping')
        sections.append(dict(body['ros__parameters']))
    wildcard, node, slashed = sections
    node.update(slashed)
    if not wildcard and not node:
        raise StandConfigError(f"{source}: no {node_name!r} or '/**' section with "
                               'ros__parameters')
    return wildcard, node


def load_parameter_file(path_or_text: Source, node_name: str = NODE_NAME) -> dict[str, Any]:
    """
    Read the estimator parameters of a ROS 2 parameter file.

    Parameters
    ----------
    path_or_text : str or Path
        A file path, or YAML text (`bacal_core.files.yamlio.read_source`).
    node_name : str
        Node section to read besides ``/**``.

    Returns
    -------
    dict
        name → value of the estimator parameters given (node section over ``/**``); unknown
        names in the node section are an error, in ``/**`` they belong to other nodes.
    """
    try:
        data, source = load_yaml(path_or_text, 'parameter')
    except YamlSourceError as exc:
        raise StandConfigError(str(exc)) from None
    return parameters_from_document(data, source, node_name)


def parameters_from_document(data: Any, source: str,
                             node_name: str = NODE_NAME) -> dict[str, Any]:
    """Return the estimator parameters of a parsed parameter file (`load_parameter_file`)."""
    wildcard, node = parameter_sections(data, source, node_name)
    unknown = sorted(brief(k) if not isinstance(k, str) else k
                     for k in node if k not in SPECS and k not in ROS_BUILTIN)
    if unknown:
        raise StandConfigError(f'{source}: unknown parameter(s) {", ".join(unknown)} in the '
                               f'{node_name!r} section')
    values = {k: v for k, v in wildcard.items() if k in SPECS}
    values.update({k: v for k, v in node.items() if k in SPECS})
    return values


@dataclass(frozen=True)
class StandConfig:
    """Checked estimator parameters (every name of `PARAMETERS`) and what they build."""

    values: Mapping[str, Any]

    @classmethod
    def from_values(cls, given: Mapping[str, Any]) -> 'StandConfig':
        """
        Check ``given`` against `PARAMETERS`, fill the defaults, refuse what is missing.

        Raises
        ------
        StandConfigError
            Naming the unknown, missing or invalid parameter.
        """
        unknown = sorted(brief(k) if not isinstance(k, str) else k
                         for k in given if k not in SPECS)
        if unknown:
            raise StandConfigError(f'unknown parameter(s) {", ".join(unknown)}')
        missing = [p.name for p in PARAMETERS
                   if p.default is None and p.required and given.get(p.name) is None]
        if given.get('chi_mode') == 'fixed' and given.get('chi_arcsec') is None:
            missing.append("chi_arcsec (chi_mode is 'fixed')")
        if missing:
            raise StandConfigError(f'required stand parameter(s) not set: {", ".join(missing)} '
                                   '(see bacal_bringup/config/virtual_stand.yaml)')
        values = {}
        for spec in PARAMETERS:
            value = given.get(spec.name)
            try:
                values[spec.name] = spec.default if value is None else spec.check(value)
            except ParameterError as exc:
                raise StandConfigError(str(exc)) from None
        config = cls(values)
        try:
            config.plan()
        except PlanError as exc:
            raise StandConfigError(f'plan parameters: {exc}') from None
        return config

    def with_overrides(self, overrides: Mapping[str, Any]) -> 'StandConfig':
        """Return a config with ``overrides`` (checked) replacing values."""
        merged = dict(self.values)
        merged.update(overrides)
        return StandConfig.from_values(merged)

    def __getitem__(self, name: str) -> Any:
        return self.values[name]

    def stand(self) -> Stand:
        """Return the known stand quantities."""
        v = self.values
        return Stand.from_report(gamma_deg=v['gamma_deg'], delta_arcsec=v['delta_arcsec'],
                                 level_arcsec=tuple(v['level_arcsec']),
                                 g_local_mps2=v['g_local_mps2'],
                                 chi_arcsec=v['chi_arcsec'])

    def run_settings(self) -> RunSettings:
        """Return the dwell detection settings."""
        return RunSettings(**{f.name: self.values[f.name] for f in fields(RunSettings)})

    def plan(self) -> Plan:
        """Return the run plan."""
        return Plan.build(self.values['plan'], step_deg=self.values['plan_step_deg'],
                          half_range_deg=self.values['plan_half_range_deg'])

    def options_kwargs(self) -> dict[str, Any]:
        """Return the keyword arguments of ``solver.EstimatorOptions``."""
        return {n: self.values[n] for n in group_names('options')}

    def priors_kwargs(self) -> dict[str, Any]:
        """Return the keyword arguments of ``covariance.Priors`` (χ's only when χ is attested)."""
        kwargs = {n: self.values[n] for n in group_names('priors')}
        if self.values['chi_arcsec'] is None:
            kwargs['chi_sigma_arcsec'] = None
        return kwargs

    def options(self) -> EstimatorOptions:
        """Return the estimator options."""
        return EstimatorOptions(**self.options_kwargs())

    def priors(self) -> Priors:
        """Return the consider priors."""
        return Priors(**self.priors_kwargs())

    def to_yaml(self, node_name: str = NODE_NAME) -> str:
        """Return every value as a ROS 2 parameter file (what the run used)."""
        return format_parameter_file(self.values, node_name)


def format_parameter_file(values: Mapping[str, Any], node_name: str = NODE_NAME) -> str:
    """
    Return a ROS 2 parameter file of the estimator with the given values only.

    The `SHARED` ones go to the ``/**`` section (every node reads them), the rest to the
    estimator's.

    Parameters
    ----------
    values : mapping
        name → value; together they must make a valid `StandConfig` (the rest defaults).
    node_name : str
        Node section to write.

    Raises
    ------
    StandConfigError
        Naming the unknown, missing or invalid parameter.
    """
    StandConfig.from_values(values)
    shared = {k: v for k, v in values.items() if k in SHARED}
    own = {k: v for k, v in values.items() if k not in SHARED}
    doc = {'/**': {'ros__parameters': plain(shared)}} if shared else {}
    doc[node_name] = {'ros__parameters': plain(own)}
    return yaml.safe_dump(doc, sort_keys=False)

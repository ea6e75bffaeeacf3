"""The method recovers the virtual stand's truth from its bytes (no ROS: protocol level only).

A motorised table is driven through the short plan with MOVE over the turntable emulator, the
frames of each dwell are decoded with the H4 decoder and averaged, the readings with MEAS?,
and the two-face estimator gets the scenario's *known* stand (attested Δ, level readings, g).
Its estimate must match the truth file within the total (consider) uncertainty, which checks
that the simulator and the estimator share every convention (frames, signs, units, R_n·Exp(e)).
"""

from dataclasses import replace
import math

import numpy as np
import pytest

from bacal_accel.frame1 import FrameDecoder
from bacal_core.geometry import log_so3
from bacal_core.method.solver import EstimatorOptions
from bacal_core.parameters import PARAMETER_NAMES
from bacal_core.pipeline import calibrate
from bacal_core.run.dwell import Dwell, RunData
from bacal_core.uncertainty.covariance import Priors
from bacal_core.units import ARCSEC
from bacal_sim.physics import known_stand
from bacal_sim.scenario import parse_scenario
from bacal_sim.stand import VirtualStand
from bacal_turntable.scpi import parse_measurement


def _dwell(stand, face, angle_deg, t, settle, dwell, lsb):
    reply = stand.turntable_io(f'MOVE {angle_deg:+.8f}\n'.encode(), t)
    assert reply == b'OK\n'
    t = stand.table.profile.t_end + settle
    stand.advance(t)
    stand.accel_bytes()
    readings = []
    decoder = FrameDecoder()
    frames = []
    for k in range(1, int(dwell) + 1):
        stand.advance(t + k)
        frames += decoder.feed(stand.accel_bytes())
        m = parse_measurement(stand.turntable_io(b'MEAS?\n', t + k).rstrip(b'\n'))
        assert not m.status.moving
        readings.append(m.angle_deg)
    assert decoder.stats.frames_corrupt == decoder.stats.frames_dropped == 0
    y = np.array([r.frame.counts for r in frames], dtype=float) * lsb
    cov = np.cov(y.T) / y.shape[0]
    return Dwell(face=face, phi=math.radians(float(np.mean(readings))), y=y.mean(axis=0),
                 cov=cov, t_start=t, t_end=t + dwell,
                 phi_std=math.radians(float(np.std(readings))), n_samples=y.shape[0]), t + dwell


@pytest.mark.slow
@pytest.mark.parametrize('power', ['kept', 'cycled'])
def test_two_face_estimate_recovers_the_truth(short_data, power):
    data = dict(short_data)
    data['table'] = {**data['table'], 'kind': 'motorised'}
    data['accel'] = {**data['accel'], 'rate_hz': 10.0}
    data['operator'] = {**data['operator'], 'power': power}
    data['noise'] = {**data['noise'], 'turn_on_ug': [20.0, 20.0, 20.0]}
    scenario = parse_scenario(data)
    plan = scenario.plan
    assert plan is not None
    stand = VirtualStand(scenario, seed=21)
    stand.start()
    t = scenario.operator.mount_s + 1.0
    assert stand.advance(t) == [1]
    dwells = []
    for face in (1, 2):
        if face == 2:
            stand.on_face_request(t, 2)
            announced = []
            while 2 not in announced:
                t += 1.0
                announced += stand.advance(t)
        for angle in plan.angles_deg():
            d, t = _dwell(stand, face, angle, t, plan.settle_s, plan.dwell_s,
                          scenario.accel.lsb_mps2)
            dwells.append(d)
    told = stand.stand_parameters()
    known = known_stand(scenario)
    if told['chi_mode'] == 'fixed':  # power cycled: biases jump, chi held at its attestation
        known = replace(known, chi_known=told['chi_arcsec'] * ARCSEC)
    run = RunData(dwells, known)
    result = calibrate(run, EstimatorOptions(initializer='polar', kalman='information',
                                             chi_mode=told['chi_mode']),
                       Priors(lambda_sigma_arcsec=0.5, delta_sigma_arcsec=0.5, g_sigma_ppm=1.0,
                              chi_sigma_arcsec=0.5 if told['chi_mode'] == 'fixed' else None))
    assert result.estimate.converged
    truth = stand.truth().to_dict()
    jumps = [n for n in truth['parameters'] if n.startswith('jump2_')]
    assert len(jumps) == (3 if power == 'cycled' else 0)
    value = dict(zip(result.names, result.value))
    sigma = dict(zip(result.names, result.sigma))
    z = {n: (value[n] - truth['parameters'][n]['value']) / sigma[n]
         for n in [*PARAMETER_NAMES, *jumps] if not n.startswith('e_')}
    assert max(abs(v) for v in z.values()) < 5.0, z
    assert np.mean(np.square(list(z.values()))) < 4.0, z  # not merely inside a wide band
    rot = log_so3(result.estimate.C_stand_block.T @ np.array(truth['alignment']['C_stand_block']))
    assert np.max(np.abs(rot)) / ARCSEC < 3.0, rot / ARCSEC

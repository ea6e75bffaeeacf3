"""Replay CLI: re-estimation of a recording, parameter precedence, live decisions, failures."""

from dataclasses import replace
from pathlib import Path
import sys

import pytest
from rclpy.serialization import serialize_message
from std_msgs.msg import String
import yaml

from bacal_core.files.calfile import NotAcceptedError, read_calibration
from bacal_core.method.noise import weigh
from bacal_core.pipeline import calibrate
from bacal_core.recording.writer import BagWriter
from bacal_core.run import topics
from bacal_core.run.config import load_parameter_file, StandConfig
from bacal_core.run.logic import RunLogic
from bacal_core.run.session import calibrate_run, NOT_ACCEPTED_EXIT
from bacal_core.tools.replay import main, Rejections

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bag_checks import (run_items, RUN_TOPICS, split, STAND, write_bag,  # noqa: E402, I100
                        write_rosbags)
from run_streams import feed, NS, Streams, synthetic_run, TRUTH  # noqa: E402, I100


def params(tmp_path: Path, **extra) -> Path:
    path = tmp_path / 'stand.yaml'
    path.write_text(yaml.safe_dump({'bacal_estimator': {'ros__parameters': {**STAND, **extra}}}))
    return path


def run(argv, capsys):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_replay_re_estimates_a_recording_with_the_run_logic_and_method(tmp_path, capsys):
    streams = synthetic_run()
    bag = write_bag(tmp_path / 'rec', streams.events())
    code, _, err = run([bag, '--params-file', params(tmp_path), '--output',
                        tmp_path / 'cal.yaml'], capsys)
    assert code == 0, err
    assert err.startswith('replay: 12 dwells (face 1: 6, face 2: 6; the dwells at plan '
                          'completion)')
    doc = yaml.safe_load((tmp_path / 'cal.yaml').read_text())
    for name in ('b_y', 'm_x', 'eta_yz', 'beta_x', 'chi'):
        p = doc['parameters'][name]
        assert abs(p['value'] - TRUTH.report()[name]) < 6 * p['sigma'] + 1e-6, name
    # the same events straight into the run logic, the noise model and the method give the
    # same numbers
    config = StandConfig.from_values(load_parameter_file(params(tmp_path)))
    logic = RunLogic(config.run_settings(), config.plan())
    feed(logic, streams.events())
    weighted, _ = weigh(logic.run_data(config.stand(), {}), config['sigma_phi_arcsec'],
                        config['drift'], config['noise_floor_ug'])
    direct = calibrate(weighted, config.options(), config.priors(), {})
    for name, value in zip(direct.estimate.names, direct.estimate.value):
        assert doc['parameters'][name]['value'] == pytest.approx(value, rel=1e-12, abs=1e-12)


def test_model_flags_and_recorded_parameters_take_their_precedence(tmp_path, capsys):
    stored = yaml.safe_dump({'bacal_estimator': {'ros__parameters': {**STAND,
                                                                     'g_local_mps2': 9.81}}})
    live = {'kind': 'parameters', 'stamp_ns': 0,
            'parameters': {**STAND, 'level_arcsec': [1.0, -1.0]}}
    bag = write_bag(tmp_path / 'rec', synthetic_run().events(), [(0, live)], stored)
    code, _, err = run([bag, '--output', tmp_path / 'a.yaml', '--drift', '--chi', 'fixed',
                        '--chi-arcsec', '8.0'], capsys)
    # drift and the face-2 jumps on 6 dwells a face miss the bias requirements: written, but
    # not accepted
    assert code == NOT_ACCEPTED_EXIT and 'b_y σ: σ 2.58 ug above the requirement 2 ug' in err
    text = (tmp_path / 'a.yaml').read_text()
    doc = yaml.safe_load(text)
    assert 'd_x' in doc['parameters']
    assert doc['provenance']['level_arcsec'] == [1.0, -1.0]   # live value over the stored one
    assert doc['parameters']['chi']['value'] == pytest.approx(8.0)
    code, _, err = run([bag, '--params-file', params(tmp_path, level_arcsec=[0.5, 0.5]),
                        '--output', tmp_path / 'b.yaml'], capsys)
    assert code == 0, err
    assert yaml.safe_load((tmp_path / 'b.yaml').read_text())['provenance']['level_arcsec'] == \
        [0.5, 0.5]


def test_face_times_of_the_live_node_replace_the_logged_ones(tmp_path, capsys):
    streams_at_first_angle = Streams(seed=5, angle_dt=0.1, window_dt=0.5)
    streams_at_first_angle.move_to(-45.0, rate_dps=90.0)
    streams_at_first_angle.hold(1.0)
    streams_at_first_angle.set_face(1)      # the table is already at the first planned angle
    streams_at_first_angle.hold(8.0)
    shift = 300_000_000
    live_faces = [(t + shift, {'kind': 'face', 'stamp_ns': t + shift, 'face': f})
                  for t, f in streams_at_first_angle.face]
    config = StandConfig.from_values(STAND)
    results = {}
    for name, entries in (('logged', []), ('live', live_faces)):
        bag = write_bag(tmp_path / name, streams_at_first_angle.events(), entries)
        dwells = tmp_path / f'{name}.yaml'
        code, _, err = run([bag, '--params-file', params(tmp_path), '--dwells', dwells],
                           capsys)
        assert code == 4 and 'missing face 2' in err
        results[name] = yaml.safe_load(dwells.read_text())
    for name, offset in (('logged', 0), ('live', shift)):
        logic = RunLogic(config.run_settings(), config.plan())
        events = [(k, t + offset, *p) if k == 'face' else (k, t, *p)
                  for k, t, *p in streams_at_first_angle.events()]
        feed(logic, events)
        assert results[name] == [r.to_dict() for r in logic.records], name
    assert results['live'][0]['t_start'] > results['logged'][0]['t_start']


def test_the_live_dwell_selection_is_reproduced_and_divergence_is_refused(tmp_path, capsys):
    streams = synthetic_run()
    live = {'kind': 'parameters', 'stamp_ns': 0, 'parameters': dict(STAND)}
    chosen = {'kind': 'estimate', 'stamp_ns': 10 * NS, 'dwells': list(range(11))}
    bag = write_bag(tmp_path / 'rec', streams.events(), [(0, live), (90 * NS, chosen)])
    code, _, err = run([bag, '--output', tmp_path / 'd.yaml'], capsys)
    assert code == NOT_ACCEPTED_EXIT, err        # the live estimate was made before the end
    assert err.splitlines()[-1] == ('replay: calibration written but NOT ACCEPTED: plan '
                                    'complete: no accepted dwell at face 2 at 225°')
    assert 'replay: 11 dwells (face 1: 6, face 2: 5; the dwells of the last live estimate)' in err
    code, _, err = run([bag, '--output', tmp_path / 'e.yaml', '--all-dwells'], capsys)
    assert code == 0 and 'replay: 12 dwells' in err
    wrong = {**chosen, 'dwells': [0, 99]}
    bag2 = write_bag(tmp_path / 'rec2', streams.events(), [(0, live), (90 * NS, wrong)])
    code, _, err = run([bag2, '--output', tmp_path / 'f.yaml'], capsys)
    assert code == 4
    assert 'replay differs from the live run: dwell 99 used live is not found' in err


def test_a_garbage_file_is_refused_in_one_line(tmp_path, capsys):
    garbage = tmp_path / 'junk.mcap'
    garbage.write_bytes(b'this is not a recording\n' * 10)
    code, out, err = run([garbage, '--params-file', params(tmp_path)], capsys)
    assert code == 3
    assert err.count('\n') == 1 and err.startswith('replay: ') and 'junk.mcap' in err
    assert out == ''


def test_a_recording_missing_face_2_names_the_face(tmp_path, capsys):
    bag = write_bag(tmp_path / 'rec', synthetic_run(faces=(1,)).events())
    code, _, err = run([bag, '--params-file', params(tmp_path)], capsys)
    assert code == 4
    assert err == (f'replay: {bag}: recording is missing face 2: face 2 was never set on '
                   '/bacal/run/face\n')


def test_a_recording_with_too_few_dwells_names_what_is_missing(tmp_path, capsys):
    streams = synthetic_run()
    keep_until = streams.face[1][0] + 16 * NS   # face 2 gets only two positions
    events = [e for e in streams.events() if e[1] < keep_until]
    bag = write_bag(tmp_path / 'rec', events)
    code, _, err = run([bag, '--params-file', params(tmp_path)], capsys)
    assert code == 4
    assert err.startswith(f'replay: {bag}: cannot estimate from the recording: ')
    assert 'face 2' in err and err.count('\n') == 1


def test_a_recording_without_stand_parameters_needs_a_params_file(tmp_path, capsys):
    bag = write_bag(tmp_path / 'rec', synthetic_run(faces=(1,)).events())
    code, _, err = run([bag], capsys)
    assert code == 2
    assert err == ('replay: the recording holds no stand parameters; give --params-file\n')
    code, _, err = run([bag, '--params-file', tmp_path / 'none.yaml'], capsys)
    assert code == 2 and 'none.yaml: no such parameter file' in err


def test_messages_before_the_live_node_started_are_skipped(tmp_path, capsys):
    streams = synthetic_run()
    start = streams.face[1][0] - 2 * NS          # the live node saw data from before face 2 on
    first = [(start, {'kind': 'first_data', 'stream': s, 'stamp_ns': start})
             for s in ('angle', 'accel')]
    bag = write_bag(tmp_path / 'rec', streams.events(), first)
    code, _, err = run([bag, '--params-file', params(tmp_path)], capsys)
    assert code == 4
    assert err == (f'replay: {bag}: recording is missing face 1: 1 dwell(s) on face 1, all '
                   'rejected (first: face changed from 1 to 0 during the dwell)\n')
    code, _, err = run([bag, '--params-file', params(tmp_path), '--all-dwells', '--output',
                        tmp_path / 'all.yaml'], capsys)
    assert code == 0 and 'replay: 12 dwells' in err


def test_a_malformed_run_input_entry_is_refused_naming_it(tmp_path, capsys):
    bag = write_bag(tmp_path / 'rec', synthetic_run(faces=(1,)).events(),
                    [(5 * NS, {'kind': 'face', 'face': 1})])
    code, _, err = run([bag, '--params-file', params(tmp_path)], capsys)
    assert code == 3
    assert err.startswith(f'replay: {bag}: /bacal/estimator/run_inputs message at log time '
                          '5000000000 ns is not a run-input entry: ')


@pytest.mark.parametrize('layout', ['sqlite3', 'split mcap', 'split mcap without metadata.yaml',
                                    'split sqlite3'])
def test_split_and_sqlite3_recordings_re_estimate_like_the_mcap_one(tmp_path, capsys, layout):
    streams = synthetic_run()
    calibrations = {}
    reference = write_bag(tmp_path / 'mcap', streams.events())
    items = run_items(streams.events())
    storage = layout.split()[-1] if 'without' not in layout else 'mcap'
    if layout.startswith('split'):
        half = len(items) // 2
        bag = split(tmp_path / 'split', [
            write_rosbags(tmp_path / 'part_0', items[:half], RUN_TOPICS, storage),
            write_rosbags(tmp_path / 'part_1', items[half:], RUN_TOPICS, storage)])
        if 'without' in layout:
            (bag / 'metadata.yaml').unlink()
    else:
        bag = write_rosbags(tmp_path / 'db3', items, RUN_TOPICS, 'sqlite3')
    for name, path in (('mcap', reference), (layout, bag)):
        out = tmp_path / f'{name}.yaml'
        code, _, err = run([path, '--params-file', params(tmp_path), '--output', out], capsys)
        assert code == 0, err
        assert err.startswith('replay: 12 dwells'), err
        calibrations[name] = yaml.safe_load(out.read_text())['parameters']
    assert calibrations[layout] == calibrations['mcap']


def test_a_recording_cut_in_face_2_is_written_but_not_accepted(tmp_path, capsys):
    streams = synthetic_run()
    face2_end = max(t for t, f in streams.face if f == 0)
    cut = [e for e in streams.events() if e[1] < face2_end - 4 * NS]
    bag = write_bag(tmp_path / 'cut', cut)
    out = tmp_path / 'cut.yaml'
    code, _, err = run([bag, '--params-file', params(tmp_path), '--output', out], capsys)
    assert code == NOT_ACCEPTED_EXIT, err
    assert 'replay: 11 dwells (face 1: 6, face 2: 5; all accepted dwells (plan not complete))' \
        in err
    last = err.splitlines()[-1]
    assert last.startswith('replay: calibration written but NOT ACCEPTED: plan complete: no '
                           'accepted dwell at face 2 at 225°'), last
    cal = read_calibration(out)
    assert cal.status == 'not_accepted' and not cal.accepted
    assert cal.reasons[0] == 'plan complete: no accepted dwell at face 2 at 225°'
    with pytest.raises(NotAcceptedError, match=r'calibration not accepted \(plan complete: no '
                       r'accepted dwell at face 2 at 225°.*pass accept_unaccepted=True'):
        cal.compensator()
    assert cal.compensator(accept_unaccepted=True).T.shape == (3, 3)


def test_a_complete_recording_is_accepted(tmp_path, capsys):
    bag = write_bag(tmp_path / 'rec', synthetic_run().events())
    out = tmp_path / 'cal.yaml'
    code, _, err = run([bag, '--params-file', params(tmp_path), '--output', out], capsys)
    assert code == 0, err
    assert 'NOT ACCEPTED' not in err
    cal = read_calibration(out)
    assert cal.accepted and cal.reasons == []
    assert cal.compensator().T.shape == (3, 3)


def test_a_bias_jump_with_chi_attested_gives_the_chi_fixed_estimate_too(tmp_path, capsys):
    bag = write_bag(tmp_path / 'rec', synthetic_run(jump_ug=(40.0, 0.0, 0.0)).events())
    out = tmp_path / 'cal.yaml'
    stand = params(tmp_path, chi_mode='estimate', chi_arcsec=TRUTH.report()['chi'],
                   chi_sigma_arcsec=0.5)
    code, _, err = run([bag, '--params-file', stand, '--output', out], capsys)
    assert code == NOT_ACCEPTED_EXIT, err
    last = err.splitlines()[-1]
    assert 'face-2 bias jump' in last and "in the file's alternative section" in last, last
    assert ('re-estimate with χ fixed at the attested value: ./bacal replay RECORDING --chi '
            'fixed --chi-arcsec 8;') in last, last
    cal = read_calibration(out)
    alt = cal.sections['alternative']
    assert alt['options'] == {'chi_mode': 'fixed', 'chi_arcsec': TRUTH.report()['chi'],
                              'chi_sigma_arcsec': 0.5}
    jump = alt['parameters']['jump2_b_x']
    assert abs(jump['value'] - 40.0) < 4 * jump['sigma'], jump
    assert alt['verdict'] == {'status': 'accepted', 'reasons': []}
    assert alt['reason'].startswith('face-2 bias jump flagged with χ estimated (jump_b_x)')


def test_without_an_attested_chi_a_bias_jump_says_none_was_made(tmp_path, capsys):
    bag = write_bag(tmp_path / 'rec', synthetic_run(jump_ug=(40.0, 0.0, 0.0)).events())
    out = tmp_path / 'cal.yaml'
    code, _, err = run([bag, '--params-file', params(tmp_path), '--output', out], capsys)
    assert code == NOT_ACCEPTED_EXIT, err
    assert 'the stand attests no χ' in err.splitlines()[-1]
    assert 'alternative' not in read_calibration(out).sections


def gap_recording(tmp_path: Path, gap: bool = True, altered: bool = False):
    """Return a recording whose windows miss 2 s inside dwell 3 and the live run's records.

    ``altered``: the live record of dwell 3 says another mean output.
    """
    streams = synthetic_run()
    config = StandConfig.from_values(load_parameter_file(params(tmp_path)))
    logic = RunLogic(config.run_settings(), config.plan())
    feed(logic, streams.events())
    cut = logic.records[3]
    assert cut.accepted
    lo, hi = int((cut.t_start + 1.0) * NS), int((cut.t_start + 3.0) * NS)
    events = [e for e in streams.events()
              if not (gap and e[0] == 'accel' and lo < e[1] < hi)]
    inputs = [(0, {'kind': 'parameters', 'stamp_ns': 0, 'parameters': dict(STAND)}),
              (streams.face[-1][0], {'kind': 'estimate', 'stamp_ns': streams.face[-1][0],
                                     'dwells': [r.index for r in logic.accepted]})]
    writer = BagWriter(tmp_path / 'rec', custom_data={'recorder_restarts': '1'})
    for name, kind in {**RUN_TOPICS, topics.DWELLS: 'std_msgs/msg/String'}.items():
        writer.add_topic(name, kind)
    records = list(logic.records)
    if altered:
        records[3] = replace(cut, y=cut.y + 1e-6)
    # each record once as made, and the first four again when the recorder came back
    items = run_items(events, inputs)
    items += [(int(r.t_end * NS) + 2_000_000, topics.DWELLS, String(data=r.to_yaml()))
              for r in records]
    items += [(hi, topics.DWELLS, String(data=r.to_yaml())) for r in records[:4]]
    for t, topic, msg in sorted(items, key=lambda item: item[0]):
        writer.write(topic, t, serialize_message(msg))
    writer.close()
    return tmp_path / 'rec', config, logic, cut


def test_a_dwell_a_recorder_gap_cut_is_taken_from_its_live_record_and_said(tmp_path, capsys):
    bag, config, logic, cut = gap_recording(tmp_path)
    code, _, err = run([bag, '--output', tmp_path / 'cal.yaml'], capsys)
    assert code == 0, err
    lines = [line for line in err.splitlines() if 'the live dwell record is used' in line]
    assert len(lines) == 1 and lines[0].startswith(
        'replay: dwell 3: the recording has a gap (recorder restarted 1×) from '), err
    doc = yaml.safe_load((tmp_path / 'cal.yaml').read_text())
    assert [u['dwell'] for u in doc['provenance']['live_dwell_records_used']] == [3]
    # the live node's path: every dwell as the run logic made it, to the calibration file
    live = read_calibration(calibrate_run(config, logic.records, logic.accepted,
                                          {'source': 'live'}).text)
    replayed = read_calibration(tmp_path / 'cal.yaml')
    assert replayed.names == live.names
    for name in live.names:
        for mine, theirs in ((replayed.values, live.values), (replayed.sigmas, live.sigmas)):
            assert mine[name] == pytest.approx(theirs[name], rel=1e-12, abs=1e-15), name


def test_a_complete_dwell_is_re_made_and_must_agree_with_its_live_record(tmp_path, capsys):
    bag, *_ = gap_recording(tmp_path, gap=False, altered=True)
    code, _, err = run([bag, '--output', tmp_path / 'cal.yaml'], capsys)
    assert code == 4
    assert err == ('replay: replay differs from the live run: dwell 3 used live is re-made '
                   'from the recording with its mean output, covariance or angle differs; '
                   'rerun with --all-dwells\n')


def between_the_faces(streams: Streams) -> tuple[int, int]:
    """Return the stamps [ns] of the face-0 event between the faces and of the face-2 event."""
    off = next(t for t, f in streams.face if f == 0)
    return off, next(t for t, f in streams.face if f == 2)


def test_windows_in_another_frame_than_the_first_are_rejected_naming_both(tmp_path, capsys):
    streams = synthetic_run()
    lo, hi = between_the_faces(streams)
    bag = write_bag(tmp_path / 'rec', streams.events(),
                    frame_id=lambda t: 'bar' if lo < t <= hi else 'foo')
    switched = sum(1 for t, *_ in streams.accel if lo < t <= hi)
    assert switched >= 2
    code, _, err = run([bag, '--params-file', params(tmp_path), '--output',
                        tmp_path / 'cal.yaml'], capsys)
    # no face is mounted there: the rejected windows cost no dwell
    assert code == 0, err
    assert err.splitlines()[0] == (f'replay: {switched} accel input(s) rejected: Imu '
                                   "header.frame_id 'bar' is not the block frame 'foo'")
    provenance = yaml.safe_load((tmp_path / 'cal.yaml').read_text())['provenance']
    assert provenance['frame_id'] == 'foo'
    assert provenance['frame_id_from'] == 'the first Imu message of the recording'
    # --frame-id names the block frame: now the others are rejected
    code, _, err = run([bag, '--params-file', params(tmp_path), '--frame-id', 'bar'], capsys)
    assert code == 4 and 'recording is missing face 1' in err
    others = len(streams.accel) - switched
    assert (f"replay: {others} accel input(s) rejected: Imu header.frame_id 'foo' is not the "
            "block frame 'bar'") in err.splitlines()


def test_a_recording_all_in_another_frame_replays_without_an_option(tmp_path, capsys):
    streams = synthetic_run()
    bag = write_bag(tmp_path / 'rec', streams.events(), frame_id='foo')
    code, _, err = run([bag, '--params-file', params(tmp_path), '--output',
                        tmp_path / 'cal.yaml'], capsys)
    assert code == 0, err
    assert 'rejected' not in err
    assert err.startswith('replay: 12 dwells (face 1: 6, face 2: 6;')
    assert yaml.safe_load((tmp_path / 'cal.yaml').read_text())['provenance']['frame_id'] == 'foo'


def test_the_stored_stand_file_frame_id_is_the_block_frame(tmp_path, capsys):
    stored = yaml.safe_dump({'/**': {'ros__parameters': {'frame_id': 'accel_block'}},
                             'bacal_estimator': {'ros__parameters': STAND}})
    bag = write_bag(tmp_path / 'rec', synthetic_run().events(), stand_text=stored,
                    frame_id='foo')
    code, _, err = run([bag, '--output', tmp_path / 'cal.yaml'], capsys)
    assert code == 4 and 'recording is missing face 1' in err
    assert "accel input(s) rejected: Imu header.frame_id 'foo' is not the block frame " \
        "'accel_block'" in err
    code, _, err = run([bag, '--output', tmp_path / 'cal.yaml', '--frame-id', 'foo'], capsys)
    assert code == 0, err
    provenance = yaml.safe_load((tmp_path / 'cal.yaml').read_text())['provenance']
    assert (provenance['frame_id'], provenance['frame_id_from']) == ('foo', '--frame-id')


def test_rejections_keep_the_first_kinds_and_count_the_rest_per_stream():
    one, two = Rejections(), Rejections()
    for i in range(Rejections.KINDS + 3):
        one.add('accel', f'window mean y=[{i}.0, nan, 0.0] is not 3 finite values')
    two.add('accel', 'window mean y=[0.0, nan, 0.0] is not 3 finite values', 4)
    two.add('angle', 'table reading phi=nan is not finite')
    one.merge(two)
    lines = one.lines()
    assert lines[0] == '5 accel input(s) rejected: window mean y=[0.0, nan, 0.0] is not 3 ' \
        'finite values'
    assert len(lines) == Rejections.KINDS + 2
    assert lines[-2:] == ['3 more accel input(s) rejected for other reasons',
                          '1 more angle input(s) rejected for other reasons']

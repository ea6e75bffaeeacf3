"""The run journal: a restarted estimator takes back every dwell record and goes on."""

from pathlib import Path
import sys

import pytest

from bacal_core.run.journal import (Journal, journal_settings, JournalError, read_journal,
                                    write_journal)
from bacal_core.run.logic import DwellClosed, PlanComplete, RunLogic

sys.path.insert(0, str(Path(__file__).resolve().parent))
from run_streams import feed, held_run, NS, Streams  # noqa: E402, I100
from test_logic import full_small_run, SETTINGS, SMALL_PLAN  # noqa: E402, I100

RUN = {'plan': 'thesis', 'dwell_s': 20.0, 'settle_s': 5.0}


def slow_run(seed: int) -> Streams:
    """Each position held 32 s: a dwell (5 + 20 s) still fits after a restart 2 s late."""
    return held_run(seed, SMALL_PLAN, 32.0)


@pytest.mark.parametrize('killed_after', [2, 7])
def test_a_restored_run_keeps_every_closed_dwell_and_loses_only_the_open_one(
        tmp_path, killed_after):
    events = slow_run(seed=8).events()
    whole = RunLogic(SETTINGS, SMALL_PLAN)
    feed(whole, events)
    assert len(whole.records) == 12 and all(r.accepted for r in whole.records)
    # killed 1.5 s after the averaging of dwell `killed_after` ended, before it was closed
    kill = int((whole.records[killed_after].t_end + 1.5) * NS)
    before = RunLogic(SETTINGS, SMALL_PLAN)
    feed(before, [e for e in events if e[1] < kill], flush=False)
    assert len(before.records) == killed_after
    path = tmp_path / 'run_journal.yaml'
    write_journal(path, Journal(RUN, before.records, [{'stamp_ns': 5, 'level_arcsec': [1, 2]}]))
    journal = read_journal(path, RUN)
    assert [r.to_dict() for r in journal.records] == [r.to_dict() for r in before.records]
    assert journal.level_history == [{'stamp_ns': 5, 'level_arcsec': [1, 2]}]

    after = RunLogic(SETTINGS, SMALL_PLAN)
    after.restore(journal.records)
    assert sum(after.progress.done) == len(journal.accepted)
    # restarted 2 s later, it hears the latched face again and the data from then on; this
    # stream never goes back to the lost position (the virtual stand's operator would)
    faces = [e for e in events if e[0] == 'face' and e[1] < kill][-1:]
    resumed = feed(after, faces + [e for e in events if e[1] >= kill + 2 * NS])
    new = [e.record for e in resumed if isinstance(e, DwellClosed)]
    assert [r.index for r in new] == list(range(killed_after, killed_after + len(new)))
    kept = [r.to_dict() for r in after.accepted[:killed_after]]
    assert kept == [r.to_dict() for r in whole.records[:killed_after]]
    missing = [i for i, done in enumerate(after.progress.done) if not done]
    assert missing == [whole.records[killed_after].plan_index]
    assert len(after.accepted) == 11 and not any(isinstance(e, PlanComplete) for e in resumed)


def test_a_complete_restored_plan_raises_no_second_plan_complete(tmp_path):
    logic = RunLogic(SETTINGS, SMALL_PLAN)
    feed(logic, full_small_run(seed=11).events())
    again = RunLogic(SETTINGS, SMALL_PLAN)
    again.restore(logic.records)
    assert again.progress.complete and again.state() == 'waiting_for_data'
    assert not [e for e in again.flush() if isinstance(e, PlanComplete)]


def test_a_journal_of_other_settings_or_a_broken_one_is_refused_by_name(tmp_path):
    path = tmp_path / 'run_journal.yaml'
    write_journal(path, Journal(RUN))
    with pytest.raises(JournalError, match=r'written with dwell_s=20.0, now dwell_s=30.0; a '
                       'journal resumes only the run it was written for'):
        read_journal(path, {**RUN, 'dwell_s': 30.0})
    path.write_text('format: other\n')
    with pytest.raises(JournalError, match='not a run journal'):
        read_journal(path, RUN)
    path.write_text('format: bacal-run-journal/1\nsettings: {plan: thesis, dwell_s: 20.0, '
                    'settle_s: 5.0}\nrecords: [{index: 0}]\n')
    with pytest.raises(JournalError, match='dwell record: missing face'):
        read_journal(path, RUN)
    with pytest.raises(JournalError, match='cannot read'):
        read_journal(tmp_path / 'absent.yaml', RUN)


def test_journal_settings_are_the_plan_and_the_named_values():
    values = {'plan': 'thesis', 'dwell_s': 20.0, 'settle_s': 5.0, 'level_arcsec': [1.0, 2.0]}
    assert journal_settings(values, ('dwell_s', 'settle_s')) == RUN

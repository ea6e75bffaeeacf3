"""Tests of the domain-id leases shared by runs and tests (no ROS)."""

import pytest

from bacal_ros.host import DomainLease, HostError


def test_lease_starts_at_the_given_index_and_wraps_around():
    # 200..202: leased by neither the test fixtures (1..100) nor the runs (101..199).
    with DomainLease(range(200, 203), start=4) as first, \
            DomainLease(range(200, 203), start=4) as second, \
            DomainLease(range(200, 203), start=4) as third:
        assert [first.domain_id, second.domain_id, third.domain_id] == [201, 202, 200]
    assert first.handle is None and third.handle is None
    with DomainLease(range(200, 203), start=1) as again:
        assert again.domain_id == 201


def test_lease_fails_when_every_candidate_is_held():
    with DomainLease(range(200, 202)), DomainLease(range(200, 202)):
        with pytest.raises(HostError, match=r'every candidate ROS_DOMAIN_ID '
                           r'\(200\.\.201\) is held by another run or test'):
            DomainLease(range(200, 202))
